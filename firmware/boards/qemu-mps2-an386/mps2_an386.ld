/* QEMU's mps2-an386 (the MPS2+ FPGA image AN386 for the Cortex-M4): code in the 4 MiB ZBT
 * SSRAM1 at 0 (where the core boots and `-kernel` loads the image), data in the 4 MiB ZBT
 * SSRAM2/3 at 0x20000000 (Arm AN386, "memory map"; QEMU hw/arm/mps2.c). */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 4M
}

STACK_SIZE = 16K;

INCLUDE cm4_sections.ld
