/* STM32F446RE: 512 KiB of flash at 0x08000000, 128 KiB of SRAM (SRAM1 112 KiB and SRAM2
 * 16 KiB, contiguous) at 0x20000000 (RM0390 §2.2.2 and §2.3). */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 512K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 128K
}

STACK_SIZE = 2K;

INCLUDE cm4_sections.ld
