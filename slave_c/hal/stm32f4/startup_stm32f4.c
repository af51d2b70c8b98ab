/* startup_stm32f4.c - vector table and reset handler for the STM32F4 parts (no vendor SDK).
 *
 * Copies .data from flash, zeroes .bss, turns the FPU on (the image is built hard-float) and
 * calls main(). Every interrupt not defined elsewhere lands in om_default_handler, which stops
 * the motor pins' timer by spinning with interrupts off (the driver enable pin has a pull-down
 * on a sane board: a hang leaves the motor unpowered).
 */
#include <stdint.h>

#include "stm32f4_regs.h"

extern uint32_t _estack, _sidata, _sdata, _edata, _sbss, _ebss;
int main(void);
void Reset_Handler(void);
void om_default_handler(void);

void om_default_handler(void) {
    __asm volatile("cpsid i");
    for (;;) {
    }
}

#define OM_WEAK_HANDLER(name) void name(void) __attribute__((weak, alias("om_default_handler")))
OM_WEAK_HANDLER(NMI_Handler);
OM_WEAK_HANDLER(HardFault_Handler);
OM_WEAK_HANDLER(MemManage_Handler);
OM_WEAK_HANDLER(BusFault_Handler);
OM_WEAK_HANDLER(UsageFault_Handler);
OM_WEAK_HANDLER(SVC_Handler);
OM_WEAK_HANDLER(DebugMon_Handler);
OM_WEAK_HANDLER(PendSV_Handler);
OM_WEAK_HANDLER(SysTick_Handler);
OM_WEAK_HANDLER(USART1_IRQHandler);
OM_WEAK_HANDLER(USART2_IRQHandler);
OM_WEAK_HANDLER(USART6_IRQHandler);

#define OM_IRQ_COUNT 86 /* F405/407: 0..81 (RM0090 table 61); F446: 0..96, only 0..85 used here */

typedef void (*om_vector_t)(void);

/* GNU range initialiser: every device interrupt defaults to om_default_handler. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpedantic"
#pragma GCC diagnostic ignored "-Woverride-init"
/* Core exceptions (16 entries, the first is the initial stack pointer) + device interrupts. */
__attribute__((section(".isr_vector"), used)) const om_vector_t om_vectors[16 + OM_IRQ_COUNT] = {
    [0] = (om_vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = NMI_Handler,
    [3] = HardFault_Handler,
    [4] = MemManage_Handler,
    [5] = BusFault_Handler,
    [6] = UsageFault_Handler,
    [11] = SVC_Handler,
    [12] = DebugMon_Handler,
    [14] = PendSV_Handler,
    [15] = SysTick_Handler,
    [16 ... 16 + OM_IRQ_COUNT - 1] = om_default_handler,
    [16 + OM_IRQ_USART1] = USART1_IRQHandler,
    [16 + OM_IRQ_USART2] = USART2_IRQHandler,
    [16 + OM_IRQ_USART6] = USART6_IRQHandler,
};
#pragma GCC diagnostic pop

void Reset_Handler(void) {
    const uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    OM_SCB_CPACR |= (0xFu << 20); /* CP10, CP11 full access: FPU on */
    __asm volatile("dsb\n isb");
    (void)main();
    for (;;) {
    }
}
