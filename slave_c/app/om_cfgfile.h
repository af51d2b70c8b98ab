/* om_cfgfile.h - start-up configuration of the Linux slave from a file (app layer, Linux only).
 *
 * Two forms, both "key = value" lines with # comments (a TOML subset):
 *  - a robot file (deploy/robots/NAME.toml): [pid], [timeouts] setpoint_ramp_ms/setpoint_disable_ms,
 *    [rates] report_hz/pid_hz, [wheel_defaults] and the wheel's own [[wheels]] table
 *    (max_speed, counts_per_rev, encoder_bits, invert_motor, invert_encoder); other tables and
 *    keys are ignored;
 *  - a flat file of WheelConfig field names (kp = 0.02, ramp_ms = 200, invert_motor = true ...)
 *    plus pid_hz, outside any table or under [slave].
 */
#ifndef OMNI_APP_OM_CFGFILE_H
#define OMNI_APP_OM_CFGFILE_H

#include <stddef.h>
#include <stdint.h>

#include "omni/om_msg.h"

/**
 * Overlay the values found in file path onto *cfg and *pid_hz.
 * @param wheel which [[wheels]] table (1-based) applies
 * @param err   receives a message naming the line and key on failure
 * @return 0, or -1 (cannot read, bad value or unknown WheelConfig field in a flat file)
 */
int om_cfgfile_load(const char *path, uint8_t wheel, om_wheel_config_t *cfg, uint32_t *pid_hz,
                    char *err, size_t err_cap);

/**
 * The robot's name from a robot file (its top-level name = "..."), for --robot FILE.
 * @return 0, or -1 with a message in err (cannot read, no name before the first table)
 */
int om_cfgfile_robot_name(const char *path, char *name, size_t cap, char *err, size_t err_cap);

#endif /* OMNI_APP_OM_CFGFILE_H */
