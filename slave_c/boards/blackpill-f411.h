/* blackpill-f411.h - WeAct "Black Pill" with an STM32F411CEU6 (100 MHz part, run at 96 MHz).
 *
 * Clock: HSE 25 MHz crystal, PLL M 25, N 192, P 2 -> SYSCLK 96 MHz, Q 4 -> 48 MHz (USB DFU);
 * APB1 /2 = 48 MHz (timers 96 MHz), APB2 /1 = 96 MHz; flash 3 wait states at 3.3 V, regulator
 * scale 1 (RM0383 3.4, 5.1.4). The F411 has no TIM8.
 * Link: USART2, PA2 TX / PA3 RX (AF7), to a USB-serial adapter (3.3 V) on the SBC. Not USART1:
 * its RX pins (PA10, PB7) are this plan's slot 3 PWM and encoder pins.
 * Wheel slots: the common STM32F4 64/48-pin plan, docs/hardware.md (datasheet DS10314 table 9).
 * PA0 is also the KEY button (to GND): do not press it with an encoder on slot 4.
 */
#ifndef OMNI_BOARD_BLACKPILL_F411_H
#define OMNI_BOARD_BLACKPILL_F411_H
#define OM_BOARD_NAME "blackpill-f411"
#define OM_BOARD_CLOCK_SETUP 1
#define OM_BOARD_HSE_HZ 25000000u
#define OM_BOARD_HSE_BYPASS 0
#define OM_BOARD_PLL_M 25u
#define OM_BOARD_PLL_N 192u
#define OM_BOARD_PLL_P 2u
#define OM_BOARD_PLL_Q 4u
#define OM_BOARD_SYSCLK_HZ 96000000u
#define OM_BOARD_APB1_DIV 2u
#define OM_BOARD_APB2_DIV 1u
#define OM_BOARD_FLASH_WS 3u
#define OM_BOARD_VOS 3u /* scale 1 */
#define OM_BOARD_HAS_UID 1
#define OM_BOARD_HAS_DWT 1
#include "om_board_stm32f4_64pin.h"
#endif
