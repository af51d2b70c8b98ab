/*
 * om_simlane: the simulator's lockstep hot path in C, loaded by omnisim through ctypes.
 *
 * Every lockstep tick the sim sends each wheel's SimEncoder and waits for each wheel's SimDrive.
 * Through eclipse-zenoh's Python binding that costs ~10 us of interpreter and runtime work per
 * message on each side of the GIL, and on a 2-core board it is most of a tick. This library does
 * exactly those two things on a session of the project's own Zenoh client (zw): pack and put the
 * encoders, poll the socket until every awaited drive of the tick is in, decode and check each
 * one. Everything else the sim does on Zenoh (clock, truth, liveliness, sync acks) stays on its
 * eclipse-zenoh session. Single-threaded: one caller thread owns an om_simlane_t.
 *
 * No heap: the caller allocates om_simlane_size() bytes (Python: a ctypes buffer).
 */

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "omni/om_err.h"
#include "omni/om_msg.h"
#include "omni/zw.h"

#define OMSL_MAX_WHEELS 16
#define OMSL_BASE_CAP 48 /* "<prefix>/<robot>/sim/wheel": the rest of a key is "/<n>/encoder" */

/* Error codes of this library (beside zw's). */
#define OMSL_ERR_ARG (-1)

/* Counters, in the order om_simlane_counters() writes them. */
enum { C_DRIVES, C_STALE, C_BAD_LENGTH, C_BAD_VERSION, C_BAD_VALUE, C_LINK, C_COUNT };

typedef struct {
    zw_session_t zs;
    unsigned n;       /* wheels, numbered 1..n */
    size_t base_len;  /* strlen(base) */
    char base[OMSL_BASE_CAP + 1];
    uint16_t enc_id[OMSL_MAX_WHEELS]; /* declared key expressions of the encoder keys */
    uint32_t sub_id;
    bool waiting;      /* a tick is open: drives for wait_tick are taken */
    uint32_t wait_tick;
    uint32_t answered; /* bit i: wheel i+1 answered wait_tick */
    float duty[OMSL_MAX_WHEELS];
    uint8_t enabled[OMSL_MAX_WHEELS];
    uint32_t counters[C_COUNT];
} om_simlane_t;

_Static_assert(OMSL_MAX_WHEELS <= 32, "answered is a 32-bit mask");

/** Bytes the caller must allocate for one lane. */
size_t om_simlane_size(void) { return sizeof(om_simlane_t); }

/** Most wheels a lane serves. */
unsigned om_simlane_max_wheels(void) { return OMSL_MAX_WHEELS; }

/* Wheel number from "<base>/<n>/drive", 0 when the key is not one. */
static unsigned wheel_of(const om_simlane_t *l, const char *key, size_t len) {
    if (len < l->base_len + 8 || memcmp(key, l->base, l->base_len) != 0 || key[l->base_len] != '/') {
        return 0;
    }
    size_t i = l->base_len + 1;
    unsigned n = 0;
    size_t digits = 0;
    while (i < len && key[i] >= '0' && key[i] <= '9' && digits < 3) {
        n = n * 10u + (unsigned)(key[i] - '0');
        i++;
        digits++;
    }
    if (digits == 0 || (digits > 1 && key[l->base_len + 1] == '0') || len - i != 6 ||
        memcmp(key + i, "/drive", 6) != 0) {
        return 0; /* not a wheel's key as the config writes it ("01" is not wheel 1) */
    }
    return n;
}

/* A SimDrive sample: the same checks, in the same order, as omnisim.node's Python lane. */
static void on_drive(const zw_sample_t *smp, void *ctx) {
    om_simlane_t *l = (om_simlane_t *)ctx;
    const unsigned w = wheel_of(l, smp->key, smp->key_len);
    if (smp->kind != ZW_SAMPLE_PUT && w >= 1 && w <= l->n) {
        l->counters[C_BAD_LENGTH]++; /* a DELETE carries no drive */
        return;
    }
    if (w < 1 || w > l->n) {
        l->counters[C_BAD_VALUE]++; /* a drive for a wheel this robot does not have */
        return;
    }
    om_sim_drive_t m;
    const om_err_t rc = om_sim_drive_unpack(&m, smp->payload, smp->payload_len);
    if (rc == OM_ERR_MSG_LENGTH) {
        l->counters[C_BAD_LENGTH]++;
        return;
    }
    if (rc == OM_ERR_MSG_VERSION) {
        l->counters[C_BAD_VERSION]++;
        return;
    }
    if (rc != OM_OK || m.wheel != w || !(m.duty >= -1.0f && m.duty <= 1.0f) || m.enabled > 1u) {
        l->counters[C_BAD_VALUE]++;
        return;
    }
    l->counters[C_DRIVES]++;
    const uint32_t bit = 1u << (w - 1u);
    if (!l->waiting || m.tick != l->wait_tick || (l->answered & bit) != 0u) {
        l->counters[C_STALE]++;
        return;
    }
    l->answered |= bit;
    l->duty[w - 1u] = m.duty;
    l->enabled[w - 1u] = m.enabled;
}

/**
 * Open a client session to the router at locator ("tcp/HOST:PORT") and subscribe to every
 * wheel's drive. base: "<prefix>/<robot>/sim/wheel"; n: wheels (1..OMSL_MAX_WHEELS).
 * Returns 0, OMSL_ERR_ARG for bad arguments, or zw's error when the router cannot be reached
 * within connect_timeout_ms (the lane is then closed). user/password: usrpwd sign-in (the
 * sim's credentials), or NULL for a router without it; the strings must outlive the lane.
 */
int om_simlane_open(om_simlane_t *l, const char *locator, const char *base, unsigned n,
                    uint32_t connect_timeout_ms, const char *user, const char *password) {
    if (l == NULL || locator == NULL || base == NULL || n < 1u || n > OMSL_MAX_WHEELS) {
        return OMSL_ERR_ARG;
    }
    memset(l, 0, sizeof *l);
    l->base_len = strlen(base);
    if (l->base_len == 0 || l->base_len > OMSL_BASE_CAP) {
        return OMSL_ERR_ARG;
    }
    memcpy(l->base, base, l->base_len + 1u);
    l->n = n;
    char pattern[ZW_MAX_KEY_LEN + 1];
    if (l->base_len + 11u > ZW_MAX_KEY_LEN) { /* "/<nn>/encoder" */
        return OMSL_ERR_ARG;
    }
    memcpy(pattern, base, l->base_len);
    memcpy(pattern + l->base_len, "/*/drive", 9);
    zw_options_t opts;
    zw_options_default(&opts);
    opts.connect_timeout_ms = connect_timeout_ms;
    opts.reconnect = true;
    opts.auth_user = user;
    opts.auth_password = user != NULL ? password : NULL;
    int rc = zw_open(&l->zs, locator, &opts, zw_plat_now_ms());
    if (rc < 0) {
        zw_close(&l->zs);
        return rc;
    }
    rc = zw_declare_subscriber(&l->zs, pattern, on_drive, l, &l->sub_id);
    /* Declared key expressions: a PUSH then names a resource the router has resolved and cached
     * its routes for, instead of a key string it must match against its tables every time. */
    for (unsigned i = 0; i < n && rc >= 0; i++) {
        char key[ZW_MAX_KEY_LEN + 1];
        memcpy(key, base, l->base_len);
        size_t p = l->base_len;
        key[p++] = '/';
        if (i + 1u >= 10u) {
            key[p++] = (char)('0' + (i + 1u) / 10u);
        }
        key[p++] = (char)('0' + (i + 1u) % 10u);
        memcpy(key + p, "/encoder", 9);
        rc = zw_declare_keyexpr(&l->zs, key, &l->enc_id[i]);
    }
    if (rc < 0) {
        zw_close(&l->zs);
        return rc;
    }
    return 0;
}

/**
 * Open tick `tick`: from now on its drives are taken; drives of other ticks count as stale.
 * answered: wheels (bit i = wheel i+1) not to wait for (their slaves are gone).
 */
void om_simlane_begin(om_simlane_t *l, uint32_t tick, uint32_t answered) {
    l->waiting = true;
    l->wait_tick = tick;
    l->answered = answered;
    for (unsigned i = 0; i < l->n; i++) {
        if ((answered >> i) & 1u) {
            l->duty[i] = 0.0f; /* a gone slave's driver is off */
            l->enabled[i] = 0u;
        }
    }
}

/** Close the open tick: later drives count as stale. */
void om_simlane_end(om_simlane_t *l) { l->waiting = false; }

/**
 * Declare key (a full key) for om_simlane_put(). Returns its id (> 0) or zw's error.
 */
int om_simlane_declare(om_simlane_t *l, const char *key) {
    uint16_t id = 0;
    const int rc = zw_declare_keyexpr(&l->zs, key, &id);
    return rc < 0 ? rc : (int)id;
}

/**
 * Put payload[0..len) on the key declared as id in the batch being gathered: it goes out with
 * the next om_simlane_publish() or om_simlane_flush(), ahead of what follows it. Returns 0, or
 * zw's error (the link is down: as for any put then, the sample is lost).
 */
int om_simlane_put(om_simlane_t *l, uint16_t id, const uint8_t *payload, size_t len) {
    zw_hold(&l->zs);
    const int rc = zw_put(&l->zs, zw_key_id(id), payload, len, NULL);
    if (rc < 0) {
        l->counters[C_LINK]++;
    }
    return rc;
}

/** Send what om_simlane_put() gathered. Returns 0 or zw's error. */
int om_simlane_flush(om_simlane_t *l) {
    const int rc = zw_flush(&l->zs);
    if (rc < 0) {
        l->counters[C_LINK]++;
    }
    return rc;
}

/**
 * Put SimEncoder(wheel, tick, stamp_ns, count of the wheel, lockstep) for every wheel whose bit
 * is set in mask, after whatever om_simlane_put() gathered, and send it all as one batch.
 * counts: n uint32 in host byte order, unaligned (a Python bytes object). Returns how many
 * encoders went out (a put fails while the link is down: the tick's re-send covers it).
 */
int om_simlane_publish(om_simlane_t *l, uint32_t tick, int64_t stamp_ns, const uint8_t *counts,
                       uint8_t lockstep, uint32_t mask) {
    int sent = 0;
    uint8_t buf[OM_SIM_ENCODER_SIZE];
    zw_hold(&l->zs); /* every encoder of the tick in one batch: one write, one read at the router */
    for (unsigned i = 0; i < l->n; i++) {
        if (((mask >> i) & 1u) == 0u) {
            continue;
        }
        uint32_t count;
        memcpy(&count, counts + 4u * i, sizeof count);
        const om_sim_encoder_t m = {(uint8_t)(i + 1u), tick, stamp_ns, count, lockstep};
        const int len = om_sim_encoder_pack(&m, buf, sizeof buf);
        if (len < 0) {
            continue;
        }
        if (zw_put(&l->zs, zw_key_id(l->enc_id[i]), buf, (size_t)len, NULL) < 0) {
            l->counters[C_LINK]++;
            continue;
        }
        sent++;
    }
    if (zw_flush(&l->zs) < 0) {
        l->counters[C_LINK]++;
        return 0;
    }
    return sent;
}

/**
 * Receive until every wheel in need (bit i = wheel i+1) answered the open tick, or timeout_ms
 * passed (0: take what is already there). Keeps the session alive and reconnects it.
 * Returns the answered mask.
 */
uint32_t om_simlane_wait(om_simlane_t *l, uint32_t need, uint32_t timeout_ms) {
    const uint64_t start = zw_plat_now_ms();
    uint64_t now = start;
    bool polled = false;
    while ((l->answered & need) != need) {
        const uint64_t spent = now - start;
        if (polled && spent >= timeout_ms) {
            break;
        }
        const uint32_t left = spent >= timeout_ms ? 0u : (uint32_t)(timeout_ms - spent);
        if (zw_poll(&l->zs, now, left) < 0) {
            l->counters[C_LINK]++;
        }
        polled = true;
        now = zw_plat_now_ms();
    }
    return l->answered;
}

/** One receive pass, waiting at most timeout_ms: keep-alives, reconnects, stale drives counted. */
void om_simlane_poll(om_simlane_t *l, uint32_t timeout_ms) {
    if (zw_poll(&l->zs, zw_plat_now_ms(), timeout_ms) < 0) {
        l->counters[C_LINK]++;
    }
}

/**
 * Copy the open tick's drives out: n floats (duty of wheels 1..n), then n bytes (enabled), host
 * byte order, into out (5 n bytes). An unanswered wheel keeps what it had.
 */
void om_simlane_drives(const om_simlane_t *l, uint8_t *out) {
    memcpy(out, l->duty, l->n * sizeof l->duty[0]);
    memcpy(out + l->n * sizeof l->duty[0], l->enabled, l->n);
}

/** Counters: drives, stale, bad length, bad version, bad value, link errors (out[6]). */
void om_simlane_counters(const om_simlane_t *l, uint32_t *out) {
    memcpy(out, l->counters, sizeof l->counters);
}

/** Close the session (CLOSE sent, socket closed). Safe to call twice. */
void om_simlane_close(om_simlane_t *l) { zw_close(&l->zs); }
