/* om_cfg.c - wheel configuration defaults and validation (see om_cfg.h, docs/slave.md): both
 * are generated from schemas/messages.toml, as the robot file's checks in config.py are. */
#include "omni/om_cfg.h"

#include <stddef.h>

void om_cfg_default(om_wheel_config_t *c) {
    om_wheel_config_defaults(c); /* config_id 0: the built-in defaults */
}

om_err_t om_cfg_check(const om_wheel_config_t *c, const char **bad_field) {
    if (bad_field != NULL) {
        *bad_field = NULL;
    }
    if (c == NULL) {
        return OM_ERR_ARG;
    }
    return om_wheel_config_check_limits(c, bad_field);
}
