//! The CMSDK APB watchdog (Arm DDI0479, Cortex-M System Design Kit TRM, "APB watchdog"; QEMU
//! `hw/watchdog/cmsdk-apb-watchdog.c`): resets the machine when the control loop stops.
//!
//! On mps2-an386 QEMU maps it at [`WATCHDOG_BASE`], clocks WDOGCLK from the 25 MHz system
//! clock ([`WDOGCLK_HZ`]) and wires its interrupt to the NMI (`hw/arm/mps2.c`). It works in
//! two stages: the counter counts down from WDOGLOAD; when it reaches zero it raises the
//! interrupt and reloads; when it reaches zero again with the interrupt still raised, it
//! asserts its reset output, which QEMU turns into a system reset (`watchdog_perform_action`,
//! default `-action watchdog=reset`). A write to WDOGINTCLR clears the interrupt and reloads
//! the counter: that is the feed. Writes are refused while WDOGLOCK is locked, so a stray store
//! cannot stop it; [`Watchdog::feed`] unlocks, feeds and locks again.
//!
//! Who feeds it: the main loop, once per current-loop period, after the period's
//! `firmware::Board::tick` (current loop and, when due, servo tick) and the link I/O
//! ([`crate::App::run`]). On this board the servo runs inside that same call, so a stalled
//! current loop or servo tick, a stuck link, or a fault handler spinning all stop the feed.
//! Then, after one watchdog period, the NMI handler (`main.rs`) turns the power stage off and
//! records the expiry ([`crate::reset_cause`]); one period later the machine resets.
//!
//! The period: [`RELOAD`] counts of WDOGCLK on QEMU's virtual clock. The QEMU runs of this
//! board use `-icount shift=0` (`.cargo/config.toml`, `tests/src/qemu.rs`), which makes the
//! virtual clock advance exactly 1 ns per emulated instruction, so one count is
//! [`INSTRUCTIONS_PER_COUNT`] instructions and the period is a number of instructions,
//! whatever the host's load. Without `-icount` the virtual clock is the host's clock, and a
//! host that deschedules QEMU for a period would trip it. The loop is not paced by a timer on
//! QEMU, so the period cannot be compared with the 50 µs PWM period as on the real board
//! (`b-g431b-esc1/src/watchdog.rs`: ≈ 2 ms); it is chosen against the longest interval
//! between two feeds measured in a full host session ([`Watchdog::longest_interval`], printed
//! at the end of every run and checked by the end-to-end test), with a wide margin because a
//! period that fires in normal operation ends the session.

use core::sync::atomic::{AtomicU32, Ordering};

/// Base address of the watchdog on mps2-an385/an386.
pub const WATCHDOG_BASE: usize = 0x4000_8000;
/// WDOGCLK, Hz (QEMU's `SYSCLK_FRQ` for the MPS2 FPGA images).
pub const WDOGCLK_HZ: u32 = 25_000_000;
/// Emulated instructions per WDOGCLK count with `-icount shift=0` (1 ns per instruction).
pub const INSTRUCTIONS_PER_COUNT: u32 = 1_000_000_000 / WDOGCLK_HZ;
/// WDOGLOAD: counts from a feed to the interrupt (NMI), and again from the interrupt to the
/// reset. 250 000 counts = 10 ms of virtual time = 10 million emulated instructions.
pub const RELOAD: u32 = 250_000;
const _: () = assert!(RELOAD > 0, "WDOGLOAD 0 would expire at once");
/// One stage of the watchdog, µs of virtual time.
pub const PERIOD_US: u32 = (RELOAD as u64 * 1_000_000 / WDOGCLK_HZ as u64) as u32;

/// WDOGLOAD.
const LOAD: usize = 0x000;
/// WDOGVALUE: the counter now.
const VALUE: usize = 0x004;
/// WDOGCONTROL.
const CONTROL: usize = 0x008;
/// WDOGINTCLR: any write clears the interrupt and reloads the counter.
const INTCLR: usize = 0x00c;
/// WDOGRIS: bit 0, the raw interrupt.
const RIS: usize = 0x010;
/// WDOGLOCK: writing [`UNLOCK_KEY`] enables writes, anything else disables them.
const LOCK: usize = 0xc00;
/// WDOGCONTROL.INTEN: counter and interrupt enabled.
const CONTROL_INTEN: u32 = 1 << 0;
/// WDOGCONTROL.RESEN: the second expiry resets.
const CONTROL_RESEN: u32 = 1 << 1;
/// The key that unlocks the registers.
const UNLOCK_KEY: u32 = 0x1ACC_E551;

/// The current-loop period (device time, `firmware::Board::ticks`, low 32 bits) of the last
/// feed, for the NMI handler's report.
static LAST_FED_PERIOD: AtomicU32 = AtomicU32::new(0);

/// The current-loop period of the last feed (low 32 bits).
pub fn last_fed_period() -> u32 {
    LAST_FED_PERIOD.load(Ordering::Relaxed)
}

/// The started watchdog.
pub struct Watchdog {
    base: usize,
    least_value: u32,
}

impl Watchdog {
    /// Starts the watchdog at `base` with the period [`RELOAD`], interrupt and reset enabled,
    /// and locks it. It runs until the next reset.
    ///
    /// # Safety
    /// `base` must be the address of a CMSDK APB watchdog that nothing else uses.
    pub unsafe fn start(base: usize) -> Self {
        let dog = Self {
            base,
            least_value: RELOAD,
        };
        // SAFETY: register stores to the block the caller handed over.
        unsafe {
            dog.write(LOCK, UNLOCK_KEY);
            dog.write(LOAD, RELOAD);
            dog.write(INTCLR, 1);
            dog.write(CONTROL, CONTROL_INTEN | CONTROL_RESEN);
            dog.write(LOCK, 0);
        }
        dog
    }

    /// Reloads the counter; `period` is the current-loop period it is fed in (device time).
    #[inline(always)]
    pub fn feed(&mut self, period: u32) {
        // SAFETY: reads and stores of the watchdog's own registers.
        unsafe {
            let value = self.read(VALUE);
            if value < self.least_value {
                self.least_value = value;
            }
            self.write(LOCK, UNLOCK_KEY);
            self.write(INTCLR, 1);
            self.write(LOCK, 0);
        }
        LAST_FED_PERIOD.store(period, Ordering::Relaxed);
    }

    /// The longest interval between two feeds so far (or from the start to the first), in
    /// WDOGCLK counts.
    pub fn longest_interval(&self) -> u32 {
        RELOAD - self.least_value
    }

    unsafe fn read(&self, offset: usize) -> u32 {
        // SAFETY: the caller's register block (see `start`).
        unsafe { core::ptr::read_volatile((self.base + offset) as *const u32) }
    }

    unsafe fn write(&self, offset: usize, value: u32) {
        // SAFETY: the caller's register block (see `start`).
        unsafe { core::ptr::write_volatile((self.base + offset) as *mut u32, value) }
    }
}

/// Whether the watchdog at `base` has raised its interrupt (it expired once without a feed).
///
/// # Safety
/// `base` must be the address of a CMSDK APB watchdog.
pub unsafe fn expired(base: usize) -> bool {
    // SAFETY: a read of WDOGRIS of the caller's watchdog.
    unsafe { core::ptr::read_volatile((base + RIS) as *const u32) & 1 != 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_in_instructions_and_time() {
        assert_eq!(INSTRUCTIONS_PER_COUNT, 40);
        assert_eq!(PERIOD_US, 10_000);
    }
}
