/* main_fw.c - the wheel slave firmware (STM32F4 template).
 *
 * Baked settings (-D, from slave_c/firmware/build-firmware): OM_FW_ROBOT, OM_FW_WHEEL,
 * OM_FW_ENDPOINT ("tcp/A.B.C.D:PORT"), OM_FW_PREFIX, OM_FW_PID_HZ.
 *
 * The control step runs in the SysTick interrupt at OM_FW_PID_HZ, so a network stall (a 2 s
 * connect, a full TCP window) never delays the motor loop or the watchdog. The main loop runs the
 * Zenoh session and the state reports; setpoints and configs reach the core inside
 * om_board_lock() critical sections (a few hundred cycles).
 */
#include "om_board.h"
#include "omni/om_cfg.h"
#include "omni/om_hal.h"
#include "omni/om_slave.h"

#ifndef OM_FW_ROBOT
#error "OM_FW_ROBOT not set: build with slave_c/firmware/build-firmware"
#endif
#ifndef OM_FW_WHEEL
#error "OM_FW_WHEEL not set"
#endif
#ifndef OM_FW_ENDPOINT
#error "OM_FW_ENDPOINT not set"
#endif
#ifndef OM_FW_PREFIX
#define OM_FW_PREFIX "omni"
#endif

_Static_assert(OM_FW_WHEEL >= 1 && OM_FW_WHEEL <= 255, "wheel number 1..255");

static zw_session_t g_zs;
static om_slave_t g_slave;

/* SysTick: one control step with the live counter, straight to the driver. */
static void control_tick(void) {
    uint32_t raw = 0;
    om_wheel_out_t out = {0.0f, false};
    const int64_t now = om_hal_now_ns();
    if (om_hal_encoder_read(0u, &raw) == OM_OK) {
        om_wheel_step(&g_slave.wheel, now, raw, &out);
    }
    om_wheel_set_hal_fault(&g_slave.wheel, om_hal_drive(0u, out.duty, out.enabled) != OM_OK);
}

int main(void) {
    const uint8_t wheels[1] = {(uint8_t)OM_FW_WHEEL};
    if (om_hal_init(wheels, 1u) != OM_OK) {
        for (;;) {
        }
    }
    const bool net = om_board_net_init();
    om_wheel_config_t cfg;
    om_cfg_default(&cfg);
#if OM_BOARD_ENCODER_BITS == 16
    cfg.encoder_bits = 16u;
#endif
    const om_slave_params_t params = {
        .prefix = OM_FW_PREFIX, .robot = OM_FW_ROBOT, .locator = OM_FW_ENDPOINT,
        .session = &g_zs, .open_session = true, .config = &cfg,
        .wheel = (uint8_t)OM_FW_WHEEL, .stamp_check = false, .live_clock = true,
        .lock = om_board_lock, .unlock = om_board_unlock, .silence_ms = OM_SLAVE_SILENCE_MS_DEFAULT};
    int zrc = 0;
    if (om_slave_open(&g_slave, &params, om_board_now_ms(), &zrc) != OM_OK ||
        om_slave_declare_alive(&g_slave) != OM_OK) {
        om_hal_log(OM_LOG_ERROR, "bad baked settings: check OM_FW_* and key lengths");
        for (;;) {
        }
    }
    om_hal_log(OM_LOG_INFO, "wheel %u of %s -> %s (%s)", (unsigned)OM_FW_WHEEL, OM_FW_ROBOT,
               OM_FW_ENDPOINT, net ? (zrc == 0 ? "connected" : "retrying") : "no network in this build");
    om_board_set_tick(control_tick);
    for (;;) {
        om_board_net_poll();
        (void)om_slave_poll(&g_slave, om_board_now_ms(), 0u);
        om_slave_report(&g_slave, om_hal_now_ns());
        __asm volatile("wfi"); /* until the next SysTick or Ethernet interrupt */
    }
}
