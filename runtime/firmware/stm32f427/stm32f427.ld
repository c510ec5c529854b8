/* STM32F427xI: 2 MiB flash, 192 KiB contiguous SRAM (SRAM1 112 + SRAM2 16 + SRAM3 64 KiB).
 * The 64 KiB CCM RAM at 0x10000000 is left to the application. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 2048K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 192K
}
INCLUDE cortex_m.ld.inc
