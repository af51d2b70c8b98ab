/* om_board_stm32f4.c - clocks, SysTick, pins, critical sections, entropy and the log ring of
 * the STM32F4 board port (om_board.h). Register-level, no vendor SDK. */
#include "om_board.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "omni/om_hal.h"
#include "stm32f4_regs.h"

#define OM_SYSTICK_LOAD (OM_BOARD_SYSCLK_HZ / OM_FW_PID_HZ - 1u)
_Static_assert(OM_SYSTICK_LOAD <= 0xFFFFFFu, "SysTick reload is 24 bits: raise --pid-hz");

#ifndef OM_FW_SALT
#define OM_FW_SALT 0x5EEDu /* build-firmware bakes a random one per image */
#endif

static volatile uint32_t g_ticks;    /* SysTick interrupts since the tick started */
static volatile uint32_t g_ticks_hi; /* wraps of g_ticks */
static om_board_tick_fn_t g_tick_fn;
static uint32_t g_primask;
static uint32_t g_lock_depth;
static volatile uint32_t g_pool = 0x9E3779B9u;
char om_board_log_ring[1024];
static size_t g_log_pos;
static om_log_level_t g_log_level = OM_LOG_INFO;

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

#if OM_BOARD_CLOCK_SETUP
/* Spin until (reg & mask) == want, at most n polls; false on timeout. */
static bool om_wait_bits(OM_REG *reg, uint32_t mask, uint32_t want, uint32_t n) {
    while (n-- > 0u) {
        if ((*reg & mask) == want) {
            return true;
        }
    }
    return false;
}

static uint32_t om_ppre(uint32_t div) {
    return div == 1u ? 0u : div == 2u ? 4u : div == 4u ? 5u : div == 8u ? 6u : 7u;
}

/* PLL from HSE (or from HSI when the HSE does not start: a Nucleo whose ST-LINK gives no MCO),
 * the bus dividers, flash wait states, then SYSCLK = PLL. */
static void om_clock_init(void) {
    OM_RCC->APB1ENR |= OM_RCC_APB1ENR_PWREN;
    (void)OM_RCC->APB1ENR;
    OM_PWR_CR = (OM_PWR_CR & ~(3u << 14)) | ((uint32_t)OM_BOARD_VOS << 14);
    uint32_t src = OM_RCC_PLLCFGR_SRC_HSE;
    uint32_t m = OM_BOARD_PLL_M;
    OM_RCC->CR |= OM_RCC_CR_HSEON | (OM_BOARD_HSE_BYPASS ? OM_RCC_CR_HSEBYP : 0u);
    if (!om_wait_bits(&OM_RCC->CR, OM_RCC_CR_HSERDY, OM_RCC_CR_HSERDY, 2000000u)) {
        OM_RCC->CR &= ~OM_RCC_CR_HSEON;
        src = 0u;                             /* HSI, 16 MHz */
        m = OM_BOARD_PLL_M * 16000000u / OM_BOARD_HSE_HZ; /* the same 1..2 MHz PLL input */
    }
    OM_RCC->PLLCFGR = m | (OM_BOARD_PLL_N << 6) | (((OM_BOARD_PLL_P / 2u) - 1u) << 16) | src |
                      (OM_BOARD_PLL_Q << 24);
    OM_RCC->CR |= OM_RCC_CR_PLLON;
    if (!om_wait_bits(&OM_RCC->CR, OM_RCC_CR_PLLRDY, OM_RCC_CR_PLLRDY, 2000000u)) {
        return; /* stay on HSI 16 MHz: the tick will be wrong, the log says so */
    }
    OM_FLASH_ACR = OM_BOARD_FLASH_WS | OM_FLASH_ACR_PRFTEN | OM_FLASH_ACR_ICEN | OM_FLASH_ACR_DCEN;
    OM_RCC->CFGR = (om_ppre(OM_BOARD_APB1_DIV) << 10) | (om_ppre(OM_BOARD_APB2_DIV) << 13);
    OM_RCC->CFGR |= OM_RCC_CFGR_SW_PLL;
    (void)om_wait_bits(&OM_RCC->CFGR, OM_RCC_CFGR_SWS_MASK, OM_RCC_CFGR_SWS_PLL, 2000000u);
}
#endif

void om_board_init(void) {
#if OM_BOARD_CLOCK_SETUP
    om_clock_init();
#endif
    OM_RCC->AHB1ENR |= 0x7u; /* GPIOA..C */
    (void)OM_RCC->AHB1ENR;
#if OM_BOARD_HAS_DWT
    OM_DEMCR |= OM_DEMCR_TRCENA;
    OM_DWT->CYCCNT = 0u;
    OM_DWT->CTRL |= OM_DWT_CTRL_CYCCNTENA;
#endif
    /* Time runs from here (the clock of the session and of the log), control steps later. */
    OM_SYSTICK->LOAD = OM_SYSTICK_LOAD;
    OM_SYSTICK->VAL = 0u;
    OM_SYSTICK->CTRL = OM_SYSTICK_CTRL_CLKSOURCE | OM_SYSTICK_CTRL_TICKINT | OM_SYSTICK_CTRL_ENABLE;
}

void om_board_set_tick(om_board_tick_fn_t fn) {
    g_tick_fn = fn;
}

int64_t om_board_now_ns(void) {
    uint32_t hi, lo, val, pend1, pend2;
    do { /* a consistent reading: retry if the tick count or the pending wrap changed meanwhile */
        hi = g_ticks_hi;
        lo = g_ticks;
        pend1 = OM_SCB_ICSR & OM_SCB_ICSR_PENDSTSET;
        val = OM_SYSTICK->VAL;
        pend2 = OM_SCB_ICSR & OM_SCB_ICSR_PENDSTSET;
    } while (hi != g_ticks_hi || lo != g_ticks || pend1 != pend2);
    /* The counter wrapped but its interrupt has not run yet (we are in an interrupt of the same
     * priority, or it is masked): the reload already counts, the tick not yet. Without this,
     * time read from another interrupt would step back by a period. */
    const uint64_t ticks = (((uint64_t)hi << 32) | lo) + (pend2 != 0u ? 1u : 0u);
    const uint64_t cycles = (uint64_t)(OM_SYSTICK_LOAD - (val & 0xFFFFFFu));
    return (int64_t)(ticks * (1000000000u / OM_FW_PID_HZ) + cycles * 1000000000u / OM_BOARD_SYSCLK_HZ);
}

uint64_t om_board_now_ms(void) {
    return (uint64_t)om_board_now_ns() / 1000000u;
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

void om_board_pin_af(om_pin_t p) {
    om_gpio_t *g = OM_GPIO(p.port);
    const uint32_t pin = p.pin;
    g->MODER = (g->MODER & ~(3u << (2u * pin))) | (2u << (2u * pin));
    g->OSPEEDR |= 2u << (2u * pin);
    OM_REG *afr = &g->AFR[pin >> 3];
    const uint32_t sh = 4u * (pin & 7u);
    *afr = (*afr & ~(0xFu << sh)) | ((uint32_t)p.af << sh);
}

void om_board_pin_out(om_pin_t p) {
    om_gpio_t *g = OM_GPIO(p.port);
    g->BSRR = 1u << (p.pin + 16u); /* low first: driver off */
    g->MODER = (g->MODER & ~(3u << (2u * p.pin))) | (1u << (2u * p.pin));
}

void om_board_pin_write(om_pin_t p, bool high) {
    OM_GPIO(p.port)->BSRR = high ? (1u << p.pin) : (1u << (p.pin + 16u));
}

void om_board_clock_enable_timer(uint8_t tim) {
    switch (tim) {
    case 1: OM_RCC->APB2ENR |= 1u << 0; break;
    case 10: OM_RCC->APB2ENR |= 1u << 17; break;
    default: OM_RCC->APB1ENR |= 1u << (tim - 2u); break; /* TIM2..TIM5: bits 0..3 */
    }
    (void)OM_RCC->APB1ENR;
    (void)OM_RCC->APB2ENR;
}

void om_board_entropy_stir(uint32_t x) {
    uint32_t p = g_pool;
    p ^= x + OM_SYSTICK->VAL;
    p *= 0x85EBCA6Bu;
    p ^= p >> 13;
    g_pool = p;
}

uint32_t om_board_entropy(void) {
    uint32_t x = g_pool ^ (uint32_t)OM_FW_SALT ^ (OM_SYSTICK->VAL << 8) ^ g_ticks;
#if OM_BOARD_HAS_UID
    x ^= OM_UID[0] ^ (OM_UID[1] * 2654435761u) ^ (OM_UID[2] * 40503u);
#endif
#if OM_BOARD_HAS_DWT
    x ^= OM_DWT->CYCCNT * 0x27D4EB2Du;
#endif
    x ^= x >> 16;
    x *= 0x7FEB352Du;
    x ^= x >> 15;
    om_board_entropy_stir(x);
    return x;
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
    /* Append "<level> <line>\n" to the ring, wrapping byte by byte. */
    const char head[2] = {"EWID"[(unsigned)level & 3u], ' '};
    for (size_t i = 0; i < sizeof head + strlen(line) + 1u; i++) {
        const char c = i < sizeof head ? head[i] : (line[i - sizeof head] != '\0' ? line[i - sizeof head] : '\n');
        om_board_log_ring[g_log_pos] = c;
        g_log_pos = (g_log_pos + 1u) % (sizeof om_board_log_ring - 1u);
    }
}

int64_t om_hal_now_ns(void) {
    return om_board_now_ns();
}

uint64_t om_hal_now_us(void) {
    return (uint64_t)om_board_now_ns() / 1000u;
}
