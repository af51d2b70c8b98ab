/* om_boardmsg.h - one board's wheel slots on Board* messages: a serial line too slow for a
 * WheelSetpoint and a WheelState per wheel and period.
 *
 * Subscribes to <prefix>/<robot>/board/<name>/setpoint (BoardSetpoint: every slot's setpoint in
 * one message) and publishes .../state (BoardState: every slot's fast fields) at the first slot's
 * report_hz and at once on a mode change. Each slot's full WheelState then goes out only every
 * OM_BOARD_MSG_SLOW_REPORT_MS. Both keys are declared as key ids, so neither direction repeats a key
 * string per message. The slots keep their wheel/<n>/... keys (config, test, setpoint, alive):
 * tools that talk to one wheel work as before. No heap, no OS headers.
 */
#ifndef OMNI_OM_BOARDMSG_H
#define OMNI_OM_BOARDMSG_H

#include <stdbool.h>
#include <stdint.h>

#include "omni/om_err.h"
#include "omni/om_msg.h"
#include "omni/om_slave.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Longest board name (the key segment). */
#define OM_BOARDMSG_NAME_MAX 32u

typedef struct {
    zw_session_t *zs;
    om_slave_t *slots[OM_BOARD_MSG_SLOTS];
    uint8_t n;
    uint32_t sub_setpoint;
    uint16_t setpoint_kid; /* declared so the router sends the setpoints by id */
    uint16_t state_kid;
    uint32_t seq;
    int64_t next_report_ns;
    uint8_t last_mode[OM_BOARD_MSG_SLOTS];
    bool reported;
    uint32_t rx_dropped;     /* BoardSetpoints dropped (undecodable or for other wheels) */
    uint32_t rx_applied;
} om_boardmsg_t;

/**
 * Put slots[0..n) (opened with om_slave_open on one session) on Board* messages of board `name`.
 * @return OM_OK; OM_ERR_ARG for NULL parts, n outside 1..OM_BOARD_MSG_SLOTS or a name that is not
 *         one key segment; OM_ERR_BUFFER for a key too long; OM_ERR_HAL when zw refuses a
 *         declaration
 */
OM_MUST_USE om_err_t om_boardmsg_open(om_boardmsg_t *b, const char *prefix, const char *robot, const char *name,
                                   om_slave_t *const *slots, uint8_t n);

/**
 * Publish a BoardState if one is due at now_ns (the first slot's report_hz, or a slot's mode
 * changed). Call it after every slot's step of a period, so all slots report the same step.
 */
void om_boardmsg_report(om_boardmsg_t *b, int64_t now_ns);

#ifdef __cplusplus
}
#endif

#endif /* OMNI_OM_BOARDMSG_H */
