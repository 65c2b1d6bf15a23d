//! The hardware over-current trip: COMP1/COMP2/COMP4 against three internal DAC channels,
//! their outputs routed to TIM1's break input 2 (see [`crate::pwm`]), so that an over-current
//! clears MOE in hardware within the break filter's delay, without any code running. The
//! arithmetic (which current, which DAC code) is [`crate::over_current`].
//!
//! | phase | comparator | + input (INPSEL = 0) | − input (INMSEL) | threshold DAC |
//! |---|---|---|---|---|
//! | U | COMP1 | PA1 (OPAMP1 VINP0) | 100: DAC3_CH1 | DAC3 channel 1 |
//! | V | COMP2 | PA7 (OPAMP2 VINP0) | 100: DAC3_CH2 | DAC3 channel 2 |
//! | W | COMP4 | PB0 (OPAMP3 VINP0) | 101: DAC1_CH1 | DAC1 channel 1 |
//!
//! Register choices, RM0440 Rev 4:
//! - COMPx_CSR (§24.6, COMP registers): INPSEL / INMSEL as in the table (§24.3, "COMP pins and
//!   internal signals": the INMSEL code of a DAC channel depends on the comparator, which is
//!   why V and W use different codes for "a DAC3 / DAC1 channel"); POL = 0 (output high while
//!   the plus input is above the minus input); HYST = 0 (the break latches MOE anyway; the
//!   break filter rejects glitches); BLANKSEL = 0 (no blanking); then EN, and LOCK so that no
//!   later code can turn a comparator off or re-route it until the next reset. The
//!   comparators share the SYSCFG clock (enabled in [`crate::clocks::init`]).
//! - DAC_MCR (§22.7, DAC registers): MODEx = 011, "normal mode, connected to on-chip
//!   peripherals, buffer disabled" (DAC3 is internal only; DAC1 channel 1's pin PA4 stays
//!   free); HFSEL = 10, required for an AHB clock above 160 MHz. DAC_CR.ENx, then wait for
//!   DAC_SR.DACxRDY (bounded). No trigger: a DHR12Rx write reaches the output one AHB clock
//!   later.
//! - TIM1: see [`crate::pwm`] (BRK2 enabled, active high, filtered; TIMx_AF2 BK2CMP1E,
//!   BK2CMP2E, BK2CMP4E routed once the thresholds are in place).

use crate::bounded::wait_until;
use crate::over_current::{self, BOARD_PEAK_CURRENT_A, DAC_CODE_MAX};
use stm32g4::stm32g431::{COMP, DAC1, DAC3, RCC};

/// COMPx_CSR.EN.
const CSR_EN: u32 = 1 << 0;
/// COMPx_CSR.INMSEL = 100: DAC3_CH1 for COMP1/COMP3, DAC3_CH2 for COMP2/COMP4.
const INMSEL_DAC3: u32 = 0b100 << 4;
/// COMPx_CSR.INMSEL = 101: DAC1_CH1 for COMP1/COMP3/COMP4, DAC1_CH2 for COMP2.
const INMSEL_DAC1: u32 = 0b101 << 4;
/// COMPx_CSR.VALUE: the comparator's output level.
const CSR_VALUE: u32 = 1 << 30;
/// COMPx_CSR.LOCK: the register is read-only until reset.
const CSR_LOCK: u32 = 1 << 31;
/// COMP1, COMP2, COMP4 as indices of the COMP register array, with their INMSEL code.
const COMPARATORS: [(usize, u32); 3] = [(0, INMSEL_DAC3), (1, INMSEL_DAC3), (3, INMSEL_DAC1)];

/// DAC_MCR.MODEx = 011 (channel 1 at bit 0, channel 2 at bit 16).
const MCR_MODE_INTERNAL: u32 = 0b011;
/// DAC_MCR.HFSEL = 10: AHB clock above 160 MHz.
const MCR_HFSEL_ABOVE_160MHZ: u32 = 0b10 << 14;
/// DAC_CR.EN1 / EN2.
const CR_EN1: u32 = 1 << 0;
const CR_EN2: u32 = 1 << 16;
/// DAC_SR.DAC1RDY / DAC2RDY.
const SR_RDY1: u32 = 1 << 11;
const SR_RDY2: u32 = 1 << 27;
/// Polls of DACxRDY: the DAC wakes up within microseconds (DS12589 tWAKEUP); 20 000 polls
/// are over 0.4 ms at 170 MHz.
const DAC_POLLS: u32 = 20_000;
/// Comparator start-up allowance after EN, CPU cycles (20 µs at 170 MHz; the datasheet's
/// start-up time is a few µs).
const COMP_START_CYCLES: u32 = 170 * 20;

/// Why the hardware trip is not armed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub enum TripError {
    /// A DAC channel did not report ready (DAC number, 1 or 3).
    DacTimeout(u8),
    /// A phase's zero-current comparator input is outside
    /// [`over_current::BIAS_PLAUSIBLE_V`] (phase index 0..=2).
    BiasImplausible(u8),
    /// The comparator inputs could not be measured at boot (current sense down).
    NoBias,
}

/// The three comparators and their threshold DACs.
pub struct ComparatorTrip {
    dac1: DAC1,
    dac3: DAC3,
    comp: COMP,
    bias: [f32; 3],
    codes: [u16; 3],
    trip_a: f32,
}

impl ComparatorTrip {
    /// Powers the DACs and comparators with the threshold for [`BOARD_PEAK_CURRENT_A`] over
    /// the measured zero-current inputs `bias` (ADC counts of PA1, PA7, PB0; `None` when
    /// they could not be measured). The comparators are enabled and locked even when this
    /// fails: their DACs then sit at full scale, so they never fire, and the error says why
    /// (the caller keeps the power stage off). Route them to TIM1 with
    /// `Tim1Pwm::route_comparators_to_break` only on `Ok`.
    pub fn new(
        dac1: DAC1,
        dac3: DAC3,
        comp: COMP,
        rcc: &RCC,
        bias: Option<[f32; 3]>,
    ) -> (Self, Result<(), TripError>) {
        rcc.ahb2enr()
            .modify(|_, w| w.dac1en().set_bit().dac3en().set_bit());
        let _ = rcc.ahb2enr().read();
        let mut status = Ok(());
        let (bias, codes, trip_a) = match bias {
            None => {
                status = Err(TripError::NoBias);
                ([0.0; 3], [DAC_CODE_MAX; 3], f32::INFINITY)
            }
            Some(b) => match b.iter().position(|x| !over_current::bias_plausible(*x)) {
                Some(k) => {
                    status = Err(TripError::BiasImplausible(k as u8));
                    (b, [DAC_CODE_MAX; 3], f32::INFINITY)
                }
                None => match over_current::trip_codes(BOARD_PEAK_CURRENT_A, b) {
                    Some((codes, trip)) => (b, codes, trip),
                    None => {
                        status = Err(TripError::BiasImplausible(0));
                        (b, [DAC_CODE_MAX; 3], f32::INFINITY)
                    }
                },
            },
        };
        // SAFETY (all `bits` writes): field values from RM0440's DAC and COMP register maps,
        // as documented at the top of this module; MCR is written with the channels off.
        unsafe {
            dac3.cr().write(|w| w.bits(0));
            dac1.cr().write(|w| w.bits(0));
            dac3.mcr().write(|w| {
                w.bits(MCR_HFSEL_ABOVE_160MHZ | MCR_MODE_INTERNAL | (MCR_MODE_INTERNAL << 16))
            });
            dac1.mcr()
                .write(|w| w.bits(MCR_HFSEL_ABOVE_160MHZ | MCR_MODE_INTERNAL));
            dac3.dhr12r1().write(|w| w.bits(codes[0] as u32));
            dac3.dhr12r2().write(|w| w.bits(codes[1] as u32));
            dac1.dhr12r1().write(|w| w.bits(codes[2] as u32));
            dac3.cr().write(|w| w.bits(CR_EN1 | CR_EN2));
            dac1.cr().write(|w| w.bits(CR_EN1));
        }
        let ready3 = wait_until(DAC_POLLS, || {
            dac3.sr().read().bits() & (SR_RDY1 | SR_RDY2) == SR_RDY1 | SR_RDY2
        });
        let ready1 = wait_until(DAC_POLLS, || dac1.sr().read().bits() & SR_RDY1 != 0);
        if status.is_ok() {
            if ready3.is_err() {
                status = Err(TripError::DacTimeout(3));
            } else if ready1.is_err() {
                status = Err(TripError::DacTimeout(1));
            }
        }
        for (index, inmsel) in COMPARATORS {
            // SAFETY: INPSEL = 0, POL = 0, HYST = 0, BLANKSEL = 0 with the INMSEL above;
            // enabled in a second write as RM0440 asks (configure, then enable), then locked.
            unsafe {
                comp.ccsr(index).write(|w| w.bits(inmsel));
                comp.ccsr(index).write(|w| w.bits(inmsel | CSR_EN));
            }
        }
        cortex_m::asm::delay(COMP_START_CYCLES);
        for (index, inmsel) in COMPARATORS {
            // SAFETY: sets LOCK on the configuration just written.
            unsafe {
                comp.ccsr(index)
                    .write(|w| w.bits(inmsel | CSR_EN | CSR_LOCK));
            }
        }
        (
            Self {
                dac1,
                dac3,
                comp,
                bias,
                codes,
                trip_a,
            },
            status,
        )
    }

    /// Moves the thresholds to the hardware trip level for a configured software trip
    /// `current_max` (A, [`over_current::hardware_trip_current`]). Does nothing when the
    /// biases were not usable at boot (the thresholds stay at full scale and the stage is
    /// kept off by the failed start-up check).
    #[inline(never)]
    pub fn set_current_max(&mut self, current_max: f32) {
        if !self.trip_a.is_finite() {
            return;
        }
        if let Some((codes, trip)) = over_current::trip_codes(current_max, self.bias) {
            self.codes = codes;
            self.trip_a = trip;
            // SAFETY: 12-bit codes into the right-aligned data holding registers.
            unsafe {
                self.dac3.dhr12r1().write(|w| w.bits(codes[0] as u32));
                self.dac3.dhr12r2().write(|w| w.bits(codes[1] as u32));
                self.dac1.dhr12r1().write(|w| w.bits(codes[2] as u32));
            }
        }
    }

    /// The hardware trip level in force, A (infinite when the trip is not armed).
    pub fn trip_current(&self) -> f32 {
        self.trip_a
    }

    /// The DAC codes in force (U, V, W).
    pub fn codes(&self) -> [u16; 3] {
        self.codes
    }

    /// The measured zero-current comparator inputs (U, V, W), ADC counts.
    pub fn bias(&self) -> [f32; 3] {
        self.bias
    }

    /// The comparators' outputs now: bit 0 U (COMP1), bit 1 V (COMP2), bit 2 W (COMP4).
    #[inline(always)]
    pub fn outputs(&self) -> u8 {
        let mut bits = 0;
        for (k, (index, _)) in COMPARATORS.iter().enumerate() {
            if self.comp.ccsr(*index).read().bits() & CSR_VALUE != 0 {
                bits |= 1 << k;
            }
        }
        bits
    }
}
