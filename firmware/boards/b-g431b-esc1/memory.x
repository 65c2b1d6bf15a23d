/* STM32G431CB (RM0440 §2.2, datasheet DS12589 §3.5):
 *   FLASH  128 KiB at 0x0800_0000; the last 2 KiB page (63, 0x0801_F800) holds the stored
 *          settings (src/flash_store.rs), so the linker gets 126 KiB
 *   SRAM1   16 KiB at 0x2000_0000, SRAM2 6 KiB right after it: one 22 KiB RAM region
 *   CCM SRAM 10 KiB at 0x1000_0000, on the core's I- and D-buses (zero wait state for code);
 *            not reachable by DMA, so link buffers stay in RAM. */
MEMORY
{
  FLASH  : ORIGIN = 0x08000000, LENGTH = 126K
  RAM    : ORIGIN = 0x20000000, LENGTH = 22K
  CCMRAM : ORIGIN = 0x10000000, LENGTH = 10K
}

/* Code placed with #[link_section = ".ccmram.text.*"] (the current-loop interrupt) runs from
 * CCM SRAM; its image is stored in flash right after .data's and copied at start-up by
 * `g431::ccm::load` before interrupts are enabled. */
SECTIONS
{
  .ccmram : ALIGN(4)
  {
    __sccmram = .;
    *(.ccmram .ccmram.*)
    . = ALIGN(4);
    __eccmram = .;
  } > CCMRAM AT > FLASH
  __siccmram = LOADADDR(.ccmram);
} INSERT AFTER .uninit;
