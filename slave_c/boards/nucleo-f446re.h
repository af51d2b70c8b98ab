/* nucleo-f446re.h - ST Nucleo-64 with an STM32F446RE (180 MHz part, run at 168 MHz).
 *
 * Clock: HSE 8 MHz from the ST-LINK's MCO (bypass; the Nucleo default), PLL M 8, N 336, P 2 ->
 * SYSCLK 168 MHz (no over-drive needed), Q 7 -> 48 MHz; APB1 /4 = 42 MHz (timers 84 MHz),
 * APB2 /2 = 84 MHz (timers 168 MHz); flash 5 wait states at 3.3 V (RM0390 3.4).
 * Link: USART2, PA2 TX / PA3 RX (AF7): the ST-LINK virtual COM port, /dev/ttyACM0 on the SBC.
 * Wheel slots: the common STM32F4 64/48-pin plan, docs/hardware.md (datasheet DS10693 table 11).
 */
#ifndef OMNI_BOARD_NUCLEO_F446RE_H
#define OMNI_BOARD_NUCLEO_F446RE_H
#define OM_BOARD_NAME "nucleo-f446re"
#define OM_BOARD_CLOCK_SETUP 1
#define OM_BOARD_HSE_HZ 8000000u
#define OM_BOARD_HSE_BYPASS 1
#define OM_BOARD_PLL_M 8u
#define OM_BOARD_PLL_N 336u
#define OM_BOARD_PLL_P 2u
#define OM_BOARD_PLL_Q 7u
#define OM_BOARD_SYSCLK_HZ 168000000u
#define OM_BOARD_APB1_DIV 4u
#define OM_BOARD_APB2_DIV 2u
#define OM_BOARD_FLASH_WS 5u
#define OM_BOARD_VOS 3u /* scale 1 */
#define OM_BOARD_HAS_UID 1
#define OM_BOARD_HAS_DWT 1
#include "om_board_stm32f4_64pin.h"
#endif
