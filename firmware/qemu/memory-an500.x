/* QEMU mps2-an500 (AN500: Cortex-M7 on the MPS2 board): 4 MiB of ZBT SSRAM1 at 0 for code,
   4 MiB of ZBT SSRAM 2&3 at 0x20000000 for data, as the AN386 (QEMU's hw/arm/mps2.c); the
   AN500's 16 MiB of PSRAM at 0x60000000 is left unused. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
