/* STM32F103C8 ("blue pill"): 64 KiB of flash, 20 KiB of SRAM. (Many blue pills carry a
   C8 that has 128 KiB, or a CB; 64 KiB is what the part guarantees.) */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 64K
  RAM   : ORIGIN = 0x20000000, LENGTH = 20K
}
