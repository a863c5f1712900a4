/*
 * The STM32F103C8 ("Blue Pill"): 64 KiB flash, 20 KiB RAM. The ZET6 (512 KiB, 64 KiB) runs the same image:
 * both map flash at 0x08000000 and RAM at 0x20000000, so the smaller part's sizes are the ones to link for.
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 64K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 20K
}

STACK_SIZE = 2K;

INCLUDE sections.ld
