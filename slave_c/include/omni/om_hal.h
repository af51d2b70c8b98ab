/* om_hal.h - the hardware contract of the wheel slave: clock, motor drive, encoder, log.
 *
 * Exactly one implementation is linked into an image, one folder per target:
 *   slave_c/hal/sim/      Linux: motor and encoder are the simulator's, over Zenoh (OM_HAL_SIM)
 *   slave_c/hal/stm32f4/  STM32F4: quadrature timer, PWM timer + direction pin (OM_HAL_STM32F4)
 * The control core (om_pid, om_enc, om_cfg, om_wheel) never includes this header: it gets time
 * and counts as arguments. The app layer (slave_c/app/) is the only caller.
 * Contract: om_hal_drive must reach the driver (or the sim) before it returns. A board port
 * that runs the control step in a timer interrupt makes om_hal_now_ns, om_hal_drive and
 * om_hal_encoder_read interrupt-safe (the STM32F4 port does); om_hal_log is for the main loop.
 */
#ifndef OMNI_OM_HAL_H
#define OMNI_OM_HAL_H

#include <stdbool.h>
#include <stdint.h>

#include "omni/om_err.h"

#if !defined(OM_HAL_SIM) && !defined(OM_HAL_STM32F4)
#error "no HAL chosen: define OM_HAL_SIM or OM_HAL_STM32F4 (slave_c/cmake/slave.cmake does)"
#endif

#ifdef __cplusplus
extern "C" {
#endif

#if defined(__GNUC__) || defined(__clang__)
#define OM_HAL_PRINTF(fmt, args) __attribute__((format(printf, fmt, args)))
#else
#define OM_HAL_PRINTF(fmt, args)
#endif

/** Log severity. */
typedef enum {
    OM_LOG_ERROR = 0,
    OM_LOG_WARN = 1,
    OM_LOG_INFO = 2,
    OM_LOG_DEBUG = 3,
} om_log_level_t;

/** Wheel slots a board (one HAL, one image or process) can carry. */
#define OM_HAL_MAX_WHEELS 4u

/**
 * Bring up clock, encoder counters and motor drivers (drivers disabled, duty 0).
 * @param wheels robot wheel numbers, 1-based, one per slot (for log lines and sim keys)
 * @param n      slots in use, 1..OM_HAL_MAX_WHEELS (a board may have fewer: OM_ERR_HAL)
 * @return OM_OK or OM_ERR_HAL
 */
OM_MUST_USE om_err_t om_hal_init(const uint8_t *wheels, uint8_t n);

/** Monotonic time, ns since an arbitrary origin; never goes backwards. */
int64_t om_hal_now_ns(void);

/** Monotonic time, us (om_hal_now_ns() / 1000). */
uint64_t om_hal_now_us(void);

/**
 * Command slot's motor driver.
 * @param slot    0-based slot given to om_hal_init
 * @param duty    [-1, 1], as the driver sees it (the core applied motor inversion); clamped
 * @param enabled false: driver off, motor coasts (duty is ignored and driven as 0)
 * @return OM_OK, or OM_ERR_HAL when the command could not be delivered
 */
OM_MUST_USE om_err_t om_hal_drive(uint8_t slot, float duty, bool enabled);

/**
 * Read slot's raw encoder counter (a 16-bit timer gives its 16 bits; the core unwraps).
 * @param raw receives the counter value, counts
 * @return OM_OK, or OM_ERR_HAL when no reading is available (sim: no SimEncoder yet)
 */
OM_MUST_USE om_err_t om_hal_encoder_read(uint8_t slot, uint32_t *raw);

/** printf-style log line at the given level (stderr on Linux; a RAM ring on the board). */
void om_hal_log(om_log_level_t level, const char *fmt, ...) OM_HAL_PRINTF(2, 3);

/** Only lines at or above this severity are emitted (default OM_LOG_INFO). */
void om_hal_set_log_level(om_log_level_t level);

#ifdef __cplusplus
}
#endif

#endif /* OMNI_OM_HAL_H */
