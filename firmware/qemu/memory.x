/* QEMU mps2-an386 (AN386: Cortex-M4F on the MPS2 board): 4 MiB of code RAM at 0, 4 MiB of data
   RAM at 0x20000000 (QEMU's hw/arm/mps2.c). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
