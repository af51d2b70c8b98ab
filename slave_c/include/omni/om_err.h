/* om_err.h - the one result type of omnirt's C code.
 *
 * 0 is success, a negative value an error. Errors are banded per subsystem so a log line
 * tells where a failure came from:
 *   -1   .. -99   general (arguments, buffers)
 *   -100 .. -199  Zenoh client (zw_)
 *   -200 .. -299  message codecs (om_msg_)
 *   -300 .. -399  control and configuration (om_pid_, om_wheel_, om_cfg_)
 *   -400 .. -499  platform and HAL (OS errors are translated there, once)
 * Functions that return a count (bytes packed) return it as a positive value.
 */
#ifndef OMNI_OM_ERR_H
#define OMNI_OM_ERR_H

typedef int om_err_t;

#define OM_OK 0
#define OM_ERR_ARG (-1)    /* a NULL or out-of-range argument */
#define OM_ERR_BUFFER (-2) /* the caller's buffer is too small */
#define OM_ERR_FULL (-3)   /* a fixed-capacity table is full */

#define OM_ERR_MSG_LENGTH (-200)  /* payload length differs from the message size */
#define OM_ERR_MSG_VERSION (-201) /* unknown version byte */
#define OM_ERR_MSG_VALUE (-202)   /* non-finite float where a number is required */

#define OM_ERR_CFG_RANGE (-300)   /* a configuration value is out of its allowed range */
#define OM_ERR_CFG_ORDER (-301)   /* two values contradict each other (e.g. disable <= ramp) */
#define OM_ERR_SETPOINT_RANGE (-302) /* setpoint beyond max_speed */

#define OM_ERR_HAL (-400) /* the hardware or sim link failed */

#if defined(__GNUC__) || defined(__clang__)
#define OM_MUST_USE __attribute__((warn_unused_result))
#else
#define OM_MUST_USE
#endif

/* Return from the calling function when expr yields an error. */
#define OM_RETURN_IF_ERR(expr)                                                                   \
    do {                                                                                         \
        om_err_t om_rc_ = (expr);                                                                \
        if (om_rc_ < 0) {                                                                        \
            return om_rc_;                                                                       \
        }                                                                                        \
    } while (0)

#endif /* OMNI_OM_ERR_H */
