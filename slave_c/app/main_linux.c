/* main_linux.c - omnirt-slave: one board's wheel slaves (1 to 4) as a Linux process, on the
 * sim HAL.
 *
 *   omnirt-slave --robot NAME|FILE.toml (--wheel N | --wheels 1,2,3,4) --connect LOCATOR [--hal sim]
 *                [--sim-connect LOCATOR] [--prefix omni] [--config FILE]
 *                [--clock auto|lockstep|realtime] [--pid-hz HZ] [--stamp-check auto|on|off]
 *                [--silence-ms MS] [--board NAME] [--user NAME --password-file FILE]
 *                [--log-level error|warn|info|debug]
 *
 * LOCATOR: tcp/HOST:PORT, serial/DEVICE#baudrate=N or unixsock-stream/PATH. Every wheel of the
 * board shares the session to --connect; the sim HAL's traffic goes on its own session to
 * --sim-connect (required with a serial --connect: only a board's real traffic crosses its
 * line), else on the board's.
 * --board NAME: the wheels take one BoardSetpoint and send one BoardState per period on
 * board/NAME/... (om_boardmsg.h), for links too slow for a message per wheel.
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
#include <sys/stat.h>
#include <time.h>

#include "om_cfgfile.h"
#include "om_hal_sim.h"
#include "omni/om_cfg.h"
#include "omni/om_boardmsg.h"
#include "omni/om_hal.h"
#include "omni/om_slave.h"

typedef enum { APP_CLOCK_AUTO, APP_CLOCK_LOCKSTEP, APP_CLOCK_REALTIME } app_clock_t;

typedef struct {
    const char *robot;
    const char *connect;
    const char *sim_connect;
    const char *prefix;
    const char *config;
    const char *board; /* NULL: a message per wheel */
    const char *user;  /* usrpwd credentials (--user, --password-file) */
    const char *password_file;
    bool print_config; /* --print-config: print each wheel's start-up configuration and exit */
    app_clock_t clock;
    int stamp_check; /* -1 auto, 0 off, 1 on */
    uint32_t pid_hz;
    uint32_t silence_ms;
    uint8_t wheels[OM_HAL_MAX_WHEELS];
    uint8_t n;
    om_log_level_t log_level;
} app_args_t;

/* A lockstep tick waiting for the master's setpoint of the period before it (see setpoint_due). */
typedef struct {
    om_sim_encoder_t tick;
    int64_t due_ns;
    uint64_t since_ms;
    bool valid;
} deferred_t;

typedef struct {
    app_args_t args;
    om_wheel_config_t cfg[OM_HAL_MAX_WHEELS];
    bool realtime_ticks; /* auto: the last SimEncoder had lockstep = 0 */
    uint32_t steps;
    int64_t awaited_ns[OM_HAL_MAX_WHEELS]; /* lockstep: the setpoint stamp last waited for */
    int64_t stepped_ns[OM_HAL_MAX_WHEELS]; /* lockstep: the tick each slot last stepped */
    deferred_t deferred[OM_HAL_MAX_WHEELS];
    uint32_t await_timeouts;
} app_t;

static volatile sig_atomic_t g_stop = 0;
static zw_session_t g_zs;     /* the board's session: large, static, never on the stack */
static zw_session_t g_sim_zs; /* the sim HAL's own session (with --sim-connect) */
static om_slave_t g_slave[OM_HAL_MAX_WHEELS];
static om_boardmsg_t g_board;
static app_t g_app;

static void on_signal(int sig) {
    (void)sig;
    g_stop = 1;
}

static void usage(FILE *f) {
    (void)fprintf(f,
                  "usage: omnirt-slave --robot NAME|FILE.toml (--wheel N | --wheels 1,2,3,4) --connect LOCATOR\n"
                  "                    [--hal sim] [--sim-connect LOCATOR] [--prefix omni] [--config FILE]\n"
                  "                    [--clock auto|lockstep|realtime] [--pid-hz HZ]\n"
                  "                    [--stamp-check auto|on|off] [--silence-ms MS] [--board NAME]\n"
                  "                    [--user NAME --password-file FILE] [--print-config]\n"
                  "                    [--log-level error|warn|info|debug]\n"
                  "  LOCATOR: tcp/HOST:PORT, serial/DEVICE#baudrate=N (e.g. serial//dev/ttyACM0#baudrate=921600)\n"
                  "  or unixsock-stream/PATH (a Unix socket: the simulator's lane, omnirt sim --lane-listen)\n"
                  "  --wheels: the board's wheels (1 to %u), all on one session; the sim HAL goes on\n"
                  "  --sim-connect's session (required with a serial --connect), else on the board's.\n"
                  "  --board: one BoardSetpoint/BoardState per period on board/NAME/... for all the wheels.\n",
                  (unsigned)OM_HAL_MAX_WHEELS);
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

/* "1,2,3,4": distinct wheel numbers, 1 to OM_HAL_MAX_WHEELS of them. */
static int parse_wheels(const char *v, app_args_t *a) {
    char buf[64];
    if (strlen(v) >= sizeof buf) {
        (void)fprintf(stderr, "omnirt-slave: --wheels %s: too long\n", v);
        return -1;
    }
    strcpy(buf, v);
    a->n = 0;
    for (char *save = NULL, *tok = strtok_r(buf, ",", &save); tok != NULL; tok = strtok_r(NULL, ",", &save)) {
        unsigned long n = 0;
        if (parse_uint(tok, 1, 255, &n) != 0) {
            (void)fprintf(stderr, "omnirt-slave: --wheels: %s is not a wheel number 1..255\n", tok);
            return -1;
        }
        if (a->n == OM_HAL_MAX_WHEELS) {
            (void)fprintf(stderr, "omnirt-slave: --wheels: a board carries at most %u wheels\n",
                          (unsigned)OM_HAL_MAX_WHEELS);
            return -1;
        }
        for (uint8_t i = 0; i < a->n; i++) {
            if (a->wheels[i] == (uint8_t)n) {
                (void)fprintf(stderr, "omnirt-slave: --wheels: wheel %lu twice\n", n);
                return -1;
            }
        }
        a->wheels[a->n++] = (uint8_t)n;
    }
    if (a->n == 0u) {
        (void)fprintf(stderr, "omnirt-slave: --wheels needs at least one wheel number\n");
        return -1;
    }
    return 0;
}

static int parse_args(int argc, char **argv, app_args_t *a) {
    *a = (app_args_t){.prefix = "omni", .clock = APP_CLOCK_AUTO, .stamp_check = -1, .pid_hz = 0u,
                     .silence_ms = OM_SLAVE_SILENCE_MS_DEFAULT,
                     .log_level = OM_LOG_INFO};
    for (int i = 1; i < argc; i++) {
        const char *opt = argv[i];
        if (strcmp(opt, "--print-config") == 0) {
            a->print_config = true;
            continue;
        }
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
            a->wheels[0] = (uint8_t)n;
            a->n = 1;
        } else if (strcmp(opt, "--wheels") == 0) {
            if (parse_wheels(v, a) != 0) {
                return -1;
            }
        } else if (strcmp(opt, "--connect") == 0) {
            a->connect = v;
        } else if (strcmp(opt, "--sim-connect") == 0) {
            a->sim_connect = v;
        } else if (strcmp(opt, "--hal") == 0) {
            if (strcmp(v, "sim") != 0) {
                (void)fprintf(stderr, "omnirt-slave: --hal %s: this build has only the sim HAL\n", v);
                return -1;
            }
        } else if (strcmp(opt, "--prefix") == 0) {
            a->prefix = v;
        } else if (strcmp(opt, "--board") == 0) {
            a->board = v;
        } else if (strcmp(opt, "--user") == 0) {
            a->user = v;
        } else if (strcmp(opt, "--password-file") == 0) {
            a->password_file = v;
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
    if (a->robot != NULL && a->config == NULL && strlen(a->robot) > 5u &&
        strcmp(a->robot + strlen(a->robot) - 5u, ".toml") == 0) {
        /* --robot FILE: the robot file gives the name and the configuration */
        static char name[64];
        char err[256];
        if (om_cfgfile_robot_name(a->robot, name, sizeof name, err, sizeof err) != 0) {
            (void)fprintf(stderr, "omnirt-slave: --robot %s\n", err);
            return -1;
        }
        a->config = a->robot;
        a->robot = name;
    }
    if (a->print_config && a->robot != NULL && a->n != 0u) {
        return 0; /* nothing to connect to */
    }
    if (a->robot == NULL || a->n == 0u || a->connect == NULL) {
        (void)fprintf(stderr, "omnirt-slave: --robot, --wheel (or --wheels) and --connect are required\n");
        return -1;
    }
    if ((a->user == NULL) != (a->password_file == NULL)) {
        (void)fprintf(stderr, "omnirt-slave: --user and --password-file go together\n");
        return -1;
    }
    if (strncmp(a->connect, "serial/", 7u) == 0 && a->sim_connect == NULL) {
        (void)fprintf(stderr, "omnirt-slave: a serial --connect needs --sim-connect LOCATOR (tcp/ or unixsock-stream/) for the "
                              "sim HAL (only the board's own traffic crosses its line)\n");
        return -1;
    }
    return 0;
}

/* The password: the first line of a file only its owner may read (as ssh wants of its keys). */
static char g_password[ZW_AUTH_MAX + 1];

static int read_password(const char *path) {
    struct stat st;
    if (stat(path, &st) != 0) {
        (void)fprintf(stderr, "omnirt-slave: --password-file %s: %s\n", path, strerror(errno));
        return -1;
    }
    if ((st.st_mode & 077u) != 0u) {
        (void)fprintf(stderr, "omnirt-slave: --password-file %s: readable by others (mode %03o); "
                              "chmod 600 it\n", path, (unsigned)(st.st_mode & 0777u));
        return -1;
    }
    FILE *f = fopen(path, "r");
    if (f == NULL || fgets(g_password, (int)sizeof g_password, f) == NULL) {
        (void)fprintf(stderr, "omnirt-slave: --password-file %s: cannot read a password\n", path);
        if (f != NULL) {
            (void)fclose(f);
        }
        return -1;
    }
    (void)fclose(f);
    g_password[strcspn(g_password, "\r\n")] = '\0';
    if (g_password[0] == '\0') {
        (void)fprintf(stderr, "omnirt-slave: --password-file %s: empty password\n", path);
        return -1;
    }
    return 0;
}

/* --print-config: every WheelConfig field of each wheel, "wheel N FIELD VALUE" a line (the
 * schema's defaults, then the --config file's values; tests compare them with the master's). */
static void print_configs(const app_t *app) {
    const om_msg_desc_t *d = om_msg_desc_find("WheelConfig");
    for (uint8_t i = 0; d != NULL && i < app->args.n; i++) {
        const char *base = (const char *)&app->cfg[i];
        for (size_t k = 0; k < d->field_count; k++) {
            const om_field_desc_t *f = &d->fields[k];
            const void *p = base + f->offset;
            switch (f->type) {
            case OM_T_F32: {
                float v;
                memcpy(&v, p, sizeof v);
                (void)printf("wheel %u %s %.9g\n", (unsigned)app->args.wheels[i], f->name, (double)v);
                break;
            }
            case OM_T_U8:
                (void)printf("wheel %u %s %u\n", (unsigned)app->args.wheels[i], f->name, (unsigned)*(const uint8_t *)p);
                break;
            case OM_T_U16: {
                uint16_t v;
                memcpy(&v, p, sizeof v);
                (void)printf("wheel %u %s %u\n", (unsigned)app->args.wheels[i], f->name, (unsigned)v);
                break;
            }
            case OM_T_U32: {
                uint32_t v;
                memcpy(&v, p, sizeof v);
                (void)printf("wheel %u %s %lu\n", (unsigned)app->args.wheels[i], f->name, (unsigned long)v);
                break;
            }
            default:
                break;
            }
        }
    }
}

/* Drive slot's motor with the step's result; a failed delivery is reported as FAULT_HAL. */
static void apply(uint8_t slot, const om_wheel_out_t *out) {
    om_wheel_set_hal_fault(&g_slave[slot].wheel, om_hal_drive(slot, out->duty, out->enabled) != OM_OK);
}

/* Lockstep: the master's setpoint of its period T and the simulator's encoder of tick T+1 reach a
 * slave by different paths (two routers with the sim HAL on its own session; on one session, a
 * router that does not keep the order of what its own session sends and what it forwards), and
 * the encoder can win. The simulator does not pass T before the master acked it, and the master
 * acks after it sent its setpoints, so when T+1's encoder says a participant acted on T
 * (SIM_ENCODER_AFTER_PARTICIPANT) and the setpoints so far came every P with the next one due at
 * T, that setpoint exists: the tick is deferred until it is in (the main loop keeps polling)
 * rather than stepped on the one before. A master that died acts on nothing and is not waited
 * for; a participant that acted but is no master (it sent no setpoint) is waited for at most
 * AWAIT_MS of wall time, once per stamp (counted, printed at exit), and the tick then steps as it
 * always did. */
#define AWAIT_MS 1000u
#define AWAIT_MAX_PERIOD_NS (100LL * 1000000LL)

/* The stamp of the setpoint the tick must wait for on slot, or 0 for none. */
static int64_t setpoint_due(app_t *app, uint8_t slot, const om_sim_encoder_t *tick) {
    const om_wheel_t *w = &g_slave[slot].wheel;
    const int64_t last = w->rx_stamp_ns;
    const int64_t period = last - w->rx_prev_stamp_ns;
    if ((tick->lockstep & OM_SIM_ENCODER_AFTER_PARTICIPANT) == 0u || w->rx_prev_stamp_ns == 0 || period <= 0 ||
        period > AWAIT_MAX_PERIOD_NS || !w->stepped) {
        return 0;
    }
    const int64_t due = last + period;
    /* The participant acted on the tick before this one: the one this wheel stepped last. */
    if (w->now_ns != due || tick->stamp_ns <= due || app->awaited_ns[slot] == due) {
        return 0;
    }
    app->awaited_ns[slot] = due; /* once: a stamp that never comes is not waited for again */
    return due;
}

/* Step slot on a lockstep tick and answer it. */
static void step_tick(app_t *app, uint8_t slot, const om_sim_encoder_t *tick) {
    om_wheel_out_t out;
    om_slave_step(&g_slave[slot], tick->stamp_ns, tick->count, &out);
    apply(slot, &out);
    app->steps++;
    app->stepped_ns[slot] = tick->stamp_ns;
    if (app->args.board == NULL) {
        return;
    }
    for (uint8_t i = 0; i < app->args.n; i++) {
        if (app->stepped_ns[i] != tick->stamp_ns) {
            return; /* the board reports once every slot has stepped this tick */
        }
    }
    om_boardmsg_report(&g_board, tick->stamp_ns);
}

/* Step the deferred ticks whose setpoint came, or whose wait is over. */
static void run_deferred(app_t *app) {
    for (uint8_t i = 0; i < app->args.n; i++) {
        deferred_t *d = &app->deferred[i];
        if (!d->valid) {
            continue;
        }
        if (g_slave[i].wheel.rx_stamp_ns < d->due_ns && !g_stop) {
            if (zw_plat_now_ms() - d->since_ms < AWAIT_MS) {
                continue;
            }
            app->await_timeouts++;
        }
        d->valid = false;
        step_tick(app, i, &d->tick);
    }
}

static bool any_deferred(const app_t *app) {
    for (uint8_t i = 0; i < app->args.n; i++) {
        if (app->deferred[i].valid) {
            return true;
        }
    }
    return false;
}

/* SimEncoder callback, inside zw_poll: in lockstep, step and answer right here (or defer). */
static void on_tick(uint8_t slot, const om_sim_encoder_t *tick, void *ctx) {
    app_t *app = ctx;
    const bool lockstep = app->args.clock == APP_CLOCK_LOCKSTEP ||
                          (app->args.clock == APP_CLOCK_AUTO && tick->lockstep != 0u);
    app->realtime_ticks = !lockstep && app->args.clock == APP_CLOCK_AUTO;
    if (app->args.stamp_check < 0) {
        /* auto: stamps share our time base only in lockstep (both sides on sim time) */
        om_wheel_set_stamp_check(&g_slave[slot].wheel, lockstep);
    }
    om_wheel_set_hold_ahead(&g_slave[slot].wheel, lockstep);
    if (!lockstep || g_stop) {
        return; /* realtime: the main loop steps with the latest count */
    }
    deferred_t *d = &app->deferred[slot];
    if (d->valid) {
        return; /* the same tick again (the simulator re-sends to a silent slave): still waiting */
    }
    const int64_t due = setpoint_due(app, slot, tick);
    if (due != 0 && g_slave[slot].wheel.rx_stamp_ns < due) {
        *d = (deferred_t){.tick = *tick, .due_ns = due, .since_ms = zw_plat_now_ms(), .valid = true};
        return;
    }
    step_tick(app, slot, tick);
}

/* Poll the board's session and the sim HAL's own, if any, waiting up to timeout_ms on one of
 * them and looking at the other without waiting. In lockstep the sim's ticks drive everything:
 * wait on the sim session; a deferred tick waits on the board's (on_board), where its setpoint
 * comes. */
static void poll_sessions(uint32_t timeout_ms, bool on_board) {
    const app_t *app = &g_app;
    const bool sim = app->args.sim_connect != NULL;
    if (sim && !on_board) {
        const zw_result_t rc = zw_poll(&g_sim_zs, zw_plat_now_ms(), timeout_ms);
        (void)rc; /* the session reconnects by itself; the board's session is what the slaves watch */
        timeout_ms = 0u;
    }
    for (uint8_t i = 0; i < app->args.n; i++) {
        (void)om_slave_poll(&g_slave[i], zw_plat_now_ms(), i == 0u ? timeout_ms : 0u);
    }
    if (sim && on_board) {
        const zw_result_t rc = zw_poll(&g_sim_zs, zw_plat_now_ms(), 0u);
        (void)rc;
    }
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
    const uint8_t n = app->args.n;
    om_hal_set_log_level(app->args.log_level);
    uint32_t pid_hz = 1000u;
    for (uint8_t i = 0; i < n; i++) {
        om_cfg_default(&app->cfg[i]);
        if (app->args.config != NULL) {
            char err[256];
            if (om_cfgfile_load(app->args.config, app->args.wheels[i], &app->cfg[i], &pid_hz, err, sizeof err) != 0) {
                (void)fprintf(stderr, "omnirt-slave: %s\n", err);
                return 2;
            }
        }
        const char *bad = NULL;
        const om_err_t crc = om_cfg_check(&app->cfg[i], &bad);
        if (crc != OM_OK) {
            (void)fprintf(stderr, "omnirt-slave: %s: wheel %u: %s %s (error %d; the ranges are in "
                          "schemas/messages.toml, WheelConfig)\n",
                          app->args.config != NULL ? app->args.config : "built-in configuration",
                          (unsigned)app->args.wheels[i], bad != NULL ? bad : "?",
                          crc == OM_ERR_CFG_ORDER ? "must be greater than ramp_ms" : "out of range", crc);
            return 2;
        }
    }
    if (app->args.pid_hz != 0u) {
        pid_hz = app->args.pid_hz;
        for (uint8_t i = 0; i < n; i++) {
            app->cfg[i].pid_hz = (uint16_t)pid_hz;
        }
    }
    if (app->args.print_config) {
        print_configs(app);
        return 0;
    }
    if (app->args.password_file != NULL && read_password(app->args.password_file) != 0) {
        return 2;
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    (void)sigemptyset(&sa.sa_mask);
    (void)sigaction(SIGINT, &sa, NULL);
    (void)sigaction(SIGTERM, &sa, NULL);
    (void)signal(SIGPIPE, SIG_IGN);

    if (om_hal_init(app->args.wheels, n) != OM_OK) {
        return 1;
    }
    /* Stamps share our time base in lockstep (sim time); realtime masters may be elsewhere. */
    const bool stamp_check = app->args.stamp_check >= 0 ? app->args.stamp_check == 1
                                                         : app->args.clock != APP_CLOCK_REALTIME;
    int zrc = 0;
    for (uint8_t i = 0; i < n; i++) {
        const om_slave_params_t params = {
            .prefix = app->args.prefix, .robot = app->args.robot, .locator = app->args.connect,
            .session = &g_zs, .open_session = i == 0u,
            .config = &app->cfg[i], .wheel = app->args.wheels[i], .stamp_check = stamp_check,
            .live_clock = app->args.clock == APP_CLOCK_REALTIME, .silence_ms = app->args.silence_ms,
            .auth_user = app->args.user, .auth_password = app->args.user != NULL ? g_password : NULL};
        int rc = 0;
        const om_err_t orc = om_slave_open(&g_slave[i], &params, zw_plat_now_ms(), &rc);
        if (orc != OM_OK) {
            om_hal_log(OM_LOG_ERROR, "cannot start wheel %u (error %d; is %s a tcp/HOST:PORT, "
                       "serial/DEVICE#baudrate=N or unixsock-stream/PATH locator, are the keys shorter than %d bytes?)",
                       (unsigned)app->args.wheels[i], orc, app->args.connect, ZW_MAX_KEY_LEN);
            return 2;
        }
        if (i == 0u) {
            zrc = rc;
        }
    }
    if (app->args.board != NULL) {
        om_slave_t *slots[OM_HAL_MAX_WHEELS];
        for (uint8_t i = 0; i < n; i++) {
            slots[i] = &g_slave[i];
        }
        const om_err_t brc = om_boardmsg_open(&g_board, app->args.prefix, app->args.robot, app->args.board, slots, n);
        if (brc != OM_OK) {
            om_hal_log(OM_LOG_ERROR, "--board %s: %s", app->args.board,
                       brc == OM_ERR_ARG ? "a board name is 1-32 letters, digits, '-' or '_'"
                                         : "the board's keys do not fit");
            return 2;
        }
    }
    zw_session_t *sim_zs = &g_zs;
    if (app->args.sim_connect != NULL) {
        zw_options_t opts;
        zw_options_default(&opts);
        opts.reconnect = true;
        opts.auth_user = app->args.user; /* the sim HAL's keys are the board's too */
        opts.auth_password = app->args.user != NULL ? g_password : NULL;
        const int rc = zw_open(&g_sim_zs, app->args.sim_connect, &opts, zw_plat_now_ms());
        if (rc == ZW_ERR_ARG) {
            om_hal_log(OM_LOG_ERROR, "--sim-connect %s is not a locator", app->args.sim_connect);
            return 2;
        }
        sim_zs = &g_sim_zs;
    }
    if (om_hal_sim_attach(sim_zs, app->args.prefix, app->args.robot, on_tick, app) != OM_OK) {
        om_hal_log(OM_LOG_ERROR, "cannot declare the sim keys");
        return 2;
    }
    for (uint8_t i = 0; i < n; i++) {
        if (om_slave_declare_alive(&g_slave[i]) != OM_OK) {
            om_hal_log(OM_LOG_ERROR, "cannot declare wheel %u's liveliness token", (unsigned)app->args.wheels[i]);
            return 2;
        }
    }
    om_hal_log(OM_LOG_INFO, "robot %s %s %s %s%s%s, clock %s, pid %u Hz, stamp check %s",
               app->args.robot, om_hal_sim_name(), app->args.connect,
               zrc == 0 ? "connected" : "not reachable yet (retrying)",
               app->args.sim_connect != NULL ? ", sim HAL on " : "",
               app->args.sim_connect != NULL ? app->args.sim_connect : "",
               app->args.clock == APP_CLOCK_AUTO ? "auto" : (app->args.clock == APP_CLOCK_LOCKSTEP ? "lockstep" : "realtime"),
               (unsigned)pid_hz, stamp_check ? "on" : "off");
    for (uint8_t i = 0; i < n; i++) {
        const om_wheel_config_t *c = &app->cfg[i];
        om_hal_log(OM_LOG_INFO, "wheel %u config%s%s: kp %g ki %g kd %g kv %g ks %g, duty <= %g, accel %g rad/s2, "
                   "max %g rad/s, %g counts/rev %u-bit, watchdog %u/%u ms, report %u Hz, flags 0x%x",
                   (unsigned)app->args.wheels[i],
                   app->args.config != NULL ? " from " : " built-in", app->args.config != NULL ? app->args.config : "",
                   (double)c->kp, (double)c->ki, (double)c->kd, (double)c->kv,
                   (double)c->ks, (double)c->duty_limit, (double)c->accel_limit,
                   (double)c->max_speed, (double)c->counts_per_rev, (unsigned)c->encoder_bits,
                   (unsigned)c->ramp_ms, (unsigned)c->disable_ms, (unsigned)c->report_hz,
                   (unsigned)c->flags);
    }
    int64_t period = 1000000000LL / (int64_t)pid_hz;
    for (uint8_t i = 0; i < n; i++) {
        app->stepped_ns[i] = INT64_MIN; /* no tick yet (sim time starts at 0) */
    }
    int64_t next_step = om_hal_now_ns();
    while (!g_stop) {
        const bool realtime = app->args.clock == APP_CLOCK_REALTIME || app->realtime_ticks;
        if (!realtime) {
            /* Lockstep: everything happens in callbacks; wake on data at once. A deferred tick
             * waits on the board's session, where its setpoint comes. */
            const bool deferred = any_deferred(app);
            poll_sessions(deferred ? 1u : 50u, deferred);
            run_deferred(app);
            continue;
        }
        const uint16_t want_hz = g_slave[0].wheel.cfg.pid_hz;
        if (want_hz != 0u && want_hz != pid_hz) {
            /* The master's configuration names the PID rate: a Linux board adopts it. */
            om_hal_log(OM_LOG_INFO, "pid rate %u Hz (was %u Hz), from config %u", (unsigned)want_hz,
                       (unsigned)pid_hz, (unsigned)g_slave[0].wheel.cfg.config_id);
            pid_hz = want_hz;
            period = 1000000000LL / (int64_t)pid_hz;
        }
        int64_t now = om_hal_now_ns();
        if (now >= next_step) {
            for (uint8_t i = 0; i < n; i++) {
                uint32_t raw = 0;
                if (om_hal_encoder_read(i, &raw) == OM_OK) {
                    om_wheel_out_t out;
                    om_slave_set_now(&g_slave[i], now);
                    om_slave_step(&g_slave[i], now, raw, &out);
                    apply(i, &out);
                    app->steps++;
                }
            }
            if (app->args.board != NULL) {
                om_boardmsg_report(&g_board, now);
            }
            next_step += period;
            if (now - next_step > period) {
                next_step = now + period; /* overrun: skip, never burst */
            }
        }
        now = om_hal_now_ns();
        const int64_t wait = next_step - now;
        poll_sessions(wait >= 1000000 ? (uint32_t)(wait / 1000000) : 0u, false);
        if (next_step - om_hal_now_ns() > 0 && next_step - om_hal_now_ns() < 1000000) {
            sleep_until_ns(next_step); /* sub-ms remainder of the PID period */
        }
    }

    om_hal_log(OM_LOG_INFO, "stopping after %u steps: motors off; bad SimEncoder payloads %u; lockstep "
               "setpoints waited for in vain %u", (unsigned)app->steps, (unsigned)om_hal_sim_rx_bad(),
               (unsigned)app->await_timeouts);
    for (uint8_t i = 0; i < n; i++) {
        if (om_hal_drive(i, 0.0f, false) != OM_OK) {
            om_hal_log(OM_LOG_WARN, "final drive of wheel %u not delivered (no session)", (unsigned)app->args.wheels[i]);
        }
    }
    if (app->args.sim_connect != NULL) {
        zw_close(&g_sim_zs);
    }
    for (uint8_t i = n; i-- > 0u;) {
        om_slave_close(&g_slave[i]); /* slot 0, the session's owner, last */
    }
    return 0;
}
