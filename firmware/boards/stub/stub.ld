/* The core alone, for measuring it: laid out as on an STM32F446RE (512 KiB flash at
 * 0x08000000, 128 KiB SRAM at 0x20000000), with the stack the core needs. Never run. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 512K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 128K
}

STACK_SIZE = 1K;

INCLUDE cm4_sections.ld
