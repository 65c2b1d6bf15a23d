//! Why the machine last reset, read once at boot: the record the watchdog's NMI handler leaves
//! in RAM that a reset does not clear.
//!
//! The CMSDK watchdog has no reset-cause flag and the MPS2 has no reset-cause register, so the
//! NMI handler, which runs when the watchdog expires the first time (one period before it
//! resets the machine), writes a [`Record`] to the FPGA block RAM at [`RECORD_ADDRESS`]. The
//! firmware does not link anything there (`memory.x`), and QEMU's system reset leaves RAM as it
//! is: it resets the devices and the CPU and restores only the ELF's loaded segments
//! (`hw/core/loader.c`, `rom_reset`), which is why the record cannot live in `.bss` or
//! `.uninit` (both inside the RAM segment the ELF loads, zeroed again on reset). A cold start
//! finds the block RAM zero: no valid record. [`take`] clears the record, so it is reported
//! once.

/// The record's address: the start of the 16 KiB FPGA block RAM of mps2-an385/an386.
pub const RECORD_ADDRESS: usize = 0x0100_0000;
/// Marks a record as written by this firmware.
const MAGIC: u32 = 0x4850_4d57; // "HPMW"

/// What the NMI handler saw when the watchdog expired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C)]
pub struct Record {
    /// [`MAGIC`].
    magic: u32,
    /// The current-loop period (device time, low 32 bits) of the watchdog's last feed.
    pub last_fed_period: u32,
    /// Whether the power stage's outputs were still enabled when the NMI handler started
    /// (before it turned them off): 1 if they were.
    pub outputs_were_enabled: u32,
    /// The bitwise complement of the other three words' xor.
    check: u32,
}

impl Record {
    /// A record of a watchdog expiry.
    pub const fn new(last_fed_period: u32, outputs_were_enabled: bool) -> Self {
        let outputs = outputs_were_enabled as u32;
        Self {
            magic: MAGIC,
            last_fed_period,
            outputs_were_enabled: outputs,
            check: !(MAGIC ^ last_fed_period ^ outputs),
        }
    }

    /// Whether the words are a record this firmware wrote (not left-over or cold RAM).
    pub const fn is_valid(&self) -> bool {
        self.magic == MAGIC
            && self.outputs_were_enabled <= 1
            && self.check == !(self.magic ^ self.last_fed_period ^ self.outputs_were_enabled)
    }
}

/// Why the firmware is starting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResetCause {
    /// No valid record: a cold start (QEMU started), or a reset that was not the watchdog's.
    PowerOn,
    /// The watchdog expired (its NMI handler left this record) and then reset the machine.
    Watchdog(Record),
}

/// Writes the record of a watchdog expiry (from the NMI handler).
///
/// # Safety
/// Only on mps2-an385/an386, where [`RECORD_ADDRESS`] is block RAM that nothing else uses.
pub unsafe fn record(record: Record) {
    // SAFETY: the caller guarantees the block RAM; the address is word aligned.
    unsafe { core::ptr::write_volatile(RECORD_ADDRESS as *mut Record, record) };
}

/// Reads the record and clears it.
///
/// # Safety
/// As [`record`].
pub unsafe fn take() -> ResetCause {
    // SAFETY: as `record`.
    let found = unsafe { core::ptr::read_volatile(RECORD_ADDRESS as *const Record) };
    // SAFETY: as `record`.
    unsafe {
        core::ptr::write_volatile(
            RECORD_ADDRESS as *mut Record,
            Record {
                magic: 0,
                last_fed_period: 0,
                outputs_were_enabled: 0,
                check: 0,
            },
        )
    };
    if found.is_valid() {
        ResetCause::Watchdog(found)
    } else {
        ResetCause::PowerOn
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_check_themselves() {
        let r = Record::new(123_456, true);
        assert!(r.is_valid());
        assert!(Record::new(0, false).is_valid());
        let zero = Record {
            magic: 0,
            last_fed_period: 0,
            outputs_were_enabled: 0,
            check: 0,
        };
        assert!(!zero.is_valid(), "cold block RAM is no record");
        let mut flipped = r;
        flipped.last_fed_period ^= 1 << 7;
        assert!(!flipped.is_valid());
    }
}
