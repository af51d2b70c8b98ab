/* om_hal_qemu.c - om_hal.h for the QEMU board: QEMU has no encoder mode, PWM or GPIO, so each
 * slot's drive and encoder travel over a second USART to the host, where `omnirt qemu-bridge`
 * exchanges them with the simulator (sim/wheel/<n>/drive and .../encoder).
 *
 * Frames, little-endian, 8 bytes each way, a sync byte and an XOR check:
 *   guest -> host  0xA5 slot duty:i16(×32767) enabled:u8 seq:u8 0x00 xor   (every control step)
 *   host -> guest  0x5A slot count:u32 0x00 xor                             (the bridge's rate)
 * A frame that fails its check is dropped and counted; the reader resynchronises on the next
 * sync byte. Called from the control interrupt only. */
#include "om_board.h"
#include "om_uart.h"
#include "omni/om_hal.h"

#define OM_Q_FRAME 8u

static uint8_t g_n;
static uint32_t g_count[OM_BOARD_SLOTS];
static bool g_have[OM_BOARD_SLOTS];
static uint8_t g_buf[OM_Q_FRAME];
static uint8_t g_fill;
static uint8_t g_seq;
uint32_t om_hal_qemu_bad; /* frames dropped (read it with a debugger) */

static uint8_t om_xor(const uint8_t *p, size_t n) {
    uint8_t x = 0u;
    for (size_t i = 0; i < n; i++) {
        x ^= p[i];
    }
    return x;
}

om_err_t om_hal_init(const uint8_t *wheels, uint8_t n) {
    if (wheels == NULL || n == 0u || n > OM_BOARD_SLOTS) {
        return OM_ERR_HAL;
    }
    g_n = n;
    const om_pin_t tx = OM_BOARD_SIM_TX;
    const om_pin_t rx = OM_BOARD_SIM_RX;
    return om_uart_open(OM_BOARD_SIM_USART, 115200u, tx, rx) == 0 ? OM_OK : OM_ERR_HAL;
}

/* Take every whole encoder frame that has arrived. */
static void om_q_pump(void) {
    uint8_t b;
    while (om_uart_read(OM_BOARD_SIM_USART, &b, 1u) == 1u) {
        if (g_fill == 0u && b != 0x5Au) {
            continue; /* hunting for the sync byte */
        }
        g_buf[g_fill++] = b;
        if (g_fill < OM_Q_FRAME) {
            continue;
        }
        g_fill = 0u;
        const uint8_t slot = g_buf[1];
        if (om_xor(g_buf, OM_Q_FRAME - 1u) != g_buf[OM_Q_FRAME - 1u] || slot >= g_n) {
            om_hal_qemu_bad++;
            continue;
        }
        g_count[slot] = (uint32_t)g_buf[2] | ((uint32_t)g_buf[3] << 8) | ((uint32_t)g_buf[4] << 16) |
                        ((uint32_t)g_buf[5] << 24);
        g_have[slot] = true;
    }
}

om_err_t om_hal_drive(uint8_t slot, float duty, bool enabled) {
    if (slot >= g_n) {
        return OM_ERR_HAL;
    }
    if (!enabled || !(duty == duty)) {
        duty = 0.0f;
    }
    duty = duty > 1.0f ? 1.0f : (duty < -1.0f ? -1.0f : duty);
    const int16_t d = (int16_t)(duty * 32767.0f);
    uint8_t f[OM_Q_FRAME] = {0xA5u, slot, (uint8_t)((uint16_t)d & 0xFFu), (uint8_t)((uint16_t)d >> 8),
                             enabled ? 1u : 0u, g_seq++, 0u, 0u};
    f[OM_Q_FRAME - 1u] = om_xor(f, OM_Q_FRAME - 1u);
    /* A full ring (the host not reading) drops the frame: the next step sends a fresh one. */
    return om_uart_write(OM_BOARD_SIM_USART, f, sizeof f) == sizeof f ? OM_OK : OM_ERR_HAL;
}

om_err_t om_hal_encoder_read(uint8_t slot, uint32_t *raw) {
    om_q_pump();
    if (slot >= g_n || !g_have[slot]) {
        return OM_ERR_HAL;
    }
    *raw = g_count[slot];
    return OM_OK;
}
