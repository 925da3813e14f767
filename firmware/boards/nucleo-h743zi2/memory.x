/* STM32H743ZI (NUCLEO-H743ZI2): 2 MiB of flash in two banks of 1 MiB (eight 128 KiB sectors
   each), RM0433 section 4.3. Bank 1 holds the program; bank 2 (0x08100000) holds the learner's
   saved state (src/flash.rs) and is not in this map. RAM is the DTCM (128 KiB, the core's own,
   zero wait states): .data, .bss and the stack. The learner's models live in the AXI SRAM
   (512 KiB at 0x24000000) in the NOLOAD section .axisram: not zeroed by cortex-m-rt, the board
   zeroes them before first use (src/main.rs). */
MEMORY
{
  FLASH   : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM     : ORIGIN = 0x20000000, LENGTH = 128K
  AXISRAM : ORIGIN = 0x24000000, LENGTH = 512K
}

SECTIONS
{
  .axisram (NOLOAD) : ALIGN(8)
  {
    *(.axisram .axisram.*);
    . = ALIGN(8);
  } > AXISRAM
} INSERT AFTER .bss;
