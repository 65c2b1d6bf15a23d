//! The independent watchdog (IWDG, RM0440 Rev 4 §42): resets the chip when the control path
//! stops.
//!
//! Who feeds it: the current-loop interrupt, every PWM period (50 µs), but only while the
//! servo task is alive ([`crate::heartbeat::ServoHeartbeat`]). So
//! - a stalled current loop (stuck interrupt, interrupts masked, a fault handler spinning)
//!   stops the feed at once: reset after [`TIMEOUT_US_MIN`]..[`TIMEOUT_US_MAX`];
//! - a stalled servo tick (the current loop still runs) makes the current loop hold the power
//!   stage off and stop feeding after the heartbeat's allowance: reset a few servo periods
//!   plus the timeout later.
//!
//! The period: ÷4 prescaler and reload 15, i.e. 64 LSI cycles, 1.88 ms at the fastest LSI
//! (34 kHz) to 2.17 ms at the slowest (29.5 kHz; DS12589 LSI characteristics, not measured
//! here). Short, because while the current loop is stuck the bridge keeps applying the last
//! duties with no software over-current trip (only the one-polarity comparator trip,
//! [`crate::over_current`], still watches the current); long enough (≥ 37 missed 50 µs periods) that
//! no legitimate delay of the highest-priority interrupt comes near it. The servo may run at
//! only 100 Hz (`config::SERVO_HZ_MIN`): that is why the servo does not feed the watchdog
//! itself, which would force a timeout above 10 ms.
//!
//! The counter is frozen while the core is halted by a debugger (`DBG_IWDG_STOP`, set in
//! [`crate::fail_safe::freeze_on_debug_halt`]), so a breakpoint does not reset the chip.

/// IWDG prescaler divider (IWDG_PR = 0: ÷4).
pub const PRESCALER: u32 = 4;
/// IWDG reload value (IWDG_RLR, 12 bits): the counter runs `RELOAD + 1` prescaled ticks.
pub const RELOAD: u32 = 15;
/// Slowest LSI the datasheet allows, Hz (DS12589, LSI oscillator characteristics).
pub const LSI_HZ_MIN: u32 = 29_500;
/// Fastest LSI the datasheet allows, Hz.
pub const LSI_HZ_MAX: u32 = 34_000;

/// Watchdog timeout for `prescaler`, `reload` and an LSI at `lsi_hz`, µs.
pub const fn timeout_us(prescaler: u32, reload: u32, lsi_hz: u32) -> u32 {
    ((prescaler as u64 * (reload as u64 + 1) * 1_000_000) / lsi_hz as u64) as u32
}

/// Shortest timeout (fastest LSI), µs.
pub const TIMEOUT_US_MIN: u32 = timeout_us(PRESCALER, RELOAD, LSI_HZ_MAX);
/// Longest timeout (slowest LSI), µs.
pub const TIMEOUT_US_MAX: u32 = timeout_us(PRESCALER, RELOAD, LSI_HZ_MIN);

#[cfg(target_arch = "arm")]
mod device {
    use super::RELOAD;
    use crate::bounded::{wait_until, TimedOut};
    use stm32g4::stm32g431::IWDG;

    /// IWDG_PR value for ÷4.
    const PR_DIV4: u16 = 0;
    /// IWDG_SR: PVU | RVU | WVU (an update still in progress).
    const SR_UPDATING: u16 = 0b111;
    const _: () = assert!(RELOAD < 4096, "RLR is 12 bits");
    /// Polls of IWDG_SR after the set-up. The update takes a few LSI cycles (≈ 0.2 ms);
    /// 200 000 polls are over 5 ms at 170 MHz.
    const SR_POLLS: u32 = 200_000;

    /// The started independent watchdog.
    pub struct Iwdg {
        iwdg: IWDG,
    }

    impl Iwdg {
        /// Starts the watchdog with the period of the module documentation (RM0440 Rev 4
        /// §42.3: start, unlock, prescaler, reload, wait for IWDG_SR = 0, refresh). Once
        /// started it cannot be stopped until reset. The result is `Err` when the register
        /// update did not finish: the watchdog then still runs, possibly at its reset period
        /// (÷4, 0xFFF: about 0.5 s), and must still be fed.
        pub fn start(iwdg: IWDG) -> (Self, Result<(), TimedOut>) {
            iwdg.kr().write(|w| w.key().start());
            iwdg.kr().write(|w| w.key().unlock());
            // SAFETY: PR is 3 bits, RLR 12 bits; both values are in range.
            iwdg.pr().write(|w| unsafe { w.bits(PR_DIV4) });
            iwdg.rlr().write(|w| unsafe { w.bits(RELOAD as u16) });
            let updated = wait_until(SR_POLLS, || iwdg.sr().read().bits() & SR_UPDATING == 0);
            iwdg.kr().write(|w| w.key().feed());
            (Self { iwdg }, updated.map(|_| ()))
        }

        /// Reloads the counter (IWDG_KR = 0xAAAA).
        #[inline(always)]
        pub fn feed(&self) {
            self.iwdg.kr().write(|w| w.key().feed());
        }
    }

    /// IWDG_PR value for ÷32.
    const PR_DIV32: u16 = 3;
    /// Largest reload.
    const RELOAD_MAX: u16 = 0xFFF;

    fn set_period(pr: u16, rlr: u16) -> Result<(), TimedOut> {
        // SAFETY: the IWDG's key, prescaler and reload registers are written only here and in
        // `Iwdg::start` / `Iwdg::feed`; a key write, PR and RLR writes are each atomic.
        let iwdg = unsafe { &*IWDG::ptr() };
        iwdg.kr().write(|w| w.key().unlock());
        // SAFETY: PR is 3 bits, RLR 12 bits; both values are in range.
        iwdg.pr().write(|w| unsafe { w.bits(pr) });
        iwdg.rlr().write(|w| unsafe { w.bits(rlr) });
        let updated = wait_until(SR_POLLS, || iwdg.sr().read().bits() & SR_UPDATING == 0);
        iwdg.kr().write(|w| w.key().feed());
        updated.map(|_| ())
    }

    /// Stretches the watchdog period to ÷32 × 4096 counts of LSI (3.9–4.4 s) for a flash
    /// erase, which stalls every fetch from flash, the current loop's included, for up to
    /// 40 ms (`crate::flash_store`). RM0440 Rev 4 §42.3.6: PR and RLR may be rewritten while
    /// the watchdog runs once unlocked; the new values apply when IWDG_SR shows the update
    /// done, which is waited for (bounded).
    pub fn stretch_for_flash() -> Result<(), TimedOut> {
        set_period(PR_DIV32, RELOAD_MAX)
    }

    /// Restores the period of the module documentation after [`stretch_for_flash`].
    pub fn restore_after_flash() -> Result<(), TimedOut> {
        set_period(PR_DIV4, RELOAD as u16)
    }
}

#[cfg(target_arch = "arm")]
pub use device::{restore_after_flash, stretch_for_flash, Iwdg};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::PWM_HZ;

    #[test]
    fn period_is_short_but_far_above_a_current_loop_period() {
        let period_us = 1_000_000 / PWM_HZ;
        let (min, max) = (TIMEOUT_US_MIN, TIMEOUT_US_MAX);
        println!("IWDG timeout {min}..{max} µs, current-loop period {period_us} µs");
        assert!(
            min >= 30 * period_us,
            "a few late interrupts must not reset the chip"
        );
        assert!(
            max <= 2_500,
            "a stalled current loop must be cut within 2.5 ms"
        );
        // The datasheet-free check of the formula: ÷4, reload 0 at 32 kHz is 125 µs (RM0440's
        // min/max timeout table).
        assert_eq!(timeout_us(4, 0, 32_000), 125);
        assert_eq!(timeout_us(4, 4095, 32_000), 512_000);
    }
}
