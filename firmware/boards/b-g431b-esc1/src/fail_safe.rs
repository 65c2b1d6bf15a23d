//! The power stage's last line of defence when the software stops: what the fault handlers
//! call first, what a debugger halt does, and which chip faults cut TIM1 in hardware.
//!
//! - [`power_stage_off`]: masks interrupts and clears TIM1's main output enable (MOE). With
//!   OSSI = 1 and OISx = OISxN = 0 (see [`crate::pwm`]) every switch is then driven off after
//!   the dead time (RM0440 Rev 4 §28.3.16 and table 265, output control bits with break).
//!   Interrupts are masked first because otherwise the current-loop interrupt, still running
//!   under a panicking servo task, would set MOE again on its next period.
//! - [`freeze_on_debug_halt`]: DBGMCU_APB2FZR.DBG_TIM1_STOP stops TIM1 when the core halts;
//!   the reference manual states that the outputs are then disabled as if MOE were cleared
//!   (RM0440 Rev 4 §28.3 "Debug mode"); DBGMCU_APB1FZR1.DBG_IWDG_STOP freezes the watchdog.
//! - [`lock_faults_to_break`]: SYSCFG_CFGR2.CLL routes a core LOCKUP (a fault inside the
//!   HardFault handler, e.g. a stack overflow while stacking) and ECCL a flash double-ECC
//!   error to TIM1's system break input (RM0440 Rev 4 §10.2 SYSCFG_CFGR2, §28.3.16): MOE is
//!   cleared by hardware even when no code can run. The clock security system's failure
//!   event reaches the same input (RM0440 Rev 4 §7.2.10). [`crate::pwm`] enables the break.

use stm32g4::stm32g431::{DBGMCU, SYSCFG, TIM1};

/// TIM1_BDTR.MOE.
const BDTR_MOE: u32 = 1 << 15;

/// Masks interrupts, then turns every power switch off (clears TIM1 MOE). Safe to call from
/// any context, any number of times, even before TIM1 was configured (the bit is then
/// already clear).
#[inline(always)]
pub fn power_stage_off() {
    cortex_m::interrupt::disable();
    // SAFETY: a read-modify-write of TIM1_BDTR that clears only MOE; the caller is about to
    // stop (fault handler) or has interrupts masked, so nothing races with it.
    unsafe {
        (*TIM1::ptr())
            .bdtr()
            .modify(|r, w| w.bits(r.bits() & !BDTR_MOE));
    }
}

/// Whether TIM1's main output enable is set (the bridge may be switching).
pub fn power_stage_on() -> bool {
    // SAFETY: a read of TIM1_BDTR.
    unsafe { (*TIM1::ptr()).bdtr().read().bits() & BDTR_MOE != 0 }
}

/// Stops TIM1 (outputs disabled) and the watchdog while a debugger halts the core; keeps the
/// debug port alive in sleep (DBG_SLEEP) so the RTT log can be read while idle.
pub fn freeze_on_debug_halt(dbgmcu: &DBGMCU) {
    // SAFETY: DBGMCU_CR bit 0 = DBG_SLEEP.
    dbgmcu.cr().modify(|r, w| unsafe { w.bits(r.bits() | 1) });
    dbgmcu.apb2_fz().modify(|_, w| w.dbg_tim1_stop().set_bit());
    dbgmcu.apb1l_fz().modify(|_, w| w.dbg_iwdg_stop().set_bit());
}

/// Connects (and locks until reset) the core's LOCKUP output and flash double-ECC errors to
/// TIM1's system break. SYSCFG's clock must be on (done in [`crate::clocks::init`]).
pub fn lock_faults_to_break(syscfg: &SYSCFG) {
    syscfg
        .cfgr2()
        .modify(|_, w| w.cll().set_bit().eccl().set_bit());
}
