/* om_hal_sim.h - the sim HAL's extra entry points (Linux only).
 *
 * The "motor" and "encoder" are the simulator's: SimEncoder arrives on
 * <prefix>/<robot>/sim/wheel/<n>/encoder, SimDrive goes out on .../drive, over the slave's own
 * Zenoh session. Each valid SimEncoder updates the count om_hal_encoder_read returns and is
 * handed to the tick callback inside zw_poll(), so a lockstep slave can answer it at once.
 */
#ifndef OMNI_OM_HAL_SIM_H
#define OMNI_OM_HAL_SIM_H

#include <stdbool.h>
#include <stdint.h>

#include "omni/om_err.h"
#include "omni/om_msg.h"
#include "omni/zw.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Called for each valid SimEncoder of our wheel, inside zw_poll(). */
typedef void (*om_hal_sim_tick_cb_t)(const om_sim_encoder_t *tick, void *ctx);

/**
 * Subscribe to our wheel's SimEncoder and declare the SimDrive key on session zs.
 * @param cb  tick callback (may be NULL); it may call om_hal_drive
 * @return OM_OK, OM_ERR_ARG (key too long), or OM_ERR_HAL (zw table full)
 */
OM_MUST_USE om_err_t om_hal_sim_attach(zw_session_t *zs, const char *prefix, const char *robot,
                                       om_hal_sim_tick_cb_t cb, void *ctx);

/** Tick number the next SimDrive answers (the last SimEncoder's). */
uint32_t om_hal_sim_tick(void);

/** SimEncoder payloads dropped as malformed or for another wheel. */
uint32_t om_hal_sim_rx_bad(void);

#ifdef __cplusplus
}
#endif

#endif /* OMNI_OM_HAL_SIM_H */
