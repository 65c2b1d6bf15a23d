//! The emulated power stage's output enable: the one bit without which the bridge does not
//! switch, whatever the duties.
//!
//! On the B-G431B-ESC1 this is TIM1's main output enable (MOE, cleared by its fault path). The
//! QEMU machine has no timer that drives a bridge, so the bit is bit 0 of the FPGAIO LED0
//! register ([`FPGAIO_BASE`]; QEMU `hw/misc/mps2-fpgaio.c`, mapped at 0x4002_8000 on
//! mps2-an385/an386 by `hw/arm/mps2.c`): a register of the emulated machine, not a variable of
//! the firmware, so that
//! - the emulated bridge ([`crate::plant::SimJoint`]) switches only while the bit reads 1:
//!   it reads the register every PWM period, as a bridge sees the enable line;
//! - the fault paths clear it with one store ([`crate::fail_safe::power_stage_off`]);
//! - a system reset (the watchdog's) clears it in the emulated hardware: QEMU's FPGAIO reset
//!   sets LED0 to 0, as a timer's reset clears MOE;
//! - QEMU reports it independently of the firmware: `-trace mps2_fpgaio_write` prints every
//!   store (`offset 0x0 data 0x1`: outputs enabled, `data 0x0`: disabled), which is how the
//!   QEMU tests read the PWM outputs' state.
//!
//! The firmware stores to it only when the bit changes (one trace line per switch-on or
//! switch-off), keeping LED0's other bit (LED1) as it is.

use volatile_register::RW;

/// Base address of the FPGAIO block on mps2-an386.
pub const FPGAIO_BASE: usize = 0x4002_8000;
/// Offset of LED0 (user LEDs; two bits on mps2-an386) in the FPGAIO block.
pub const LED0_OFFSET: usize = 0x0;
/// The output-enable bit in LED0.
pub const OUTPUT_ENABLE: u32 = 1 << 0;

/// The address of the register that holds the output enable.
pub const fn register_address() -> usize {
    FPGAIO_BASE + LED0_OFFSET
}

/// The power stage's output enable (see the module documentation).
pub struct OutputEnable {
    reg: &'static RW<u32>,
}

impl OutputEnable {
    /// The output enable held in bit 0 of the 32-bit register at `address`.
    ///
    /// # Safety
    /// `address` must be a readable and writable 32-bit register or word of memory that
    /// nothing else writes but [`crate::fail_safe::power_stage_off`].
    pub unsafe fn new(address: usize) -> Self {
        // SAFETY: the caller guarantees a register lives at `address`.
        Self {
            reg: unsafe { &*(address as *const RW<u32>) },
        }
    }

    /// An output enable in a word of host memory, for unit tests of the plant and the loop.
    #[cfg(test)]
    pub fn in_memory() -> Self {
        let word: &'static mut u32 = std::boxed::Box::leak(std::boxed::Box::new(0));
        // SAFETY: a leaked, aligned word that only this handle uses.
        unsafe { Self::new(word as *mut u32 as usize) }
    }

    /// The register's address.
    pub fn address(&self) -> usize {
        self.reg as *const RW<u32> as usize
    }

    /// Switches the outputs on or off (stores only if the bit changes).
    #[inline(always)]
    pub fn set(&mut self, on: bool) {
        let old = self.reg.read();
        let new = if on {
            old | OUTPUT_ENABLE
        } else {
            old & !OUTPUT_ENABLE
        };
        if new != old {
            // SAFETY: a store to the register the constructor was given.
            unsafe { self.reg.write(new) };
        }
    }

    /// Whether the outputs are enabled (the bit as the register reads now).
    #[inline(always)]
    pub fn is_on(&self) -> bool {
        self.reg.read() & OUTPUT_ENABLE != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_and_read_back_keep_the_other_bits() {
        let mut enable = OutputEnable::in_memory();
        assert!(!enable.is_on());
        // SAFETY: the test's own word.
        unsafe { enable.reg.write(0b10) };
        enable.set(true);
        assert!(enable.is_on());
        assert_eq!(enable.reg.read(), 0b11);
        enable.set(false);
        assert!(!enable.is_on());
        assert_eq!(enable.reg.read(), 0b10);
    }
}
