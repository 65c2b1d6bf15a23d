//! Why the chip last reset (RCC_CSR reset flags, RM0440 Rev 4 §7.4.29), read once at boot and
//! cleared, so a watchdog reset after a stall or a fault is visible in the log.

use stm32g4::stm32g431::RCC;

/// The reset source, most telling first when several flags are set (a pin reset flag comes
/// with every internal reset, since the chip drives NRST itself).
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub enum ResetCause {
    /// The independent watchdog expired: the control path stalled or a fault handler ran.
    IndependentWatchdog,
    /// The window watchdog (not used by this firmware).
    WindowWatchdog,
    /// A software reset (SYSRESETREQ, e.g. a debugger's reset).
    Software,
    /// An option-byte load.
    OptionBytes,
    /// Brown-out or power-on.
    PowerOn,
    /// The reset pin (the ST-LINK or the reset button).
    Pin,
    /// A low-power-mode reset, or no flag set.
    Other,
}

/// Reads the reset flags and clears them (RMVF).
pub fn take(rcc: &RCC) -> ResetCause {
    let csr = rcc.csr().read();
    let cause = if csr.iwdgrstf().bit_is_set() {
        ResetCause::IndependentWatchdog
    } else if csr.wwdgrstf().bit_is_set() {
        ResetCause::WindowWatchdog
    } else if csr.sftrstf().bit_is_set() {
        ResetCause::Software
    } else if csr.oblrstf().bit_is_set() {
        ResetCause::OptionBytes
    } else if csr.borrstf().bit_is_set() {
        ResetCause::PowerOn
    } else if csr.pinrstf().bit_is_set() {
        ResetCause::Pin
    } else {
        ResetCause::Other
    };
    rcc.csr().modify(|_, w| w.rmvf().set_bit());
    cause
}
