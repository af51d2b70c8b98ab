/* stm32f407.ld - memory map of the STM32F405/407 (RM0090 2.3): 1 MiB flash, 128 KiB SRAM1+2.
 * Smaller parts: shrink FLASH/RAM. No heap: nothing in omnirt allocates. */
ENTRY(Reset_Handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
  CCM   (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}

_stack_size = 8K;
_estack = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH

  .text : ALIGN(4)
  {
    *(.text .text.*)
    *(.rodata .rodata.*)
    KEEP(*(.init)) KEEP(*(.fini))
    . = ALIGN(4);
  } > FLASH

  .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

  _sidata = LOADADDR(.data);
  .data : ALIGN(4)
  {
    _sdata = .;
    *(.data .data.*)
    . = ALIGN(4);
    _edata = .;
  } > RAM AT > FLASH

  .bss (NOLOAD) : ALIGN(4)
  {
    _sbss = .;
    *(.bss .bss.*) *(COMMON)
    . = ALIGN(4);
    _ebss = .;
  } > RAM

  /* newlib's _sbrk (nosys) wants `end`; with no heap use it stays unreferenced at run time. */
  end = _ebss;
  PROVIDE(_end = _ebss);

  ._stack (NOLOAD) : ALIGN(8)
  {
    . = . + _stack_size;
  } > RAM

  ASSERT(_ebss + _stack_size <= _estack, "RAM overflow: .data + .bss + stack do not fit")
}
