/* om_enc.h - encoder speed estimator and stall detector.
 *
 * Turns raw hardware counter readings (16- or 32-bit, wrapping) into an accumulated position
 * (int64 counts, wrap removed, inversion applied) and a low-pass filtered wheel speed:
 *
 *   dn     = wrap(raw_k - raw_{k-1})  in [-2^(bits-1), 2^(bits-1))   [counts]
 *   w_raw  = s * dn * 2*pi / counts_per_rev / dt                     [rad/s], s = -1 if inverted
 *   w     += a * (w_raw - w),  a = om_pid_lpf_alpha(filter_hz, dt)   (filter_hz 0 = none)
 *
 * Steps with dt ~ 0 still move the position; their counts are carried into the next speed.
 * Stall: while |duty| > stall_duty and the count does not move, a timer runs; after stall_ms the
 * stall is latched until om_enc_clear_stall(). Pure: no clock, no I/O.
 */
#ifndef OMNI_OM_ENC_H
#define OMNI_OM_ENC_H

#include <stdbool.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Estimator parameters (validated by om_cfg_check). */
typedef struct {
    float counts_per_rev; /**< counts per wheel revolution, gearing included, > 0 */
    float filter_hz;      /**< Hz, speed low-pass cut-off; 0 = unfiltered */
    float stall_duty;     /**< |duty| above which a still encoder counts towards a stall */
    uint32_t stall_ms;    /**< ms a driven encoder may stay still; 0 = no stall detection */
    uint8_t bits;         /**< hardware counter width: 16 or 32 */
    bool invert;          /**< encoder counts backwards */
} om_enc_params_t;

/** Estimator state. om_enc_reset() gives the initial state. */
typedef struct {
    int64_t position;   /**< counts, accumulated, inversion applied */
    int64_t still_ns;   /**< ns driven above stall_duty without a count */
    float omega;        /**< rad/s, filtered speed */
    int32_t pending;    /**< counts seen in dt ~ 0 steps, not yet in a speed */
    uint32_t last_raw;  /**< previous raw counter value */
    bool has_raw;       /**< last_raw is valid */
    bool stalled;       /**< latched stall */
} om_enc_t;

/** Initial state: no reading yet, position 0, speed 0, no stall. */
void om_enc_reset(om_enc_t *enc);

/** Forget the previous raw reading (next update only takes a baseline); keeps position. */
void om_enc_rebase(om_enc_t *enc);

/**
 * Signed counter difference now - prev for a counter of the given width, with wrap-around.
 * @param bits 16 (low 16 bits of both values are used) or 32 (anything else is treated as 32)
 * @return counts in [-2^(bits-1), 2^(bits-1))
 */
int32_t om_enc_delta(uint32_t prev, uint32_t now, uint8_t bits);

/**
 * Take one counter reading.
 * @param enc  state, updated (position, omega)
 * @param p    parameters
 * @param raw  hardware counter value (16-bit counters: the low bits)
 * @param dt_s s since the previous reading (non-finite or <= 1e-6: speed held, counts carried)
 * @return counts moved since the previous reading (inversion applied); 0 on the first reading
 */
int32_t om_enc_update(om_enc_t *enc, const om_enc_params_t *p, uint32_t raw, float dt_s);

/**
 * Stall detector step, after om_enc_update.
 * @param duty  |duty| that drove the motor during this interval, [-1, 1]
 * @param delta counts moved during this interval (om_enc_update's return)
 * @param dt_ns interval, ns
 * @return true while the stall is latched
 */
bool om_enc_stall_check(om_enc_t *enc, const om_enc_params_t *p, float duty, int32_t delta,
                        int64_t dt_ns);

/** Clear a latched stall and its timer. */
void om_enc_clear_stall(om_enc_t *enc);

#ifdef __cplusplus
}
#endif

#endif /* OMNI_OM_ENC_H */
