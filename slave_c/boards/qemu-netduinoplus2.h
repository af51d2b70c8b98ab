/* qemu-netduinoplus2.h - the STM32F405 board QEMU 7.2 emulates (qemu-system-arm -M netduinoplus2).
 *
 * It differs from a real board only where QEMU forces it: RCC reads 0 (polling PLL-ready would
 * hang), so no clock bring-up, and the CPU runs at QEMU's 168 MHz; the unique ID is absent (its
 * address faults), so the session id comes from timing entropy; no DMA; GPIO and PWM are
 * placeholders and timers have no encoder mode, so the wheel HAL (om_hal_qemu.c) exchanges
 * drives and encoder counts with the simulator over a second USART.
 * Link: USART1 (QEMU's first -serial). Sim HAL: USART2 (the second -serial).
 */
#ifndef OMNI_BOARD_QEMU_NETDUINOPLUS2_H
#define OMNI_BOARD_QEMU_NETDUINOPLUS2_H
#define OM_BOARD_NAME "qemu-netduinoplus2"
#define OM_BOARD_QEMU 1
#define OM_BOARD_CLOCK_SETUP 0
#define OM_BOARD_SYSCLK_HZ 168000000u
#define OM_BOARD_APB1_DIV 4u
#define OM_BOARD_APB2_DIV 2u
#define OM_BOARD_HAS_UID 0
#define OM_BOARD_HAS_DWT 0
#define OM_BOARD_SLOTS 4u
#define OM_BOARD_LINK_USART 1u
#define OM_BOARD_LINK_TX OM_PIN(OM_PA, 9u, 7u)
#define OM_BOARD_LINK_RX OM_PIN(OM_PA, 10u, 7u)
#define OM_BOARD_SIM_USART 2u
#define OM_BOARD_SIM_TX OM_PIN(OM_PA, 2u, 7u)
#define OM_BOARD_SIM_RX OM_PIN(OM_PA, 3u, 7u)
#endif
