/* stm32f4_regs.h - the few STM32F4 / Cortex-M4 registers the omnirt board port uses.
 *
 * Self-written from RM0090 (STM32F405/407 reference manual) and the ARMv7-M ARM, so the port
 * builds without the vendor SDK. Only what om_hal_stm32f4.c touches is here; the offsets are
 * checked with _Static_assert. With the vendor CMSIS headers available, include stm32f4xx.h
 * instead: the names below follow it (RCC->AHB1ENR, TIM2->CNT ...).
 */
#ifndef OMNI_STM32F4_REGS_H
#define OMNI_STM32F4_REGS_H

#include <stddef.h>
#include <stdint.h>

#define OM_REG volatile uint32_t

typedef struct { /* RM0090 7.3 */
    OM_REG CR, PLLCFGR, CFGR, CIR, AHB1RSTR, AHB2RSTR, AHB3RSTR, RESERVED0, APB1RSTR, APB2RSTR;
    OM_REG RESERVED1[2];
    OM_REG AHB1ENR, AHB2ENR, AHB3ENR, RESERVED2, APB1ENR, APB2ENR;
} om_rcc_t;
_Static_assert(offsetof(om_rcc_t, AHB1ENR) == 0x30, "RCC_AHB1ENR");
_Static_assert(offsetof(om_rcc_t, APB1ENR) == 0x40, "RCC_APB1ENR");

typedef struct { /* RM0090 8.4 */
    OM_REG MODER, OTYPER, OSPEEDR, PUPDR, IDR, ODR, BSRR, LCKR, AFR[2];
} om_gpio_t;
_Static_assert(offsetof(om_gpio_t, AFR) == 0x20, "GPIO_AFRL");

typedef struct { /* RM0090 18.4 (TIM2..TIM5) and 17.4 (TIM1/8: BDTR) */
    OM_REG CR1, CR2, SMCR, DIER, SR, EGR, CCMR1, CCMR2, CCER, CNT, PSC, ARR, RCR, CCR1, CCR2,
        CCR3, CCR4, BDTR, DCR, DMAR;
} om_tim_t;
_Static_assert(offsetof(om_tim_t, CNT) == 0x24, "TIM_CNT");
_Static_assert(offsetof(om_tim_t, CCR1) == 0x34, "TIM_CCR1");

typedef struct { /* ARMv7-M B3.3 */
    OM_REG CTRL, LOAD, VAL, CALIB;
} om_systick_t;

typedef struct { /* ARMv7-M C1.8 */
    OM_REG CTRL, CYCCNT;
} om_dwt_t;

#define OM_RCC ((om_rcc_t *)0x40023800u)
#define OM_GPIOA ((om_gpio_t *)0x40020000u)
#define OM_GPIOB ((om_gpio_t *)0x40020400u)
#define OM_TIM2 ((om_tim_t *)0x40000000u) /* 32-bit */
#define OM_TIM3 ((om_tim_t *)0x40000400u) /* 16-bit */
#define OM_TIM4 ((om_tim_t *)0x40000800u) /* 16-bit */
#define OM_SYSTICK ((om_systick_t *)0xE000E010u)
#define OM_DWT ((om_dwt_t *)0xE0001000u)
#define OM_SCB_CPACR (*(OM_REG *)0xE000ED88u)    /* coprocessor access: FPU enable */
#define OM_DEMCR (*(OM_REG *)0xE000EDFCu)        /* debug: TRCENA for the DWT cycle counter */
#define OM_UID ((const volatile uint32_t *)0x1FFF7A10u) /* 96-bit unique device id */

/* bits */
#define OM_RCC_AHB1ENR_GPIOAEN (1u << 0)
#define OM_RCC_AHB1ENR_GPIOBEN (1u << 1)
#define OM_RCC_APB1ENR_TIM2EN (1u << 0)
#define OM_RCC_APB1ENR_TIM3EN (1u << 1)
#define OM_RCC_APB1ENR_TIM4EN (1u << 2)
#define OM_TIM_CR1_CEN (1u << 0)
#define OM_TIM_CR1_ARPE (1u << 7)
#define OM_TIM_EGR_UG (1u << 0)
#define OM_TIM_CCER_CC1E (1u << 0)
#define OM_SYSTICK_CTRL_ENABLE (1u << 0)
#define OM_SYSTICK_CTRL_TICKINT (1u << 1)
#define OM_SYSTICK_CTRL_CLKSOURCE (1u << 2) /* processor clock */
#define OM_DEMCR_TRCENA (1u << 24)
#define OM_DWT_CTRL_CYCCNTENA (1u << 0)

#endif /* OMNI_STM32F4_REGS_H */
