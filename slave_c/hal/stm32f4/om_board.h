/* om_board.h - the STM32F4 board port's knobs and board-only entry points.
 *
 * Adapt a new board here (pins, clocks, timers) and in om_hal_stm32f4.c; docs/slave.md
 * "STM32F4 port" walks through it. Defaults: an STM32F407 running on its 16 MHz HSI (reset
 * clock, no PLL), encoder on TIM2 (32-bit) PA0/PA1, PWM on TIM4 CH1 PB6 at 20 kHz, direction on
 * PB7, driver enable on PB8 (active high), control step in the SysTick interrupt at OM_FW_PID_HZ.
 */
#ifndef OMNI_OM_BOARD_H
#define OMNI_OM_BOARD_H

#include <stdbool.h>
#include <stdint.h>

#ifndef OM_BOARD_SYSCLK_HZ
#define OM_BOARD_SYSCLK_HZ 16000000u /* HCLK = APB1 timer clock with the reset clock tree */
#endif
#ifndef OM_BOARD_PWM_HZ
#define OM_BOARD_PWM_HZ 20000u /* above hearing; the driver's limit decides */
#endif
#ifndef OM_BOARD_ENCODER_BITS
#define OM_BOARD_ENCODER_BITS 32 /* 32: TIM2 on PA0/PA1 (AF1); 16: TIM3 on PA6/PA7 (AF2) */
#endif
#ifndef OM_FW_PID_HZ
#define OM_FW_PID_HZ 1000u /* control step rate = SysTick rate */
#endif

_Static_assert(OM_BOARD_SYSCLK_HZ % OM_FW_PID_HZ == 0u, "SysTick must divide into the PID period");
_Static_assert(OM_BOARD_ENCODER_BITS == 16 || OM_BOARD_ENCODER_BITS == 32, "encoder timer width");

/** Called from the SysTick interrupt at OM_FW_PID_HZ (set by the firmware's main). */
typedef void (*om_board_tick_fn_t)(void);
void om_board_set_tick(om_board_tick_fn_t fn);

/** Milliseconds since boot (SysTick), for zw's platform layer. */
uint64_t om_board_now_ms(void);

/** Bring up Ethernet and the lwIP stack; false when this build has no network (board stub). */
bool om_board_net_init(void);

/** Poll the network stack (lwIP without an RTOS: sys_check_timeouts + ethernetif_input). */
void om_board_net_poll(void);

/** Critical section for the wheel core shared with the control interrupt (PRIMASK). */
void om_board_lock(void);
void om_board_unlock(void);

/** The log ring (read it with a debugger: `x/s om_board_log_ring`). */
extern char om_board_log_ring[1024];

#endif /* OMNI_OM_BOARD_H */
