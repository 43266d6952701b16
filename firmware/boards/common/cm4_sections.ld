/* The sections of every Cortex-M4F board. The board's linker script gives MEMORY (regions
 * FLASH and RAM) and STACK_SIZE, then INCLUDEs this file.
 *
 * FLASH: the vector table first (the core reads its initial SP and reset vector at the start
 * of the boot region), code, constants, and the initial values of .data. RAM: .data, .bss,
 * the heap (newlib's `end`; only the QEMU board's semihosting file access uses it), and the
 * stack at the top, STACK_SIZE reserved (the link fails when the rest leaves less). */
ENTRY(cm4_reset)

SECTIONS
{
    .isr_vector :
    {
        . = ALIGN(4);
        KEEP(*(.isr_vector))
    } > FLASH

    .text :
    {
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx :
    {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > FLASH

    _sidata = LOADADDR(.data);
    .data :
    {
        . = ALIGN(4);
        _sdata = .;
        *(.data*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH

    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        _sbss = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM

    end = .;
    _end = .;

    .stack (NOLOAD) :
    {
        . = ALIGN(8);
        . = . + STACK_SIZE;
        . = ALIGN(8);
    } > RAM

    _estack = ORIGIN(RAM) + LENGTH(RAM);

    /DISCARD/ :
    {
        *(.ARM.attributes.discard)
    }
}
