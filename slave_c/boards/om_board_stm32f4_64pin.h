/* om_board_stm32f4_64pin.h - the wheel-slot and link pin plan shared by the Nucleo-64 boards
 * (F401RE, F446RE; LQFP64) and the Black Pill F411 (UFQFPN48): every pin below exists on both
 * packages, with these alternate functions on F401, F411 and F446 alike.
 *
 *   slot  encoder A / B (timer, AF)      PWM (timer channel, AF)   DIR    EN
 *   1     PA15 / PB3   (TIM2, 32-bit, AF1)  PA8  (TIM1 CH1, AF1)    PB12   PB0
 *   2     PA6  / PA7   (TIM3, 16-bit, AF2)  PA9  (TIM1 CH2, AF1)    PB13   PB1
 *   3     PB6  / PB7   (TIM4, 16-bit, AF2)  PA10 (TIM1 CH3, AF1)    PB14   PB10
 *   4     PA0  / PA1   (TIM5, 32-bit, AF2)  PB8  (TIM10 CH1, AF3)   PB15   PB9
 *   link  USART2 PA2 TX / PA3 RX (AF7)
 *
 * Left alone: PA13/PA14 (SWD), PA11/PA12 (USB: the Black Pill's DFU), PA5 (Nucleo LED),
 * PC13 (Black Pill LED), PB2 (BOOT1). PA15 and PB3 are JTAG pins, free with SWD; PB3 is also
 * SWO (leave trace off). 16-bit counters are extended to 32 bits in software at every read.
 */
#ifndef OMNI_BOARD_STM32F4_64PIN_H
#define OMNI_BOARD_STM32F4_64PIN_H
#define OM_BOARD_SLOTS 4u
#define OM_BOARD_LINK_USART 2u
#define OM_BOARD_LINK_TX OM_PIN(OM_PA, 2u, 7u)
#define OM_BOARD_LINK_RX OM_PIN(OM_PA, 3u, 7u)
#define OM_BOARD_SLOT_TABLE                                                                       \
    {                                                                                             \
        {OM_T2, OM_PIN(OM_PA, 15u, 1u), OM_PIN(OM_PB, 3u, 1u), OM_T1, 1u, OM_PIN(OM_PA, 8u, 1u),  \
         OM_PIN(OM_PB, 12u, 0u), OM_PIN(OM_PB, 0u, 0u)},                                          \
        {OM_T3, OM_PIN(OM_PA, 6u, 2u), OM_PIN(OM_PA, 7u, 2u), OM_T1, 2u, OM_PIN(OM_PA, 9u, 1u),   \
         OM_PIN(OM_PB, 13u, 0u), OM_PIN(OM_PB, 1u, 0u)},                                          \
        {OM_T4, OM_PIN(OM_PB, 6u, 2u), OM_PIN(OM_PB, 7u, 2u), OM_T1, 3u, OM_PIN(OM_PA, 10u, 1u),  \
         OM_PIN(OM_PB, 14u, 0u), OM_PIN(OM_PB, 10u, 0u)},                                         \
        {OM_T5, OM_PIN(OM_PA, 0u, 2u), OM_PIN(OM_PA, 1u, 2u), OM_T10, 1u, OM_PIN(OM_PB, 8u, 3u),  \
         OM_PIN(OM_PB, 15u, 0u), OM_PIN(OM_PB, 9u, 0u)},                                          \
    }
#endif
