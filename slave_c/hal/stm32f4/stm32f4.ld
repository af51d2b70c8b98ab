/* stm32f4.ld - the memory every supported part has (F401RE: 512 KiB flash, 96 KiB SRAM; F411CE
 * and F446RE: 512/128; F405: 1024/128): an image that links here runs on all of them. No heap:
 * nothing in omnirt allocates. */
ENTRY(Reset_Handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 512K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 96K
}

_stack_size = 4K;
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
