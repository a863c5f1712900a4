/*
 * QEMU's stm32vldiscovery machine: an STM32F100RB with 128 KiB flash and 8 KiB RAM. QEMU loads the ELF into
 * flash and starts from the vector table at 0x08000000, as the real part does.
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 128K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 8K
}

STACK_SIZE = 2K;

INCLUDE sections.ld
