/* om_hal_stm32f4.c - om_hal.h on an STM32F4: quadrature timer, PWM + direction, SysTick clock.
 *
 * Register-level (stm32f4_regs.h), no vendor SDK. om_hal_now_ns, om_hal_drive and
 * om_hal_encoder_read are interrupt-safe (the control step runs in the SysTick handler);
 * om_hal_log is for the main loop only.
 */
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "om_board.h"
#include "omni/om_hal.h"
#include "stm32f4_regs.h"

#define OM_SYSTICK_LOAD (OM_BOARD_SYSCLK_HZ / OM_FW_PID_HZ - 1u)
#define OM_PWM_ARR (OM_BOARD_SYSCLK_HZ / OM_BOARD_PWM_HZ - 1u)
_Static_assert(OM_PWM_ARR >= 99u && OM_PWM_ARR <= 0xFFFFu, "PWM resolution: 100..65536 steps");

#if OM_BOARD_ENCODER_BITS == 32
#define OM_ENC_TIM OM_TIM2
#else
#define OM_ENC_TIM OM_TIM3
#endif
#define OM_PWM_TIM OM_TIM4
#define OM_DIR_PIN 7u /* PB7 */
#define OM_EN_PIN 8u  /* PB8 */

static volatile uint32_t g_ticks;    /* SysTick interrupts since boot */
static volatile uint32_t g_ticks_hi; /* wraps of g_ticks */
static om_board_tick_fn_t g_tick_fn;
static om_log_level_t g_log_level = OM_LOG_INFO;
static uint8_t g_wheel;
static uint32_t g_primask;
static uint32_t g_lock_depth;
char om_board_log_ring[1024];
static size_t g_log_pos;

void SysTick_Handler(void);

void SysTick_Handler(void) {
    const uint32_t t = g_ticks + 1u;
    if (t == 0u) {
        g_ticks_hi = g_ticks_hi + 1u;
    }
    g_ticks = t;
    if (g_tick_fn != NULL) {
        g_tick_fn();
    }
}

void om_board_set_tick(om_board_tick_fn_t fn) {
    g_tick_fn = fn;
}

/* Alternate function af on pin of port g. */
static void om_gpio_af(om_gpio_t *g, uint32_t pin, uint32_t af) {
    g->MODER = (g->MODER & ~(3u << (2u * pin))) | (2u << (2u * pin));
    g->OSPEEDR |= 2u << (2u * pin);
    OM_REG *afr = &g->AFR[pin >> 3];
    const uint32_t sh = 4u * (pin & 7u);
    *afr = (*afr & ~(0xFu << sh)) | (af << sh);
}

static void om_gpio_out(om_gpio_t *g, uint32_t pin) {
    g->BSRR = 1u << (pin + 16u); /* low first: driver off */
    g->MODER = (g->MODER & ~(3u << (2u * pin))) | (1u << (2u * pin));
}

om_err_t om_hal_init(const uint8_t *wheels, uint8_t n) {
    if (wheels == NULL || n != 1u) {
        return OM_ERR_HAL; /* this board port drives one wheel */
    }
    g_wheel = wheels[0];
    OM_RCC->AHB1ENR |= OM_RCC_AHB1ENR_GPIOAEN | OM_RCC_AHB1ENR_GPIOBEN;
    OM_RCC->APB1ENR |= OM_RCC_APB1ENR_TIM2EN | OM_RCC_APB1ENR_TIM3EN | OM_RCC_APB1ENR_TIM4EN;
    (void)OM_RCC->APB1ENR; /* read back: the clock is on before the first register write */

    /* Driver enable and direction: outputs, low = off. */
    om_gpio_out(OM_GPIOB, OM_EN_PIN);
    om_gpio_out(OM_GPIOB, OM_DIR_PIN);

    /* Encoder: encoder mode 3 (count both edges of both inputs), input filter fCK/4 N=6. */
#if OM_BOARD_ENCODER_BITS == 32
    om_gpio_af(OM_GPIOA, 0u, 1u);
    om_gpio_af(OM_GPIOA, 1u, 1u);
#else
    om_gpio_af(OM_GPIOA, 6u, 2u);
    om_gpio_af(OM_GPIOA, 7u, 2u);
#endif
    OM_ENC_TIM->CR1 = 0u;
    OM_ENC_TIM->CCMR1 = (1u << 0) | (6u << 4) | (1u << 8) | (6u << 12); /* CC1S=TI1, CC2S=TI2 */
    OM_ENC_TIM->CCER = 0u;                                                /* both non-inverted */
    OM_ENC_TIM->SMCR = 3u;                                                /* SMS = encoder mode 3 */
    OM_ENC_TIM->ARR = (OM_BOARD_ENCODER_BITS == 32) ? 0xFFFFFFFFu : 0xFFFFu;
    OM_ENC_TIM->CNT = 0u;
    OM_ENC_TIM->CR1 = OM_TIM_CR1_CEN;

    /* PWM: TIM4 CH1 on PB6 (AF2), PWM mode 1, preloaded, duty 0. */
    om_gpio_af(OM_GPIOB, 6u, 2u);
    OM_PWM_TIM->CR1 = OM_TIM_CR1_ARPE;
    OM_PWM_TIM->PSC = 0u;
    OM_PWM_TIM->ARR = OM_PWM_ARR;
    OM_PWM_TIM->CCR1 = 0u;
    OM_PWM_TIM->CCMR1 = (6u << 4) | (1u << 3); /* OC1M = PWM1, OC1PE */
    OM_PWM_TIM->CCER = OM_TIM_CCER_CC1E;
    OM_PWM_TIM->EGR = OM_TIM_EGR_UG;
    OM_PWM_TIM->CR1 = OM_TIM_CR1_ARPE | OM_TIM_CR1_CEN;

    /* Cycle counter (random seed), then SysTick at the PID rate. */
    OM_DEMCR |= OM_DEMCR_TRCENA;
    OM_DWT->CYCCNT = 0u;
    OM_DWT->CTRL |= OM_DWT_CTRL_CYCCNTENA;
    OM_SYSTICK->LOAD = OM_SYSTICK_LOAD;
    OM_SYSTICK->VAL = 0u;
    OM_SYSTICK->CTRL = OM_SYSTICK_CTRL_CLKSOURCE | OM_SYSTICK_CTRL_TICKINT | OM_SYSTICK_CTRL_ENABLE;
    return OM_OK;
}

int64_t om_hal_now_ns(void) {
    uint32_t hi, lo, val;
    do { /* consistent triple: retry if the interrupt ticked in between */
        hi = g_ticks_hi;
        lo = g_ticks;
        val = OM_SYSTICK->VAL;
    } while (hi != g_ticks_hi || lo != g_ticks);
    const uint64_t ticks = ((uint64_t)hi << 32) | lo;
    const uint64_t cycles = (uint64_t)(OM_SYSTICK_LOAD - val);
    return (int64_t)(ticks * (1000000000u / OM_FW_PID_HZ) + cycles * 1000000000u / OM_BOARD_SYSCLK_HZ);
}

uint64_t om_hal_now_us(void) {
    return (uint64_t)om_hal_now_ns() / 1000u;
}

uint64_t om_board_now_ms(void) {
    return (uint64_t)om_hal_now_ns() / 1000000u;
}

om_err_t om_hal_drive(uint8_t slot, float duty, bool enabled) {
    if (slot != 0u) {
        return OM_ERR_HAL;
    }
    if (!enabled || !(duty == duty)) {
        OM_PWM_TIM->CCR1 = 0u;
        OM_GPIOB->BSRR = 1u << (OM_EN_PIN + 16u);
        return OM_OK;
    }
    const bool reverse = duty < 0.0f;
    float mag = reverse ? -duty : duty;
    mag = mag > 1.0f ? 1.0f : mag;
    OM_GPIOB->BSRR = reverse ? (1u << OM_DIR_PIN) : (1u << (OM_DIR_PIN + 16u));
    OM_PWM_TIM->CCR1 = (uint32_t)(mag * (float)(OM_PWM_ARR + 1u) + 0.5f);
    OM_GPIOB->BSRR = 1u << OM_EN_PIN;
    return OM_OK;
}

om_err_t om_hal_encoder_read(uint8_t slot, uint32_t *raw) {
    if (slot != 0u) {
        return OM_ERR_HAL;
    }
    *raw = OM_ENC_TIM->CNT;
    return OM_OK;
}

void om_board_lock(void) {
    uint32_t pm;
    __asm volatile("mrs %0, primask\n cpsid i" : "=r"(pm)::"memory");
    if (g_lock_depth++ == 0u) {
        g_primask = pm;
    }
}

void om_board_unlock(void) {
    if (g_lock_depth > 0u && --g_lock_depth == 0u) {
        __asm volatile("msr primask, %0" ::"r"(g_primask) : "memory");
    }
}

void om_hal_set_log_level(om_log_level_t level) {
    g_log_level = level;
}

void om_hal_log(om_log_level_t level, const char *fmt, ...) {
    if (level > g_log_level) {
        return;
    }
    char line[96];
    va_list ap;
    va_start(ap, fmt);
    const int n = vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    if (n < 0) {
        return;
    }
    /* Append "<wheel> <line>\n" to the ring, wrapping byte by byte. */
    char head[4] = {(char)('0' + g_wheel % 10u), ' ', "EWID"[(unsigned)level & 3u], ' '};
    for (size_t i = 0; i < sizeof head + strlen(line) + 1u; i++) {
        const char c = i < sizeof head ? head[i] : (line[i - sizeof head] != '\0' ? line[i - sizeof head] : '\n');
        om_board_log_ring[g_log_pos] = c;
        g_log_pos = (g_log_pos + 1u) % (sizeof om_board_log_ring - 1u);
    }
}
