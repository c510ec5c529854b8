/* QEMU mps2-an386 (Cortex-M4 with FPU): code in ZBT SSRAM1 at 0, data in ZBT SSRAM2/3. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4096K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4096K
}
INCLUDE cortex_m.ld.inc
