/* main_linux.c - omnirt-slave: one wheel slave as a Linux process, on the sim HAL.
 *
 *   omnirt-slave --robot NAME --wheel N --connect tcp/HOST:PORT [--hal sim] [--prefix omni]
 *                [--config FILE] [--clock auto|lockstep|realtime] [--pid-hz HZ]
 *                [--stamp-check auto|on|off] [--silence-ms MS] [--log-level error|warn|info|debug]
 *
 * lockstep: one control step per SimEncoder, timed by its stamp, answered at once from inside
 * zw_poll (no sleeps on that path). realtime: steps at pid_hz on CLOCK_MONOTONIC with the latest
 * count. auto (default): each SimEncoder's lockstep flag decides. SIGINT/SIGTERM: final SimDrive
 * (duty 0, disabled), session closed, exit 0. Exit 2 for bad arguments or configuration.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "om_cfgfile.h"
#include "om_hal_sim.h"
#include "omni/om_cfg.h"
#include "omni/om_hal.h"
#include "omni/om_slave.h"

typedef enum { APP_CLOCK_AUTO, APP_CLOCK_LOCKSTEP, APP_CLOCK_REALTIME } app_clock_t;

typedef struct {
    const char *robot;
    const char *connect;
    const char *prefix;
    const char *config;
    app_clock_t clock;
    int stamp_check; /* -1 auto, 0 off, 1 on */
    uint32_t pid_hz;
    uint32_t silence_ms;
    uint8_t wheel;
    om_log_level_t log_level;
} app_args_t;

typedef struct {
    app_args_t args;
    om_wheel_config_t cfg;
    bool realtime_ticks; /* auto: the last SimEncoder had lockstep = 0 */
    uint32_t steps;
} app_t;

static volatile sig_atomic_t g_stop = 0;
static om_slave_t g_slave; /* holds the zw session buffers: static, never on the stack */
static app_t g_app;

static void on_signal(int sig) {
    (void)sig;
    g_stop = 1;
}

static void usage(FILE *f) {
    (void)fprintf(f,
                  "usage: omnirt-slave --robot NAME --wheel N --connect tcp/HOST:PORT [--hal sim]\n"
                  "                    [--prefix omni] [--config FILE] [--clock auto|lockstep|realtime]\n"
                  "                    [--pid-hz HZ] [--stamp-check auto|on|off] [--silence-ms MS]\n"
                  "                    [--log-level error|warn|info|debug]\n");
}

static int parse_uint(const char *s, unsigned long lo, unsigned long hi, unsigned long *out) {
    char *end = NULL;
    errno = 0;
    const unsigned long v = strtoul(s, &end, 10);
    if (s[0] == '\0' || s[0] == '-' || *end != '\0' || errno != 0 || v < lo || v > hi) {
        return -1;
    }
    *out = v;
    return 0;
}

static int parse_args(int argc, char **argv, app_args_t *a) {
    *a = (app_args_t){.prefix = "omni", .clock = APP_CLOCK_AUTO, .stamp_check = -1, .pid_hz = 0u,
                     .silence_ms = OM_SLAVE_SILENCE_MS_DEFAULT,
                     .log_level = OM_LOG_INFO};
    for (int i = 1; i < argc; i++) {
        const char *opt = argv[i];
        if (strcmp(opt, "--help") == 0 || strcmp(opt, "-h") == 0) {
            usage(stdout);
            exit(0);
        }
        if (i + 1 >= argc) {
            (void)fprintf(stderr, "omnirt-slave: %s needs a value\n", opt);
            return -1;
        }
        const char *v = argv[++i];
        unsigned long n = 0;
        if (strcmp(opt, "--robot") == 0) {
            a->robot = v;
        } else if (strcmp(opt, "--wheel") == 0) {
            if (parse_uint(v, 1, 255, &n) != 0) {
                (void)fprintf(stderr, "omnirt-slave: --wheel must be 1..255, got %s\n", v);
                return -1;
            }
            a->wheel = (uint8_t)n;
        } else if (strcmp(opt, "--connect") == 0) {
            a->connect = v;
        } else if (strcmp(opt, "--hal") == 0) {
            if (strcmp(v, "sim") != 0) {
                (void)fprintf(stderr, "omnirt-slave: --hal %s: this build has only the sim HAL\n", v);
                return -1;
            }
        } else if (strcmp(opt, "--prefix") == 0) {
            a->prefix = v;
        } else if (strcmp(opt, "--config") == 0) {
            a->config = v;
        } else if (strcmp(opt, "--clock") == 0) {
            if (strcmp(v, "auto") == 0) {
                a->clock = APP_CLOCK_AUTO;
            } else if (strcmp(v, "lockstep") == 0) {
                a->clock = APP_CLOCK_LOCKSTEP;
            } else if (strcmp(v, "realtime") == 0) {
                a->clock = APP_CLOCK_REALTIME;
            } else {
                (void)fprintf(stderr, "omnirt-slave: --clock must be auto, lockstep or realtime\n");
                return -1;
            }
        } else if (strcmp(opt, "--pid-hz") == 0) {
            if (parse_uint(v, 10, 20000, &n) != 0) {
                (void)fprintf(stderr, "omnirt-slave: --pid-hz must be 10..20000, got %s\n", v);
                return -1;
            }
            a->pid_hz = (uint32_t)n;
        } else if (strcmp(opt, "--silence-ms") == 0) {
            if (parse_uint(v, 0, 600000, &n) != 0) {
                (void)fprintf(stderr, "omnirt-slave: --silence-ms must be 0..600000, got %s\n", v);
                return -1;
            }
            a->silence_ms = (uint32_t)n;
        } else if (strcmp(opt, "--stamp-check") == 0) {
            a->stamp_check = strcmp(v, "on") == 0 ? 1 : (strcmp(v, "off") == 0 ? 0 : -1);
            if (a->stamp_check < 0 && strcmp(v, "auto") != 0) {
                (void)fprintf(stderr, "omnirt-slave: --stamp-check must be auto, on or off\n");
                return -1;
            }
        } else if (strcmp(opt, "--log-level") == 0) {
            static const char *const names[] = {"error", "warn", "info", "debug"};
            bool ok = false;
            for (unsigned k = 0; k < 4u; k++) {
                if (strcmp(v, names[k]) == 0) {
                    a->log_level = (om_log_level_t)k;
                    ok = true;
                }
            }
            if (!ok) {
                (void)fprintf(stderr, "omnirt-slave: bad --log-level %s\n", v);
                return -1;
            }
        } else {
            (void)fprintf(stderr, "omnirt-slave: unknown option %s\n", opt);
            return -1;
        }
    }
    if (a->robot == NULL || a->wheel == 0u || a->connect == NULL) {
        (void)fprintf(stderr, "omnirt-slave: --robot, --wheel and --connect are required\n");
        return -1;
    }
    return 0;
}

/* Drive the motor with the step's result; a failed delivery is reported as FAULT_HAL. */
static void apply(const om_wheel_out_t *out) {
    om_wheel_set_hal_fault(&g_slave.wheel, om_hal_drive(out->duty, out->enabled) != OM_OK);
}

/* SimEncoder callback, inside zw_poll: in lockstep, step and answer right here. */
static void on_tick(const om_sim_encoder_t *tick, void *ctx) {
    app_t *app = ctx;
    const bool lockstep = app->args.clock == APP_CLOCK_LOCKSTEP ||
                          (app->args.clock == APP_CLOCK_AUTO && tick->lockstep != 0u);
    app->realtime_ticks = !lockstep && app->args.clock == APP_CLOCK_AUTO;
    if (app->args.stamp_check < 0) {
        /* auto: stamps share our time base only in lockstep (both sides on sim time) */
        om_wheel_set_stamp_check(&g_slave.wheel, lockstep);
    }
    if (!lockstep || g_stop) {
        return; /* realtime: the main loop steps with the latest count */
    }
    om_wheel_out_t out;
    om_slave_step(&g_slave, tick->stamp_ns, tick->count, &out);
    apply(&out);
    app->steps++;
}

static void sleep_until_ns(int64_t deadline) {
    const struct timespec ts = {(time_t)(deadline / 1000000000LL), (long)(deadline % 1000000000LL)};
    (void)clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
}

int main(int argc, char **argv) {
    app_t *app = &g_app;
    if (parse_args(argc, argv, &app->args) != 0) {
        usage(stderr);
        return 2;
    }
    om_hal_set_log_level(app->args.log_level);
    om_cfg_default(&app->cfg);
    uint32_t pid_hz = 1000u;
    if (app->args.config != NULL) {
        char err[256];
        if (om_cfgfile_load(app->args.config, app->args.wheel, &app->cfg, &pid_hz, err, sizeof err) != 0) {
            (void)fprintf(stderr, "omnirt-slave: %s\n", err);
            return 2;
        }
    }
    if (app->args.pid_hz != 0u) {
        pid_hz = app->args.pid_hz;
    }
    const char *bad = NULL;
    const om_err_t crc = om_cfg_check(&app->cfg, &bad);
    if (crc != OM_OK) {
        (void)fprintf(stderr, "omnirt-slave: configuration: %s out of range (error %d)\n",
                      bad != NULL ? bad : "?", crc);
        return 2;
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    (void)sigemptyset(&sa.sa_mask);
    (void)sigaction(SIGINT, &sa, NULL);
    (void)sigaction(SIGTERM, &sa, NULL);
    (void)signal(SIGPIPE, SIG_IGN);

    if (om_hal_init(app->args.wheel) != OM_OK) {
        return 1;
    }
    /* Stamps share our time base in lockstep (sim time); realtime masters may be elsewhere. */
    const bool stamp_check = app->args.stamp_check >= 0 ? app->args.stamp_check == 1
                                                         : app->args.clock != APP_CLOCK_REALTIME;
    const om_slave_params_t params = {
        .prefix = app->args.prefix, .robot = app->args.robot, .locator = app->args.connect,
        .config = &app->cfg, .wheel = app->args.wheel, .stamp_check = stamp_check,
        .live_clock = app->args.clock == APP_CLOCK_REALTIME, .silence_ms = app->args.silence_ms};
    int zrc = 0;
    const om_err_t orc = om_slave_open(&g_slave, &params, zw_plat_now_ms(), &zrc);
    if (orc != OM_OK) {
        om_hal_log(OM_LOG_ERROR, "cannot start (error %d; is %s a tcp/HOST:PORT locator, are the keys "
                   "shorter than %d bytes?)", orc, app->args.connect, ZW_MAX_KEY_LEN);
        return 2;
    }
    if (om_hal_sim_attach(&g_slave.zs, app->args.prefix, app->args.robot, on_tick, app) != OM_OK) {
        om_hal_log(OM_LOG_ERROR, "cannot declare the sim keys");
        om_slave_close(&g_slave);
        return 2;
    }
    if (om_slave_declare_alive(&g_slave) != OM_OK) {
        om_hal_log(OM_LOG_ERROR, "cannot declare the liveliness token");
        om_slave_close(&g_slave);
        return 2;
    }
    om_hal_log(OM_LOG_INFO, "robot %s wheel %u %s %s, clock %s, pid %u Hz, stamp check %s",
               app->args.robot, (unsigned)app->args.wheel, app->args.connect,
               zrc == 0 ? "connected" : "not reachable yet (retrying)",
               app->args.clock == APP_CLOCK_AUTO ? "auto" : (app->args.clock == APP_CLOCK_LOCKSTEP ? "lockstep" : "realtime"),
               (unsigned)pid_hz, stamp_check ? "on" : "off");

    om_hal_log(OM_LOG_INFO, "config%s%s: kp %g ki %g kd %g kv %g ks %g, duty <= %g, accel %g rad/s2, "
               "max %g rad/s, %g counts/rev %u-bit, watchdog %u/%u ms, report %u Hz, flags 0x%x",
               app->args.config != NULL ? " from " : " built-in", app->args.config != NULL ? app->args.config : "",
               (double)app->cfg.kp, (double)app->cfg.ki, (double)app->cfg.kd, (double)app->cfg.kv,
               (double)app->cfg.ks, (double)app->cfg.duty_limit, (double)app->cfg.accel_limit,
               (double)app->cfg.max_speed, (double)app->cfg.counts_per_rev, (unsigned)app->cfg.encoder_bits,
               (unsigned)app->cfg.ramp_ms, (unsigned)app->cfg.disable_ms, (unsigned)app->cfg.report_hz,
               (unsigned)app->cfg.flags);
    const int64_t period = 1000000000LL / (int64_t)pid_hz;
    int64_t next_step = om_hal_now_ns();
    while (!g_stop) {
        const bool realtime = app->args.clock == APP_CLOCK_REALTIME || app->realtime_ticks;
        if (!realtime) {
            /* Lockstep: everything happens in callbacks; wake on data at once. */
            (void)om_slave_poll(&g_slave, zw_plat_now_ms(), 50u);
            continue;
        }
        int64_t now = om_hal_now_ns();
        if (now >= next_step) {
            uint32_t raw = 0;
            if (om_hal_encoder_read(&raw) == OM_OK) {
                om_wheel_out_t out;
                om_slave_set_now(&g_slave, now);
                om_slave_step(&g_slave, now, raw, &out);
                apply(&out);
                app->steps++;
            }
            next_step += period;
            if (now - next_step > period) {
                next_step = now + period; /* overrun: skip, never burst */
            }
        }
        now = om_hal_now_ns();
        const int64_t wait = next_step - now;
        (void)om_slave_poll(&g_slave, zw_plat_now_ms(), wait >= 1000000 ? (uint32_t)(wait / 1000000) : 0u);
        if (next_step - om_hal_now_ns() > 0 && next_step - om_hal_now_ns() < 1000000) {
            sleep_until_ns(next_step); /* sub-ms remainder of the PID period */
        }
    }

    om_hal_log(OM_LOG_INFO, "stopping after %u steps: motor off; bad SimEncoder payloads %u", (unsigned)app->steps,
               (unsigned)om_hal_sim_rx_bad());
    if (om_hal_drive(0.0f, false) != OM_OK) {
        om_hal_log(OM_LOG_WARN, "final drive not delivered (no session)");
    }
    om_slave_close(&g_slave);
    return 0;
}
