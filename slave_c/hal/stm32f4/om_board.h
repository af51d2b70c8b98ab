/* om_board.h - the STM32F4 board port: what main_fw.c and the HALs use of the board.
 *
 * The board itself is a board file, slave_c/boards/<kind>.h, chosen at build time
 * (-DOM_BOARD_FILE=\"<kind>.h\" by slave_c/firmware/build-firmware): clock tree, link USART and
 * pins, wheel slots. om_board_stm32f4.c brings the clocks up from it and runs SysTick at the
 * control rate from the real SYSCLK; om_uart.c drives the USARTs from interrupts.
 */
#ifndef OMNI_OM_BOARD_H
#define OMNI_OM_BOARD_H

#include <stdbool.h>
#include <stdint.h>

#include "om_board_types.h"

/* The image's baked settings (build-firmware writes them), before any default below. */
#if defined(__has_include)
#if __has_include("om_fw_settings.h")
#include "om_fw_settings.h"
#endif
#endif

#ifndef OM_BOARD_FILE
#error "no board: build with -DOM_BOARD_FILE=\"nucleo-f446re.h\" (slave_c/firmware/build-firmware --board)"
#endif
#include OM_BOARD_FILE

#ifndef OM_BOARD_QEMU
#define OM_BOARD_QEMU 0
#endif
#ifndef OM_BOARD_PWM_HZ
#define OM_BOARD_PWM_HZ 20000u /* above hearing; the driver's limit decides */
#endif
#ifndef OM_FW_PID_HZ
#define OM_FW_PID_HZ 1000u /* control step rate = SysTick rate */
#endif

#define OM_BOARD_PCLK1_HZ (OM_BOARD_SYSCLK_HZ / OM_BOARD_APB1_DIV)
#define OM_BOARD_PCLK2_HZ (OM_BOARD_SYSCLK_HZ / OM_BOARD_APB2_DIV)
/* Timer kernel clocks: twice the bus clock when its prescaler divides (RM0090 6.2). */
#define OM_BOARD_TIMCLK1_HZ (OM_BOARD_APB1_DIV == 1u ? OM_BOARD_PCLK1_HZ : 2u * OM_BOARD_PCLK1_HZ)
#define OM_BOARD_TIMCLK2_HZ (OM_BOARD_APB2_DIV == 1u ? OM_BOARD_PCLK2_HZ : 2u * OM_BOARD_PCLK2_HZ)

_Static_assert(OM_BOARD_SYSCLK_HZ % OM_FW_PID_HZ == 0u, "SysTick must divide into the PID period");
_Static_assert(OM_BOARD_SLOTS >= 1u && OM_BOARD_SLOTS <= 4u, "1 to 4 wheel slots");

/** Clocks (PLL from the board file; none on QEMU), GPIO clocks, SysTick at OM_FW_PID_HZ from
 *  the real SYSCLK (time runs from here; no control step yet). */
void om_board_init(void);

/** fn runs in the SysTick interrupt at OM_FW_PID_HZ from now on (NULL: none). */
typedef void (*om_board_tick_fn_t)(void);
void om_board_set_tick(om_board_tick_fn_t fn);

/** Monotonic time since boot from SysTick (interrupt-safe). */
int64_t om_board_now_ns(void);
uint64_t om_board_now_ms(void);

/** Critical section for state shared with the control interrupt (PRIMASK, nestable). */
void om_board_lock(void);
void om_board_unlock(void);

/** Pins (interrupt-safe once configured). */
void om_board_pin_af(om_pin_t p);
void om_board_pin_out(om_pin_t p); /* output, driven low first */
void om_board_pin_write(om_pin_t p, bool high);
void om_board_clock_enable_timer(uint8_t tim);

/** Stir timing noise into the entropy pool (the UART RX interrupt calls it per byte). */
void om_board_entropy_stir(uint32_t x);
/** 32 bits from the pool: unique id where the board has one, cycle counter, SysTick phase,
 *  byte arrival times, build salt. For session ids, not for secrets. */
uint32_t om_board_entropy(void);

#if OM_BOARD_QEMU
/** QEMU wheel HAL: board time (ns) the slot's newest count arrived, -1 before the first. */
int64_t om_hal_qemu_count_time(uint8_t slot);
#endif

/** The log ring (read it with a debugger: `x/s om_board_log_ring`). */
extern char om_board_log_ring[1024];

#endif /* OMNI_OM_BOARD_H */
