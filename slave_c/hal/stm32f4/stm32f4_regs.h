/* stm32f4_regs.h - the STM32F4 / Cortex-M4 registers the omnirt board port uses.
 *
 * Written from RM0090 (F405/407), RM0368 (F401), RM0383 (F411), RM0390 (F446) and the ARMv7-M
 * ARM, so the port builds without the vendor SDK. The blocks used here have the same layout on
 * every part named; the offsets are checked with _Static_assert. Names follow CMSIS.
 */
#ifndef OMNI_STM32F4_REGS_H
#define OMNI_STM32F4_REGS_H

#include <stddef.h>
#include <stdint.h>

#define OM_REG volatile uint32_t

typedef struct { /* RCC */
    OM_REG CR, PLLCFGR, CFGR, CIR, AHB1RSTR, AHB2RSTR, AHB3RSTR, RESERVED0, APB1RSTR, APB2RSTR;
    OM_REG RESERVED1[2];
    OM_REG AHB1ENR, AHB2ENR, AHB3ENR, RESERVED2, APB1ENR, APB2ENR;
} om_rcc_t;
_Static_assert(offsetof(om_rcc_t, AHB1ENR) == 0x30, "RCC_AHB1ENR");
_Static_assert(offsetof(om_rcc_t, APB1ENR) == 0x40, "RCC_APB1ENR");
_Static_assert(offsetof(om_rcc_t, APB2ENR) == 0x44, "RCC_APB2ENR");

typedef struct { /* GPIO */
    OM_REG MODER, OTYPER, OSPEEDR, PUPDR, IDR, ODR, BSRR, LCKR, AFR[2];
} om_gpio_t;
_Static_assert(offsetof(om_gpio_t, AFR) == 0x20, "GPIO_AFRL");

typedef struct { /* TIM1..TIM5, TIM9..TIM11 (the latter use a subset) */
    OM_REG CR1, CR2, SMCR, DIER, SR, EGR, CCMR1, CCMR2, CCER, CNT, PSC, ARR, RCR, CCR1, CCR2,
        CCR3, CCR4, BDTR, DCR, DMAR;
} om_tim_t;
_Static_assert(offsetof(om_tim_t, CNT) == 0x24, "TIM_CNT");
_Static_assert(offsetof(om_tim_t, CCR1) == 0x34, "TIM_CCR1");
_Static_assert(offsetof(om_tim_t, BDTR) == 0x44, "TIM_BDTR");

typedef struct { /* USART */
    OM_REG SR, DR, BRR, CR1, CR2, CR3, GTPR;
} om_usart_t;
_Static_assert(offsetof(om_usart_t, CR1) == 0x0C, "USART_CR1");

typedef struct { /* ARMv7-M B3.3 */
    OM_REG CTRL, LOAD, VAL, CALIB;
} om_systick_t;

typedef struct { /* ARMv7-M C1.8 */
    OM_REG CTRL, CYCCNT;
} om_dwt_t;

#define OM_RCC ((om_rcc_t *)0x40023800u)
#define OM_FLASH_ACR (*(OM_REG *)0x40023C00u)
#define OM_PWR_CR (*(OM_REG *)0x40007000u)
#define OM_GPIO(port) ((om_gpio_t *)(0x40020000u + 0x400u * (uint32_t)(port))) /* 0 = A, 1 = B, 2 = C */
#define OM_TIM1 ((om_tim_t *)0x40010000u)  /* APB2, advanced, 16-bit */
#define OM_TIM2 ((om_tim_t *)0x40000000u)  /* APB1, 32-bit */
#define OM_TIM3 ((om_tim_t *)0x40000400u)  /* APB1, 16-bit */
#define OM_TIM4 ((om_tim_t *)0x40000800u)  /* APB1, 16-bit */
#define OM_TIM5 ((om_tim_t *)0x40000C00u)  /* APB1, 32-bit */
#define OM_TIM10 ((om_tim_t *)0x40014400u) /* APB2, 16-bit, one channel */
#define OM_USART1 ((om_usart_t *)0x40011000u) /* APB2 */
#define OM_USART2 ((om_usart_t *)0x40004400u) /* APB1 */
#define OM_USART6 ((om_usart_t *)0x40011400u) /* APB2 */
#define OM_SYSTICK ((om_systick_t *)0xE000E010u)
#define OM_DWT ((om_dwt_t *)0xE0001000u)
#define OM_NVIC_ISER ((OM_REG *)0xE000E100u)
#define OM_SCB_CPACR (*(OM_REG *)0xE000ED88u) /* coprocessor access: FPU enable */
#define OM_SCB_ICSR (*(OM_REG *)0xE000ED04u)  /* interrupt control and state */
#define OM_SCB_ICSR_PENDSTSET (1u << 26)      /* SysTick pending */
#define OM_DEMCR (*(OM_REG *)0xE000EDFCu)     /* debug: TRCENA for the DWT cycle counter */
#define OM_UID ((const volatile uint32_t *)0x1FFF7A10u) /* 96-bit unique id: not on QEMU */

/* RCC bits */
#define OM_RCC_CR_HSEON (1u << 16)
#define OM_RCC_CR_HSERDY (1u << 17)
#define OM_RCC_CR_HSEBYP (1u << 18)
#define OM_RCC_CR_PLLON (1u << 24)
#define OM_RCC_CR_PLLRDY (1u << 25)
#define OM_RCC_PLLCFGR_SRC_HSE (1u << 22)
#define OM_RCC_CFGR_SW_PLL 2u
#define OM_RCC_CFGR_SWS_MASK (3u << 2)
#define OM_RCC_CFGR_SWS_PLL (2u << 2)
#define OM_RCC_APB1ENR_PWREN (1u << 28)
#define OM_RCC_APB1ENR_USART2EN (1u << 17)
#define OM_RCC_APB2ENR_USART1EN (1u << 4)
#define OM_RCC_APB2ENR_USART6EN (1u << 5)
#define OM_FLASH_ACR_PRFTEN (1u << 8)
#define OM_FLASH_ACR_ICEN (1u << 9)
#define OM_FLASH_ACR_DCEN (1u << 10)

/* TIM bits */
#define OM_TIM_CR1_CEN (1u << 0)
#define OM_TIM_CR1_ARPE (1u << 7)
#define OM_TIM_EGR_UG (1u << 0)
#define OM_TIM_BDTR_MOE (1u << 15)

/* USART bits */
#define OM_USART_SR_ORE (1u << 3)
#define OM_USART_SR_RXNE (1u << 5)
#define OM_USART_SR_TXE (1u << 7)
#define OM_USART_CR1_RE (1u << 2)
#define OM_USART_CR1_TE (1u << 3)
#define OM_USART_CR1_RXNEIE (1u << 5)
#define OM_USART_CR1_TXEIE (1u << 7)
#define OM_USART_CR1_UE (1u << 13)

/* SysTick / DWT bits */
#define OM_SYSTICK_CTRL_ENABLE (1u << 0)
#define OM_SYSTICK_CTRL_TICKINT (1u << 1)
#define OM_SYSTICK_CTRL_CLKSOURCE (1u << 2)
#define OM_DEMCR_TRCENA (1u << 24)
#define OM_DWT_CTRL_CYCCNTENA (1u << 0)

/* Interrupt numbers (the same on F401/F405/F411/F446). */
#define OM_IRQ_USART1 37
#define OM_IRQ_USART2 38
#define OM_IRQ_USART6 71

#endif /* OMNI_STM32F4_REGS_H */
