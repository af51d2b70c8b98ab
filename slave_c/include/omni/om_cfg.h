/* om_cfg.h - wheel configuration: built-in defaults and validation.
 *
 * The running configuration of a wheel is an om_wheel_config_t (the WheelConfig message itself,
 * om_msg.h), so what the master sends and what runs are the same thing. Defaults and ranges
 * come from schemas/messages.toml (generated om_wheel_config_defaults / _check_limits), the
 * same source as the robot file's checks in master_py/omnirt/config.py.
 */
#ifndef OMNI_OM_CFG_H
#define OMNI_OM_CFG_H

#include "omni/om_err.h"
#include "omni/om_msg.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * Fill *c with the schema's defaults (the seed robot's gains, 40 rad/s no-load wheel speed,
 * 2048 counts/rev, 32-bit counter, 200/500 ms watchdog, 100 Hz report), config_id 0.
 */
void om_cfg_default(om_wheel_config_t *c);

/**
 * Check every field of *c (config_id excepted: 0 is the built-in defaults' id).
 * @param bad_field if not NULL, receives the name of the first bad field (static string), or NULL
 * @return OM_OK, OM_ERR_CFG_RANGE (a field outside its range) or OM_ERR_CFG_ORDER
 *         (disable_ms <= ramp_ms), OM_ERR_ARG for c == NULL
 */
OM_MUST_USE om_err_t om_cfg_check(const om_wheel_config_t *c, const char **bad_field);

#ifdef __cplusplus
}
#endif

#endif /* OMNI_OM_CFG_H */
