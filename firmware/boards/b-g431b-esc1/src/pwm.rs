//! TIM1: centre-aligned complementary PWM at 20 kHz with dead time, and the ADC trigger.
//!
//! - CH1/CH2/CH3 drive phases U/V/W high side, CH1N/CH2N/CH3N the low side, through the
//!   L6387ED drivers (both inputs active high: all polarities positive, NuttX `stm32_foc.c`).
//! - PWM mode 1: a phase's high side is on while CNT < CCR, so at the counter's top all low
//!   sides are on and the low-side shunts carry the phase currents.
//! - CH4 (no pin) in PWM mode 2 with CCR4 just below the top: its reference rises once per
//!   period, just before the top; TRGO2 = OC4REF starts the ADCs' injected sequences there.
//! - Idle state (MOE = 0, OSSI = 1, OISx = OISxN = 0): every switch off, driven, not floating.
//! - Brake: OC1..3 forced inactive with MOE = 1 → all low sides on (windings shorted).
//! - Break (BKE = 1, active high, RM0440 Rev 4 §28.3.16): only the system break sources are
//!   connected (the BKIN pin and the comparator inputs are off in TIMx_AF1, §28.6.27): a
//!   core LOCKUP, a flash double-ECC error ([`crate::fail_safe::lock_faults_to_break`]) and
//!   the clock security system's failure event clear MOE in hardware.
//! - Break 2 (BK2E = 1, BK2P = 1 active high, BK2F = [`BREAK2_FILTER`], §28.6.20 TIMx_BDTR):
//!   the hardware over-current trip. COMP1, COMP2 and COMP4 ([`crate::comparator_trip`]) are
//!   routed to it in TIMx_AF2 (§28.6.28: BK2CMP1E, BK2CMP2E, BK2CMP4E, polarity bits
//!   BK2CMPxP = 0, not inverted; the BKIN2 pin, BK2INE, off) by
//!   [`Tim1Pwm::route_comparators_to_break`] once their thresholds are set. An active BRK2
//!   forces every output to its inactive level and clears MOE in hardware (§28.3.16, "Using
//!   the break and break2 functions"); MOE cannot be set again while it stays active.
//!   [`Tim1Pwm::take_break`] reads and acknowledges the flags (SR.BIF, SR.B2IF, SR.SBIF,
//!   §28.6.5) every period, and the control core latches its over-current fault from it.

use crate::board::{
    dead_time_dtg, ADC_TRIGGER_LEAD_TICKS, BREAK2_FILTER, DEAD_TIME_NS, DUTY_MAX, SYSCLK_HZ,
    TIM1_ARR,
};
use crate::gpio::{self, Port, Pull};
use crate::over_current::{SR_B2IF, SR_BIF, SR_SBIF};
use firmware::hardware::PhasePwm;
use stm32g4::stm32g431::{RCC, TIM1};

const CR1_CEN: u32 = 1 << 0;
const CR1_UDIS: u32 = 1 << 1;
const CR1_CMS_CENTER1: u32 = 0b01 << 5;
const CR1_ARPE: u32 = 1 << 7;
const OCM_PWM1: u32 = 0b0110;
const OCM_PWM2: u32 = 0b0111;
const OCM_FORCE_INACTIVE: u32 = 0b0100;
const OCPE: u32 = 1 << 3;
const BDTR_OSSI: u32 = 1 << 10;
const BDTR_OSSR: u32 = 1 << 11;
const BDTR_BKE: u32 = 1 << 12;
const BDTR_BKP: u32 = 1 << 13;
const BDTR_MOE: u32 = 1 << 15;
const BDTR_BK2F_SHIFT: u32 = 20;
const BDTR_BK2E: u32 = 1 << 24;
const BDTR_BK2P: u32 = 1 << 25;
/// TIMx_AF1.BKINE (reset value 1): the BKIN pin feeds the break input.
const AF1_BKINE: u32 = 1 << 0;
/// TIMx_AF2.BK2INE (reset value 1): the BKIN2 pin feeds break input 2.
const AF2_BK2INE: u32 = 1 << 0;
/// TIMx_AF2.BK2CMP1E | BK2CMP2E | BK2CMP4E: COMP1, COMP2 and COMP4 feed break input 2.
const AF2_BK2CMP_U_V_W: u32 = (1 << 1) | (1 << 2) | (1 << 4);
/// TIMx_AF2.BK2CMP1P..BK2CMP4P (bits 10..13): comparator polarities (kept 0, not inverted).
const AF2_BK2CMP_POLARITIES: u32 = 0b1111 << 10;
const CR2_MMS2_OC4REF: u32 = 0b0111 << 20;
const EGR_UG: u32 = 1;

/// What the power stage is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StageState {
    Off,
    Brake,
    Drive,
}

/// The three-phase inverter on TIM1.
pub struct Tim1Pwm {
    tim: TIM1,
    state: StageState,
}

fn ccmr_mode(mode: u32) -> u32 {
    // One output channel's CCMR byte: OCxM[2:0] at bits 6:4 (OCxM[3] at bit 16/24 stays 0),
    // preload enable.
    (mode << 4) | OCPE
}

impl Tim1Pwm {
    /// Configures TIM1 and its pins (PA8/PA9/PA10 AF6, PC13 AF4, PA12 AF6, PB15 AF4) and starts
    /// the counter with the outputs idle (all switches off) and 50 % duties latched.
    pub fn new(tim: TIM1, rcc: &RCC) -> Self {
        rcc.apb2enr().modify(|_, w| w.tim1en().set_bit());
        let _ = rcc.apb2enr().read();
        let arr = TIM1_ARR as u32;
        // SAFETY (all `bits` writes below): values are built from RM0440 field layouts.
        unsafe {
            tim.cr1().write(|w| w.bits(CR1_CMS_CENTER1 | CR1_ARPE));
            tim.psc().write(|w| w.bits(0));
            tim.arr().write(|w| w.bits(arr));
            tim.rcr().write(|w| w.bits(0));
            tim.ccmr1_output()
                .write(|w| w.bits(ccmr_mode(OCM_PWM1) | (ccmr_mode(OCM_PWM1) << 8)));
            tim.ccmr2_output()
                .write(|w| w.bits(ccmr_mode(OCM_PWM1) | (ccmr_mode(OCM_PWM2) << 8)));
            for ch in 0..3 {
                tim.ccr(ch).write(|w| w.bits(arr / 2));
            }
            tim.ccr(3)
                .write(|w| w.bits(arr - ADC_TRIGGER_LEAD_TICKS as u32));
            // CC1E, CC1NE, CC2E, CC2NE, CC3E, CC3NE; all polarities active high.
            tim.ccer().write(|w| {
                w.bits((1 << 0) | (1 << 2) | (1 << 4) | (1 << 6) | (1 << 8) | (1 << 10))
            });
            let dtg = dead_time_dtg(DEAD_TIME_NS, SYSCLK_HZ) as u32;
            // Break sources: the system break only (BKIN pin off; comparators are off at
            // reset). BKP = 1 so that the disconnected sources (low) never trip it.
            tim.af1().modify(|r, w| w.bits(r.bits() & !AF1_BKINE));
            // Break 2: nothing connected yet (BKIN2 pin off, comparators routed later),
            // active high so that the unconnected inputs (low) never trip it.
            tim.af2().modify(|r, w| {
                w.bits(r.bits() & !(AF2_BK2INE | AF2_BK2CMP_U_V_W | AF2_BK2CMP_POLARITIES))
            });
            tim.bdtr().write(|w| {
                w.bits(
                    dtg | BDTR_OSSI
                        | BDTR_OSSR
                        | BDTR_BKE
                        | BDTR_BKP
                        | ((BREAK2_FILTER as u32) << BDTR_BK2F_SHIFT)
                        | BDTR_BK2E
                        | BDTR_BK2P,
                )
            });
            // Idle levels 0 (OISx = OISxN = 0); TRGO2 = OC4REF.
            tim.cr2().write(|w| w.bits(CR2_MMS2_OC4REF));
            tim.egr().write(|w| w.bits(EGR_UG));
            tim.cr1().modify(|r, w| w.bits(r.bits() | CR1_CEN));
        }
        gpio::alternate(Port::A, 8, 6, Pull::Down);
        gpio::alternate(Port::A, 9, 6, Pull::Down);
        gpio::alternate(Port::A, 10, 6, Pull::Down);
        gpio::alternate(Port::C, 13, 4, Pull::Down);
        gpio::alternate(Port::A, 12, 6, Pull::Down);
        gpio::alternate(Port::B, 15, 4, Pull::Down);
        Self {
            tim,
            state: StageState::Off,
        }
    }

    fn set_modes(&mut self, mode: u32) {
        // SAFETY: rewrites the three phase channels' mode fields, keeps CH4's trigger setup.
        unsafe {
            self.tim
                .ccmr1_output()
                .write(|w| w.bits(ccmr_mode(mode) | (ccmr_mode(mode) << 8)));
            self.tim
                .ccmr2_output()
                .write(|w| w.bits(ccmr_mode(mode) | (ccmr_mode(OCM_PWM2) << 8)));
        }
    }

    fn set_moe(&mut self, on: bool) {
        // SAFETY: toggles only MOE.
        self.tim.bdtr().modify(|r, w| unsafe {
            w.bits(if on {
                r.bits() | BDTR_MOE
            } else {
                r.bits() & !BDTR_MOE
            })
        });
    }

    /// Connects COMP1, COMP2 and COMP4 to break input 2 (TIMx_AF2), after clearing a stale
    /// break flag: from here on a comparator output going high clears MOE in hardware. Call
    /// once the comparators run with their thresholds set ([`crate::comparator_trip`]).
    pub fn route_comparators_to_break(&mut self) {
        // SAFETY: rc_w0 flags (writing 1 leaves a flag alone), then AF2's comparator enables.
        unsafe {
            self.tim
                .sr()
                .write(|w| w.bits(!(SR_BIF | SR_B2IF | SR_SBIF)));
            self.tim
                .af2()
                .modify(|r, w| w.bits(r.bits() | AF2_BK2CMP_U_V_W));
        }
    }

    /// TIM1's break flags that are set (SR.BIF, SR.B2IF with SR.SBIF), acknowledged: `Some`
    /// when a break cut the outputs since the last call. The flags cannot be cleared while
    /// their break input is still active (RM0440 §28.6.5), so a lasting over-current is
    /// reported again on every call.
    #[inline(always)]
    pub fn take_break(&mut self) -> Option<u32> {
        let flags = self.tim.sr().read().bits() & (SR_BIF | SR_B2IF | SR_SBIF);
        if flags & (SR_BIF | SR_B2IF) == 0 {
            return None;
        }
        // SAFETY: rc_w0 flags: zeros clear exactly the ones seen, ones leave the rest alone.
        self.tim.sr().write(|w| unsafe { w.bits(!flags) });
        Some(flags)
    }

    /// Whether TIM1's counter is counting down (second half of the period).
    pub fn counting_down(&self) -> bool {
        self.tim.cr1().read().bits() & (1 << 4) != 0
    }
}

/// A duty as a compare value. The current loop never asks for more than [`DUTY_MAX`] (it
/// limits its voltage vector to that and reports `voltage_limited`), so the clamp here only
/// catches float rounding and NaN.
#[inline(always)]
fn to_compare(d: f32) -> u32 {
    // Plain comparisons (f32::min/max are libcalls on thumbv7em); NaN → 0.5.
    let d = if d > DUTY_MAX {
        DUTY_MAX
    } else if d >= 0.0 {
        d
    } else if d < 0.0 {
        0.0
    } else {
        0.5
    };
    (d * TIM1_ARR as f32) as u32
}

impl PhasePwm for Tim1Pwm {
    const DUTY_MAX: f32 = DUTY_MAX;

    #[inline(always)]
    fn set_duties(&mut self, duties: [f32; 3]) {
        let c = [
            to_compare(duties[0]),
            to_compare(duties[1]),
            to_compare(duties[2]),
        ];
        // UDIS holds the preload transfer off so the three land in the same period.
        // SAFETY: CCR values are within 0..=ARR; UDIS is restored.
        unsafe {
            self.tim.cr1().modify(|r, w| w.bits(r.bits() | CR1_UDIS));
            self.tim.ccr(0).write(|w| w.bits(c[0]));
            self.tim.ccr(1).write(|w| w.bits(c[1]));
            self.tim.ccr(2).write(|w| w.bits(c[2]));
            self.tim.cr1().modify(|r, w| w.bits(r.bits() & !CR1_UDIS));
        }
    }

    fn enable(&mut self) {
        if self.state != StageState::Drive {
            self.set_modes(OCM_PWM1);
            self.set_moe(true);
            self.state = StageState::Drive;
        }
    }

    fn disable(&mut self) {
        if self.state != StageState::Off {
            self.set_moe(false);
            self.set_modes(OCM_PWM1);
            self.state = StageState::Off;
        }
    }

    fn brake(&mut self) {
        if self.state != StageState::Brake {
            self.set_modes(OCM_FORCE_INACTIVE);
            self.set_moe(true);
            self.state = StageState::Brake;
        }
    }

    fn is_enabled(&self) -> bool {
        self.state == StageState::Drive
    }

    #[inline(always)]
    fn take_hardware_trip(&mut self) -> bool {
        self.take_break().is_some()
    }
}
