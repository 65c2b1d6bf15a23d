//! The power stage's last line of defence when the software stops: what every fault handler
//! (`main.rs`: panic, HardFault, NMI, unexpected exceptions) calls before anything else.
//!
//! [`power_stage_off`] masks interrupts and clears the power stage's output enable
//! ([`crate::power_stage`], bit 0 of the FPGAIO LED0 register) with one store: from the next
//! PWM period on the emulated bridge has every switch off. It is the QEMU board's counterpart of
//! `b-g431b-esc1/src/fail_safe.rs`, which clears TIM1's MOE. The board uses no interrupts, so
//! masking them guards only against a future one re-enabling the outputs behind a handler; the
//! NMI (the watchdog's) cannot be masked and does not need to be: its handler only turns the
//! outputs off too.

#[cfg(target_arch = "arm")]
use crate::power_stage::{register_address, OUTPUT_ENABLE};

/// Masks interrupts, then disables the power stage's outputs; returns whether they were
/// enabled. Safe to call from any context, any number of times, even before the plant was
/// created (the bit then already reads 0).
#[cfg(target_arch = "arm")]
#[inline(always)]
pub fn power_stage_off() -> bool {
    cortex_m::interrupt::disable();
    let reg = register_address() as *mut u32;
    // SAFETY: a read-modify-write of FPGAIO LED0 that clears only the output enable; the
    // caller is a fault handler about to stop, so nothing races with it.
    let old = unsafe { core::ptr::read_volatile(reg) };
    // SAFETY: as above.
    unsafe { core::ptr::write_volatile(reg, old & !OUTPUT_ENABLE) };
    old & OUTPUT_ENABLE != 0
}

/// Whether the power stage's outputs are enabled, as the register reads now.
#[cfg(target_arch = "arm")]
pub fn outputs_enabled() -> bool {
    // SAFETY: a read of FPGAIO LED0.
    unsafe { core::ptr::read_volatile(register_address() as *const u32) & OUTPUT_ENABLE != 0 }
}

/// Prints a fault handler's message on the semihosting console, through a stream of its own:
/// `hprintln!` shares one behind a `RefCell`, which a handler that interrupted a print would
/// find borrowed (and panic).
#[cfg(target_arch = "arm")]
pub fn report(args: core::fmt::Arguments) {
    use core::fmt::Write;
    if let Ok(mut out) = cortex_m_semihosting::hio::hstdout() {
        let _ = out.write_fmt(args);
        let _ = out.write_str("\n");
    }
}

/// What an output-enable state prints as.
pub fn outputs_state(enabled: bool) -> &'static str {
    if enabled {
        "enabled"
    } else {
        "disabled"
    }
}

/// Spins (interrupts masked, outputs off) until the watchdog resets the machine: without feeds
/// its NMI follows within one period and the reset one period later (`crate::watchdog`).
#[cfg(target_arch = "arm")]
pub fn wait_for_reset() -> ! {
    loop {
        cortex_m::asm::nop();
    }
}
