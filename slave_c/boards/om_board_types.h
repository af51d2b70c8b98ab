/* om_board_types.h - what a board file (slave_c/boards/<kind>.h) describes, for the STM32F4 port.
 *
 * A board file sets OM_BOARD_* macros (clock tree, link USART and its pins) and defines
 * OM_BOARD_SLOT_TABLE: per wheel slot, its quadrature timer and pins, its PWM timer channel and
 * pin, and the direction and enable pins of its H-bridge. Pins are OM_PIN(port, pin, af), port
 * 0 = A, 1 = B, 2 = C; af is the alternate function number (0 for a plain output).
 */
#ifndef OMNI_OM_BOARD_TYPES_H
#define OMNI_OM_BOARD_TYPES_H

#include <stdint.h>

typedef struct {
    uint8_t port; /* 0 = GPIOA, 1 = GPIOB, 2 = GPIOC */
    uint8_t pin;  /* 0..15 */
    uint8_t af;   /* alternate function, 0..15 (0 and a GPIO output for dir/en) */
} om_pin_t;

#define OM_PIN(port, pin, af) {(port), (pin), (af)}
#define OM_PA 0u
#define OM_PB 1u
#define OM_PC 2u

/* Timers a slot can name. */
typedef enum { OM_T1 = 1, OM_T2 = 2, OM_T3 = 3, OM_T4 = 4, OM_T5 = 5, OM_T10 = 10 } om_timer_id_t;

typedef struct {
    uint8_t enc_tim;   /* quadrature timer (om_timer_id_t): TIM2/TIM5 count 32 bits, the rest 16 */
    om_pin_t enc_a;    /* its CH1 */
    om_pin_t enc_b;    /* its CH2 */
    uint8_t pwm_tim;   /* PWM timer (om_timer_id_t) */
    uint8_t pwm_ch;    /* its channel, 1..4 */
    om_pin_t pwm;      /* the channel's pin */
    om_pin_t dir;      /* H-bridge direction (high = reverse) */
    om_pin_t en;       /* H-bridge enable (high = on; pull it down on the board) */
} om_board_slot_t;

#endif /* OMNI_OM_BOARD_TYPES_H */
