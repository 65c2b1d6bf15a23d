//! The board's settings block (`firmware::settings`) in the last page of the STM32G431CB's
//! flash: page [`SETTINGS_PAGE`] (2 KiB at [`SETTINGS_ADDRESS`]), which `memory.x` keeps out
//! of the linker's FLASH region so no code or data is ever placed there.
//!
//! RM0440 Rev 4 §3 (embedded flash memory):
//! - §3.3.5 unlocking: FLASH_KEYR ← 0x4567_0123, then 0xCDEF_89AB; FLASH_CR.LOCK clears;
//! - §3.3.7 page erase: wait FLASH_SR.BSY = 0, clear the error flags, FLASH_CR ← PER | PNB,
//!   then STRT; wait BSY = 0;
//! - §3.3.8 programming: FLASH_CR.PG = 1, write each 64-bit double word as two 32-bit words
//!   (low address first) to an erased, double-word aligned address; wait BSY = 0 after each
//!   and check PROGERR/WRPERR/PGAERR/SIZERR/PGSERR/MISERR;
//! - §3.3.3: after an erase or programming, the data cache may hold stale lines of the page:
//!   it is reset (FLASH_ACR.DCRST with DCEN = 0) before the page is read back.
//!
//! An erase stalls every fetch from flash for its duration (22 ms typical, 40 ms max, DS12589
//! §5.3.10), the interrupt vectors included: the current loop misses about 450 periods. A
//! write is therefore only ever made while the board is Stopped (the controller refuses
//! SetSettings otherwise, and the power stage is off), and the IWDG (≈ 2 ms,
//! `watchdog.rs`) is stretched to ≈ 4 s around it ([`crate::watchdog::stretch_for_flash`])
//! and restored after. Every wait is bounded ([`crate::bounded`]) and a timeout is a failed
//! write (the controller answers `StoreFailed`).
//!
//! Not verified on hardware: the erase/program sequence and the IWDG stretch have only been
//! compiled; the block layout and CRC are the host-tested `firmware::settings` codec.

use firmware::settings::SETTINGS_BLOCK_LEN;
use protocol::SettingsFault;

/// A short name of why stored settings were refused, for the boot log (no `core::fmt`).
pub fn fault_name(f: &SettingsFault) -> &'static str {
    match f {
        SettingsFault::BadMagic => "bad magic: not a settings block",
        SettingsFault::WrongVersion(_) => "another settings format version",
        SettingsFault::BadLength(_) => "stored length does not fit",
        SettingsFault::BadCrc => "CRC mismatch",
        SettingsFault::Malformed => "body does not decode",
        SettingsFault::Invalid(_) => "a field is invalid",
        SettingsFault::ReadFailed => "flash read failed",
    }
}

/// Flash page size of the STM32G431 (single bank), bytes.
pub const PAGE_SIZE: u32 = 2048;
/// The last page of the 128 KiB flash: pages 0..=63.
pub const SETTINGS_PAGE: u32 = 63;
/// Start of flash.
pub const FLASH_BASE: u32 = 0x0800_0000;
/// Address of the settings block: the start of the last page (0x0801_F800).
pub const SETTINGS_ADDRESS: u32 = FLASH_BASE + SETTINGS_PAGE * PAGE_SIZE;

const _: () = assert!(SETTINGS_BLOCK_LEN as u32 <= PAGE_SIZE);
const _: () = assert!(SETTINGS_BLOCK_LEN % 8 == 0, "programmed in double words");
const _: () = assert!(SETTINGS_ADDRESS == 0x0801_F800);

/// The block as the double words (low word, high word) programmed in order, with the
/// byte offset of each.
pub fn double_words(
    block: &[u8; SETTINGS_BLOCK_LEN],
) -> impl Iterator<Item = (u32, u32, u32)> + '_ {
    block.chunks_exact(8).enumerate().map(|(i, c)| {
        let lo = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        let hi = u32::from_le_bytes([c[4], c[5], c[6], c[7]]);
        ((i * 8) as u32, lo, hi)
    })
}

/// FLASH_CR value of a page erase of `page` (PER | PNB), before STRT.
pub const fn erase_bits(page: u32) -> u32 {
    CR_PER | ((page & 0x7F) << 3)
}

/// FLASH_CR.PG.
pub const CR_PG: u32 = 1 << 0;
/// FLASH_CR.PER.
pub const CR_PER: u32 = 1 << 1;
/// FLASH_CR.STRT.
pub const CR_STRT: u32 = 1 << 16;
/// FLASH_CR.LOCK.
pub const CR_LOCK: u32 = 1 << 31;
/// FLASH_SR.BSY.
pub const SR_BSY: u32 = 1 << 16;
/// FLASH_SR error flags of an erase or programming (OPERR, PROGERR, WRPERR, PGAERR, SIZERR,
/// PGSERR, MISERR, FASTERR) and EOP: written 1 to clear.
pub const SR_CLEAR: u32 = 0x3FB;
/// The error flags alone.
pub const SR_ERRORS: u32 = SR_CLEAR & !1;

#[cfg(target_arch = "arm")]
mod device {
    use super::*;
    use crate::bounded::wait_until;
    use firmware::settings::SettingsStore;
    use stm32g4::stm32g431::FLASH;

    const KEY1: u32 = 0x4567_0123;
    const KEY2: u32 = 0xCDEF_89AB;
    /// Polls of FLASH_SR.BSY for one erase: 40 ms at 170 MHz is 6.8 M cycles, a poll takes
    /// several; 20 M polls bound it well above.
    const ERASE_POLLS: u32 = 20_000_000;
    /// Polls for one double word (82 µs max, DS12589).
    const PROGRAM_POLLS: u32 = 200_000;
    /// FLASH_ACR.DCEN and DCRST.
    const ACR_DCEN: u32 = 1 << 10;
    const ACR_DCRST: u32 = 1 << 12;

    /// Why a write failed.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
    pub enum FlashError {
        /// FLASH_SR.BSY did not clear in time.
        Busy,
        /// An error flag after erase or programming (FLASH_SR).
        Status(u32),
        /// The IWDG could not be stretched for the erase.
        Watchdog,
        /// The page did not read back as written.
        Verify,
    }

    /// The settings page, behind the flash controller.
    pub struct FlashStore {
        flash: FLASH,
    }

    impl FlashStore {
        /// The store, given the flash controller (after the clock set-up set its latency).
        pub fn new(flash: FLASH) -> Self {
            Self { flash }
        }

        fn wait_idle(&self, polls: u32) -> Result<(), FlashError> {
            wait_until(polls, || self.flash.sr().read().bits() & SR_BSY == 0)
                .map_err(|_| FlashError::Busy)?;
            let sr = self.flash.sr().read().bits();
            if sr & SR_ERRORS != 0 {
                // SAFETY: write-1-to-clear flags.
                self.flash.sr().write(|w| unsafe { w.bits(SR_CLEAR) });
                return Err(FlashError::Status(sr));
            }
            Ok(())
        }

        fn erase_and_program(
            &mut self,
            block: &[u8; SETTINGS_BLOCK_LEN],
        ) -> Result<(), FlashError> {
            self.wait_idle(PROGRAM_POLLS)?;
            // SAFETY: RM0440 §3.7 register values (keys, CR bits, SR write-1-to-clear).
            unsafe {
                if self.flash.cr().read().bits() & CR_LOCK != 0 {
                    self.flash.keyr().write(|w| w.bits(KEY1));
                    self.flash.keyr().write(|w| w.bits(KEY2));
                }
                self.flash.sr().write(|w| w.bits(SR_CLEAR));
                self.flash.cr().write(|w| w.bits(erase_bits(SETTINGS_PAGE)));
                self.flash
                    .cr()
                    .write(|w| w.bits(erase_bits(SETTINGS_PAGE) | CR_STRT));
            }
            let erased = self.wait_idle(ERASE_POLLS);
            // SAFETY: as above.
            unsafe { self.flash.cr().write(|w| w.bits(CR_PG)) };
            let programmed = erased.and_then(|()| {
                for (offset, lo, hi) in double_words(block) {
                    let at = (SETTINGS_ADDRESS + offset) as *mut u32;
                    // SAFETY: the erased settings page, double-word aligned, PG set.
                    unsafe {
                        core::ptr::write_volatile(at, lo);
                        core::ptr::write_volatile(at.add(1), hi);
                    }
                    self.wait_idle(PROGRAM_POLLS)?;
                }
                Ok(())
            });
            // SAFETY: PG off and lock again; then reset the data cache (DCEN off first).
            unsafe {
                self.flash.cr().write(|w| w.bits(CR_LOCK));
                let acr = self.flash.acr().read().bits();
                self.flash.acr().write(|w| w.bits(acr & !ACR_DCEN));
                self.flash
                    .acr()
                    .write(|w| w.bits((acr & !ACR_DCEN) | ACR_DCRST));
                self.flash.acr().write(|w| w.bits(acr & !ACR_DCRST));
            }
            programmed
        }
    }

    impl SettingsStore for FlashStore {
        type Error = FlashError;

        fn read(&mut self, block: &mut [u8; SETTINGS_BLOCK_LEN]) -> Result<(), FlashError> {
            for (i, b) in block.iter_mut().enumerate() {
                // SAFETY: inside the settings page, which the linker never uses.
                *b = unsafe {
                    core::ptr::read_volatile((SETTINGS_ADDRESS as usize + i) as *const u8)
                };
            }
            Ok(())
        }

        fn write(&mut self, block: &[u8; SETTINGS_BLOCK_LEN]) -> Result<(), FlashError> {
            crate::watchdog::stretch_for_flash().map_err(|_| FlashError::Watchdog)?;
            let result = self.erase_and_program(block);
            let restored = crate::watchdog::restore_after_flash();
            result?;
            restored.map_err(|_| FlashError::Watchdog)?;
            let mut back = [0u8; SETTINGS_BLOCK_LEN];
            self.read(&mut back)?;
            if &back != block {
                return Err(FlashError::Verify);
            }
            Ok(())
        }
    }
}

#[cfg(target_arch = "arm")]
pub use device::{FlashError, FlashStore};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_block_is_programmed_as_little_endian_double_words_in_order() {
        let mut block = [0xFFu8; SETTINGS_BLOCK_LEN];
        block[..8].copy_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8]);
        block[SETTINGS_BLOCK_LEN - 1] = 0x7E;
        let words: Vec<_> = double_words(&block).collect();
        assert_eq!(words.len(), SETTINGS_BLOCK_LEN / 8);
        assert_eq!(words[0], (0, 0x0403_0201, 0x0807_0605));
        assert_eq!(
            words[words.len() - 1],
            ((SETTINGS_BLOCK_LEN - 8) as u32, 0xFFFF_FFFF, 0x7EFF_FFFF)
        );
    }

    #[test]
    fn the_page_is_the_last_one_and_outside_the_linked_flash() {
        assert_eq!(erase_bits(63), CR_PER | (63 << 3));
        let memory_x = include_str!("../memory.x");
        let linked = memory_x
            .lines()
            .find_map(|l| {
                l.trim()
                    .strip_prefix("FLASH  : ORIGIN = 0x08000000, LENGTH = ")
            })
            .expect("memory.x FLASH line");
        let kib: u32 = linked
            .trim_end_matches('K')
            .parse()
            .expect("FLASH length in K");
        println!("linked flash {kib} KiB, settings page at {SETTINGS_ADDRESS:#010x}");
        assert!(FLASH_BASE + kib * 1024 <= SETTINGS_ADDRESS);
        assert_eq!(SETTINGS_ADDRESS + PAGE_SIZE, FLASH_BASE + 128 * 1024);
    }
}
