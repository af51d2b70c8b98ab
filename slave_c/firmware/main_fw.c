/* main_fw.c - the slave firmware for an STM32F4 board carrying one to four wheels.
 *
 * Baked settings (slave_c/firmware/build-firmware writes them into om_fw_settings.h from the
 * robot file): OM_FW_ROBOT, OM_FW_PREFIX, OM_FW_LINK ("serial/link#baudrate=N"), OM_FW_WHEELS
 * ({1, 2, 3, 4}), OM_FW_NWHEELS, OM_FW_PID_HZ, OM_FW_CONFIGS (each wheel's WheelConfig from the
 * robot file: the gains run before the master's push, which still updates them), OM_FW_SALT.
 *
 * The control step of every slot runs in the SysTick interrupt at OM_FW_PID_HZ, so a link stall
 * never delays a motor loop or its watchdog. The main loop runs the Zenoh session over the
 * serial link and the state reports; setpoints and configs reach the cores inside
 * om_board_lock() critical sections (a few hundred cycles).
 */
#include "om_board.h"
#ifdef OM_FW_BOARD_MSG_NAME
#include "omni/om_boardmsg.h"
#endif
#include "om_fw_settings.h"
#include "omni/om_cfg.h"
#include "omni/om_hal.h"
#include "omni/om_slave.h"

#ifndef OM_FW_ROBOT
#error "OM_FW_ROBOT not set: build with slave_c/firmware/build-firmware"
#endif
#ifndef OM_FW_PREFIX
#define OM_FW_PREFIX "omni"
#endif

_Static_assert(OM_FW_NWHEELS >= 1 && OM_FW_NWHEELS <= OM_BOARD_SLOTS, "the board has fewer wheel slots");

static const uint8_t g_wheels[OM_FW_NWHEELS] = OM_FW_WHEELS;
#ifdef OM_FW_CONFIGS
static const om_wheel_config_t g_baked[OM_FW_NWHEELS] = OM_FW_CONFIGS;
#endif
static om_wheel_config_t g_configs[OM_FW_NWHEELS];
static zw_session_t g_zs;
static om_slave_t g_slave[OM_FW_NWHEELS];
#ifdef OM_FW_BOARD_MSG_NAME
static om_boardmsg_t g_bm; /* one BoardSetpoint in, one BoardState out per period */
#endif

static int64_t g_last_step_ns = -1;
#if OM_BOARD_QEMU
static int64_t g_count_time[OM_FW_NWHEELS];
static om_wheel_out_t g_out[OM_FW_NWHEELS];
#endif

/* SysTick: one control step per slot with the live counter, straight to its driver. A tick that
 * comes less than half a period after the last step is a timer catching up (QEMU holds the
 * emulated CPU while a USART transmits, then delivers the missed ticks at once): stepping on it
 * would divide a count change by almost no time. It is skipped; the drive stays as it was. */
static void control_tick(void) {
    const int64_t now = om_board_now_ns();
    if (g_last_step_ns >= 0 && now - g_last_step_ns < (int64_t)(500000000u / OM_FW_PID_HZ)) {
        return;
    }
    g_last_step_ns = now;
    for (uint8_t i = 0; i < OM_FW_NWHEELS; i++) {
        uint32_t raw = 0;
#if OM_BOARD_QEMU
        /* The simulator's count arrives over a USART when the host answers: step on the time it
         * arrived, once per count (a tick with no new count re-sends the last drive, which is
         * also what asks the host for the next count). */
        if (om_hal_encoder_read(i, &raw) == OM_OK) {
            const int64_t t = om_hal_qemu_count_time(i);
            if (t != g_count_time[i]) {
                g_count_time[i] = t;
                om_wheel_step(&g_slave[i].wheel, t, raw, &g_out[i]);
            }
        }
        om_wheel_set_hal_fault(&g_slave[i].wheel, om_hal_drive(i, g_out[i].duty, g_out[i].enabled) != OM_OK);
#else
        om_wheel_out_t out = {0.0f, false};
        if (om_hal_encoder_read(i, &raw) == OM_OK) {
            om_wheel_step(&g_slave[i].wheel, now, raw, &out);
        }
        om_wheel_set_hal_fault(&g_slave[i].wheel, om_hal_drive(i, out.duty, out.enabled) != OM_OK);
#endif
    }
}

static void halt(void) {
    for (;;) {
        __asm volatile("wfi");
    }
}

int main(void) {
    om_board_init();
    if (om_hal_init(g_wheels, OM_FW_NWHEELS) != OM_OK) {
        halt();
    }
    for (uint8_t i = 0; i < OM_FW_NWHEELS; i++) {
#ifdef OM_FW_CONFIGS
        g_configs[i] = g_baked[i];
#else
        om_cfg_default(&g_configs[i]);
        g_configs[i].encoder_bits = 32u; /* the HAL extends 16-bit timers */
#endif
    }
    int zrc = 0;
    /* Slot 0 opens the session (at most zw's connect timeout, drivers off meanwhile); the other
     * slots declare their keys on it. */
    for (uint8_t i = 0; i < OM_FW_NWHEELS; i++) {
        const om_slave_params_t params = {
            .prefix = OM_FW_PREFIX, .robot = OM_FW_ROBOT, .locator = OM_FW_LINK,
            .session = &g_zs, .open_session = i == 0u, .config = &g_configs[i],
            .wheel = g_wheels[i], .stamp_check = false, .live_clock = true,
            .lock = om_board_lock, .unlock = om_board_unlock, .silence_ms = OM_SLAVE_SILENCE_MS_DEFAULT,
#ifdef OM_FW_AUTH_USER
            .auth_user = OM_FW_AUTH_USER, .auth_password = OM_FW_AUTH_PASSWORD,
#endif
        };
        int rc = 0;
        if (om_slave_open(&g_slave[i], &params, om_board_now_ms(), &rc) != OM_OK) {
            om_hal_log(OM_LOG_ERROR, "bad baked settings: check OM_FW_* and key lengths");
            halt();
        }
        om_wheel_set_loop_hz(&g_slave[i].wheel, (uint16_t)OM_FW_PID_HZ); /* SysTick is fixed at build */
        if (i == 0u) {
            zrc = rc;
        }
    }
#ifdef OM_FW_BOARD_MSG_NAME
    {
        om_slave_t *slots[OM_FW_NWHEELS];
        for (uint8_t i = 0; i < OM_FW_NWHEELS; i++) {
            slots[i] = &g_slave[i];
        }
        if (om_boardmsg_open(&g_bm, OM_FW_PREFIX, OM_FW_ROBOT, OM_FW_BOARD_MSG_NAME, slots, OM_FW_NWHEELS) != OM_OK) {
            om_hal_log(OM_LOG_ERROR, "bad baked board name or key lengths");
            halt();
        }
    }
#endif
    /* The tick runs from here on: a reconnect may block the main loop, never the motors. */
    om_board_set_tick(control_tick);
    for (uint8_t i = 0; i < OM_FW_NWHEELS; i++) {
        if (om_slave_declare_alive(&g_slave[i]) != OM_OK) {
            om_hal_log(OM_LOG_ERROR, "cannot declare wheel %u's token", (unsigned)g_wheels[i]);
        }
    }
    om_hal_log(OM_LOG_INFO, "%s: %u wheels of %s on %s (%s)", OM_BOARD_NAME, (unsigned)OM_FW_NWHEELS,
               OM_FW_ROBOT, OM_FW_LINK, zrc == 0 ? "connected" : "retrying");
    for (;;) {
        const uint64_t now_ms = om_board_now_ms();
        for (uint8_t i = 0; i < OM_FW_NWHEELS; i++) {
            (void)om_slave_poll(&g_slave[i], now_ms, 0u);
        }
        const int64_t now = om_board_now_ns();
        for (uint8_t i = 0; i < OM_FW_NWHEELS; i++) {
            om_slave_report(&g_slave[i], now);
        }
#ifdef OM_FW_BOARD_MSG_NAME
        om_boardmsg_report(&g_bm, now);
#endif
        __asm volatile("wfi"); /* until the next SysTick or USART interrupt */
    }
}
