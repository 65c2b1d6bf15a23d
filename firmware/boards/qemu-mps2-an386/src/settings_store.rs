//! Where this board keeps its settings block (`firmware::settings`): the FPGA block RAM of
//! mps2-an386 at [`SETTINGS_ADDRESS`], 4 KiB above the watchdog's reset record
//! ([`crate::reset_cause`]).
//!
//! Why there: the machine has no flash, and block RAM is the memory a reset does not clear
//! (QEMU's system reset restores only the ELF's loaded segments; `.bss` and `.uninit` lie in
//! them, see [`crate::reset_cause`]), so settings written over the link survive a watchdog or
//! software reset within one QEMU run, as flash settings survive a reset on the real board.
//! They do not survive the QEMU process: a new run starts with the block RAM zero, which this
//! store reads as erased (never configured). A test (or a lab) that wants a board to boot
//! with stored settings preloads the block with QEMU's generic loader:
//! `-device loader,file=block.bin,addr=0x01001000,force-raw=on` (a block written by
//! `firmware::settings::encode`).
//!
//! Not semihosting files: they would survive QEMU runs, but they need the host's file system
//! and a debugger-style call per access, and they could not be read back after a watchdog
//! reset in the fault tests without the host's cooperation.

use firmware::settings::{SettingsStore, SETTINGS_BLOCK_LEN};

/// Address of the settings block: block RAM + 4 KiB.
pub const SETTINGS_ADDRESS: usize = 0x0100_1000;

/// The settings block in block RAM.
pub struct BlockRamStore {
    base: *mut u8,
}

/// Reads and writes of block RAM cannot fail.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Never {}

impl BlockRamStore {
    /// The store at `base`.
    ///
    /// # Safety
    /// `base .. base + SETTINGS_BLOCK_LEN` must be RAM that nothing else uses.
    pub const unsafe fn new(base: usize) -> Self {
        Self {
            base: base as *mut u8,
        }
    }
}

impl SettingsStore for BlockRamStore {
    type Error = Never;

    fn read(&mut self, block: &mut [u8; SETTINGS_BLOCK_LEN]) -> Result<(), Never> {
        for (i, b) in block.iter_mut().enumerate() {
            // SAFETY: inside the block this store owns (see `new`).
            *b = unsafe { core::ptr::read_volatile(self.base.add(i)) };
        }
        // Cold block RAM reads zero: that is this memory's erased state.
        if block.iter().all(|&b| b == 0) {
            block.fill(0xFF);
        }
        Ok(())
    }

    fn write(&mut self, block: &[u8; SETTINGS_BLOCK_LEN]) -> Result<(), Never> {
        for (i, &b) in block.iter().enumerate() {
            // SAFETY: inside the block this store owns (see `new`).
            unsafe { core::ptr::write_volatile(self.base.add(i), b) };
        }
        Ok(())
    }
}
