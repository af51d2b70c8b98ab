/* nucleo-f401re.h - ST Nucleo-64 with an STM32F401RE (84 MHz part).
 *
 * Clock: HSE 8 MHz from the ST-LINK's MCO (bypass), PLL M 8, N 336, P 4 -> SYSCLK 84 MHz, Q 7 ->
 * 48 MHz; APB1 /2 = 42 MHz (timers 84 MHz), APB2 /1 = 84 MHz; flash 2 wait states at 3.3 V,
 * regulator scale 2 (RM0368 3.5, 5.1.4). The F401 has no TIM8: the plan uses none.
 * Link: USART2, PA2 TX / PA3 RX (AF7): the ST-LINK virtual COM port, /dev/ttyACM0 on the SBC.
 * Wheel slots: the common STM32F4 64/48-pin plan, docs/hardware.md (datasheet DS9716 table 9).
 */
#ifndef OMNI_BOARD_NUCLEO_F401RE_H
#define OMNI_BOARD_NUCLEO_F401RE_H
#define OM_BOARD_NAME "nucleo-f401re"
#define OM_BOARD_CLOCK_SETUP 1
#define OM_BOARD_HSE_HZ 8000000u
#define OM_BOARD_HSE_BYPASS 1
#define OM_BOARD_PLL_M 8u
#define OM_BOARD_PLL_N 336u
#define OM_BOARD_PLL_P 4u
#define OM_BOARD_PLL_Q 7u
#define OM_BOARD_SYSCLK_HZ 84000000u
#define OM_BOARD_APB1_DIV 2u
#define OM_BOARD_APB2_DIV 1u
#define OM_BOARD_FLASH_WS 2u
#define OM_BOARD_VOS 2u /* scale 2 */
#define OM_BOARD_HAS_UID 1
#define OM_BOARD_HAS_DWT 1
#include "om_board_stm32f4_64pin.h"
#endif
