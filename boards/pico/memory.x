/* Raspberry Pi Pico (RP2040): 2 MiB of QSPI flash (W25Q080) executed in place, the
   second-stage bootloader in its first 256 bytes; 264 KiB of SRAM (the striped 256 KiB
   used here, SRAM4/SRAM5 left free). */
MEMORY {
    BOOT2 : ORIGIN = 0x10000000, LENGTH = 0x100
    FLASH : ORIGIN = 0x10000100, LENGTH = 2048K - 0x100
    RAM   : ORIGIN = 0x20000000, LENGTH = 256K
}

EXTERN(BOOT2_FIRMWARE)

SECTIONS {
    /* The boot ROM loads and runs these 256 bytes: they set up execute-in-place. */
    .boot2 ORIGIN(BOOT2) :
    {
        KEEP(*(.boot2));
    } > BOOT2
} INSERT BEFORE .text;
