//! The hardware over-current trip's arithmetic: the configured trip level in amperes → the
//! three comparator thresholds as DAC codes. Pure, so it is tested on the host; the
//! peripherals are set up in `crate::comparator_trip` (ARM only).
//!
//! ## What the comparators watch
//!
//! Each phase's low-side shunt (3 mΩ) reaches its op-amp through the board's passive bias
//! network on the op-amp's non-inverting input, VINP0: PA1 (U), PA7 (V), PB0 (W). On the
//! STM32G431 those same pins are the comparators' non-inverting inputs with INPSEL = 0
//! (COMP1_INP = PA1, COMP2_INP = PA7, COMP4_INP = PB0; RM0440 Rev 4 §24, COMP, "COMP pins
//! and internal signals").
//! No comparator input reaches the op-amps' outputs for all three phases (only OPAMP3's,
//! PB1, is a comparator input), so the comparators see the signal *before* the PGA:
//!
//! - its slope is the board's shunt-to-ADC gain (−64/7, NuttX and FOC-Stim, see
//!   [`crate::scaling`]) divided by the PGA gain the firmware sets (×16, `OPAMPx_CSR`
//!   PGA_GAIN = 0b01011, non-inverting with VINM0 as bias input): the VINM0 side sits on the
//!   shunt's grounded end, so only VINP0 carries the current. That is
//!   [`COMPARATOR_VOLTS_PER_AMP`] = 64/7 · 3 mΩ / 16 = 1.714 mV/A, rising with current
//!   flowing *down* through the shunt to ground;
//! - its zero-current level depends on the bias network, which could not be checked against
//!   the schematic (MB1419) from here, so it is not assumed: the firmware measures it at
//!   boot with the ADC (PA1 = ADC1_IN2, PA7 = ADC2_IN4, PB0 = ADC1_IN15), power stage off,
//!   like the op-amp output offsets.
//!
//! ## Which direction trips
//!
//! A comparator fires when its input rises above the DAC threshold: a current of
//! [`hardware_trip_current`] amperes flowing from the phase down through the conducting low
//! side and its shunt to ground. In the firmware's sign convention (positive into the motor)
//! that is a phase current below −trip. This covers a shoot-through (bus → high side → low
//! side → shunt), a phase shorted to the bus, a phase-to-phase short (the return path is the
//! other phase's low side) and an over-current leaving the motor. Not covered, for lack of
//! comparators (the G431 has four; the other polarity needs three more): current flowing up
//! through a low side into the motor, and a phase shorted to ground, whose current bypasses
//! every shunt. The software trip (`current_max` on every sample, both signs) stays in place.
//!
//! ## Threshold
//!
//! The comparators are a backstop above the software trip, not a second copy of it: they see
//! the instantaneous current including PWM ripple and switching edges, and the DAC and
//! comparator add an offset. [`hardware_trip_current`] therefore puts the hardware trip at
//! [`HARDWARE_TRIP_RATIO`] × `current_max`, at least [`COMPARATOR_ALLOWANCE_V`] worth of
//! amperes above it, and never above the board's rating [`BOARD_PEAK_CURRENT_A`]. The DAC
//! code is then ratiometric to the ADC reading of the bias (both use VREF+ = VDDA):
//! `code = ⌊(bias_counts / 4095 + I_trip · k / VREF) · 4096⌋` (RM0440 Rev 4 §22, DAC, "DAC
//! output voltage": VREF+ · DOR / 4096), rounded down, so the trip is never above the asked level
//! (it is at most one code, [`amps_per_code`] ≈ 0.47 A, below).

use crate::scaling::{ADC_FULL_SCALE, ADC_REFERENCE_V, CURRENT_SENSE_GAIN, SHUNT_OHM};

/// Op-amp PGA gain the firmware sets (`OPAMPx_CSR` PGA_GAIN = 0b01011), V/V.
pub const PGA_GAIN: f32 = 16.0;

/// Comparator-input volts per ampere flowing down through the low-side shunt, V/A (positive:
/// the comparator input rises with it). 64/7 · 0.003 / 16 ≈ 1.714 mV/A.
pub const COMPARATOR_VOLTS_PER_AMP: f32 = -CURRENT_SENSE_GAIN * SHUNT_OHM / PGA_GAIN;

/// DAC codes per VREF+ (12-bit DAC: output = VREF+ · DOR / 4096).
pub const DAC_CODES_PER_REFERENCE: f32 = 4096.0;

/// Largest 12-bit DAC code.
pub const DAC_CODE_MAX: u16 = 4095;

/// The board's peak phase-current rating, A (UM2516: 40 A peak; NuttX `stm32_foc.c`
/// "Iout max = 40A peak"). The hardware trip never sits above it.
pub const BOARD_PEAK_CURRENT_A: f32 = 40.0;

/// Hardware trip / `current_max` ratio: room for the PWM ripple on top of a sampled current
/// at the software trip level.
pub const HARDWARE_TRIP_RATIO: f32 = 1.25;

/// Allowance for the comparator's input offset, the DAC's offset and the bias measurement
/// together, V at the comparator input. An estimate (a few mV each), not a datasheet or
/// measured figure; at 1.714 mV/A it is ≈ 5.8 A, which is why the hardware trip sits at
/// least that far above `current_max`: below that the comparator could fire in normal
/// running at small `current_max`.
pub const COMPARATOR_ALLOWANCE_V: f32 = 0.010;

/// Zero-current comparator-input levels accepted at boot, V. Outside this the bias network
/// or the pin is broken (or the threshold for [`BOARD_PEAK_CURRENT_A`] would not fit below
/// VREF+, see [`bias_plausible`]).
pub const BIAS_PLAUSIBLE_V: core::ops::RangeInclusive<f32> = 0.05..=3.1;

/// Amperes of trip current per DAC code step at the comparator input, A.
pub fn amps_per_code() -> f32 {
    ADC_REFERENCE_V / DAC_CODES_PER_REFERENCE / COMPARATOR_VOLTS_PER_AMP
}

/// The hardware trip level for a configured software trip `current_max` (A): the larger of
/// [`HARDWARE_TRIP_RATIO`] · `current_max` and `current_max` plus the
/// [`COMPARATOR_ALLOWANCE_V`] in amperes, capped at [`BOARD_PEAK_CURRENT_A`], A. A
/// non-finite or non-positive `current_max` (never accepted by Configure) gives the board
/// rating.
pub fn hardware_trip_current(current_max: f32) -> f32 {
    if !(current_max.is_finite() && current_max > 0.0) {
        return BOARD_PEAK_CURRENT_A;
    }
    let by_ratio = current_max * HARDWARE_TRIP_RATIO;
    let by_allowance = current_max + COMPARATOR_ALLOWANCE_V / COMPARATOR_VOLTS_PER_AMP;
    let trip = if by_ratio > by_allowance {
        by_ratio
    } else {
        by_allowance
    };
    if trip < BOARD_PEAK_CURRENT_A {
        trip
    } else {
        BOARD_PEAK_CURRENT_A
    }
}

/// An ADC reading (counts, averaged) as volts at the pin, V.
pub fn counts_to_volts(counts: f32) -> f32 {
    counts * ADC_REFERENCE_V / ADC_FULL_SCALE
}

/// The DAC code at which a comparator whose zero-current input reads `bias_counts` (ADC
/// counts, averaged) fires for `trip_a` amperes flowing down through its shunt, rounded down.
/// `None` when an input is not finite, `trip_a` is not positive, or the threshold falls
/// outside the DAC's range.
pub fn trip_dac_code(trip_a: f32, bias_counts: f32) -> Option<u16> {
    if !(trip_a.is_finite() && bias_counts.is_finite() && trip_a > 0.0) {
        return None;
    }
    let fraction =
        bias_counts / ADC_FULL_SCALE + trip_a * COMPARATOR_VOLTS_PER_AMP / ADC_REFERENCE_V;
    let code = fraction * DAC_CODES_PER_REFERENCE;
    if !(0.0..=DAC_CODE_MAX as f32).contains(&code) {
        return None;
    }
    Some(code as u16)
}

/// The current a DAC `code` trips at for a comparator whose zero-current input reads
/// `bias_counts` (the inverse of [`trip_dac_code`], for reporting), A; negative when the
/// code is below the bias (the comparator would fire at zero current).
pub fn trip_current_at(code: u16, bias_counts: f32) -> f32 {
    let fraction = code as f32 / DAC_CODES_PER_REFERENCE - bias_counts / ADC_FULL_SCALE;
    fraction * ADC_REFERENCE_V / COMPARATOR_VOLTS_PER_AMP
}

/// Whether a measured zero-current comparator input `bias_counts` (ADC counts) is usable:
/// inside [`BIAS_PLAUSIBLE_V`] and leaving room for a threshold at
/// [`BOARD_PEAK_CURRENT_A`] below the DAC's full scale.
pub fn bias_plausible(bias_counts: f32) -> bool {
    BIAS_PLAUSIBLE_V.contains(&counts_to_volts(bias_counts))
        && trip_dac_code(BOARD_PEAK_CURRENT_A, bias_counts).is_some()
}

/// The three comparators' DAC codes (U, V, W) for a configured `current_max` (A) and the
/// three measured zero-current inputs (ADC counts), and the hardware trip level they stand
/// for, A. `None` when a bias is not [`bias_plausible`].
pub fn trip_codes(current_max: f32, bias_counts: [f32; 3]) -> Option<([u16; 3], f32)> {
    let trip = hardware_trip_current(current_max);
    let mut codes = [0u16; 3];
    for (code, bias) in codes.iter_mut().zip(bias_counts) {
        if !bias_plausible(bias) {
            return None;
        }
        *code = trip_dac_code(trip, bias)?;
    }
    Some((codes, trip))
}

/// TIM1_SR.BIF: break (BRK) flag, RM0440 Rev 4 §28.6.5.
pub const SR_BIF: u32 = 1 << 7;
/// TIM1_SR.B2IF: break 2 (BRK2) flag, where the comparators are routed.
pub const SR_B2IF: u32 = 1 << 8;
/// TIM1_SR.SBIF: system break flag (LOCKUP, ECC, clock failure on BRK).
pub const SR_SBIF: u32 = 1 << 13;

/// One TIM1 break event as the current loop saw it, for the servo's log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BreakEvent {
    /// The TIM1_SR break bits that were set ([`SR_BIF`], [`SR_B2IF`], [`SR_SBIF`]).
    pub flags: u32,
    /// Which comparators' outputs were high when it was read: bit 0 U (COMP1), bit 1 V
    /// (COMP2), bit 2 W (COMP4). 0 when the over-current was already gone.
    pub phases: u8,
}

impl BreakEvent {
    /// Whether the comparators (BRK2) cut the bridge: the hardware over-current trip.
    pub fn over_current(&self) -> bool {
        self.flags & SR_B2IF != 0
    }

    /// Whether a system break source (core LOCKUP, flash ECC, clock failure) fired on BRK.
    pub fn system(&self) -> bool {
        self.flags & SR_SBIF != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 2.0 V at the comparator input, as counts.
    fn volts(v: f32) -> f32 {
        v / ADC_REFERENCE_V * ADC_FULL_SCALE
    }

    #[test]
    fn slope_is_the_board_gain_over_the_pga_gain() {
        println!(
            "comparator input {} mV/A, {} A per DAC code",
            COMPARATOR_VOLTS_PER_AMP * 1e3,
            amps_per_code()
        );
        assert!((COMPARATOR_VOLTS_PER_AMP - 0.001_714).abs() < 1e-6);
        assert!((amps_per_code() - 0.470).abs() < 0.001);
        // Through the PGA the slope is the ADC scale: 16 × 1.714 mV/A · 4095/3.3 V
        // = 1 / |AMPS_PER_COUNT|.
        let counts_per_amp = PGA_GAIN * COMPARATOR_VOLTS_PER_AMP * ADC_FULL_SCALE / ADC_REFERENCE_V;
        assert!((counts_per_amp * crate::scaling::AMPS_PER_COUNT.abs() - 1.0).abs() < 1e-4);
    }

    #[test]
    fn code_for_a_known_bias_and_current() {
        // 2.0 V bias, 24 A: 2.0 + 24 · 1.7143 mV = 2.04114 V → 2.04114 / 3.3 · 4096 = 2533.5.
        let code = trip_dac_code(24.0, volts(2.0));
        println!("24 A over a 2.0 V bias → code {code:?} (want 2533, rounded down)");
        assert_eq!(code, Some(2533));
        // A zero-current threshold sits on the bias itself (4096/4095 of it).
        assert_eq!(trip_dac_code(1e-6, 2048.0), Some(2048));
    }

    #[test]
    fn codes_round_down_and_invert() {
        for bias_v in [0.2_f32, 1.0, 1.65, 2.0, 2.9] {
            for trip in [3.0_f32, 7.5, 12.5, 25.0, 40.0] {
                let bias = volts(bias_v);
                let code = trip_dac_code(trip, bias).unwrap_or(0);
                let back = trip_current_at(code, bias);
                println!("bias {bias_v} V, {trip} A → code {code} → {back} A");
                assert!(
                    back <= trip + 1e-3,
                    "trips above the asked level: {back} > {trip}"
                );
                assert!(
                    back > trip - amps_per_code() - 1e-3,
                    "more than one code low: {back}"
                );
                let next = trip_current_at(code + 1, bias);
                assert!(
                    next > trip - 1e-3,
                    "the next code would still be below: {next}"
                );
            }
        }
    }

    #[test]
    fn thresholds_rise_with_current_and_bias() {
        let bias = volts(1.5);
        let mut last = 0;
        for k in 1..=40 {
            let code = trip_dac_code(k as f32, bias).unwrap_or(0);
            assert!(code >= last, "{k} A: {code} < {last}");
            last = code;
        }
        assert!(trip_dac_code(10.0, volts(1.6)) > trip_dac_code(10.0, volts(1.5)));
    }

    #[test]
    fn out_of_range_and_non_finite_inputs_are_refused() {
        assert_eq!(trip_dac_code(f32::NAN, 2000.0), None);
        assert_eq!(trip_dac_code(10.0, f32::INFINITY), None);
        assert_eq!(trip_dac_code(0.0, 2000.0), None);
        assert_eq!(trip_dac_code(-5.0, 2000.0), None);
        // 3.28 V bias + 40 A · 1.71 mV does not fit below 3.3 V.
        assert_eq!(trip_dac_code(40.0, volts(3.28)), None);
        assert!(!bias_plausible(volts(3.28)));
        assert!(!bias_plausible(volts(0.01)), "a shorted pin");
        assert!(!bias_plausible(f32::NAN));
        assert!(bias_plausible(volts(2.0)));
    }

    #[test]
    fn hardware_trip_sits_above_the_software_trip_and_below_the_rating() {
        let allowance_a = COMPARATOR_ALLOWANCE_V / COMPARATOR_VOLTS_PER_AMP;
        println!("allowance {allowance_a} A");
        assert!((allowance_a - 5.83).abs() < 0.01);
        // Small current_max: the allowance decides.
        assert!((hardware_trip_current(2.0) - (2.0 + allowance_a)).abs() < 1e-4);
        // Large current_max: the ratio decides.
        assert!((hardware_trip_current(28.0) - 35.0).abs() < 1e-4);
        // Capped at the rating.
        assert_eq!(hardware_trip_current(35.0), BOARD_PEAK_CURRENT_A);
        assert_eq!(hardware_trip_current(f32::NAN), BOARD_PEAK_CURRENT_A);
        assert_eq!(hardware_trip_current(-1.0), BOARD_PEAK_CURRENT_A);
        for i in 1..=30 {
            let current_max = i as f32;
            let trip = hardware_trip_current(current_max);
            assert!(trip > current_max, "{current_max} A → {trip} A");
            assert!(trip <= BOARD_PEAK_CURRENT_A);
        }
    }

    #[test]
    fn three_codes_follow_each_phase_bias() {
        let bias = [volts(1.9), volts(2.0), volts(2.1)];
        let (codes, trip) = trip_codes(10.0, bias).unwrap_or(([0; 3], 0.0));
        println!("current_max 10 A → hardware trip {trip} A, codes {codes:?}");
        assert!((trip - 15.83).abs() < 0.01);
        assert!(codes[0] < codes[1] && codes[1] < codes[2]);
        for (code, b) in codes.iter().zip(bias) {
            let at = trip_current_at(*code, b);
            assert!(at <= trip && at > trip - amps_per_code(), "{at}");
        }
        assert_eq!(trip_codes(10.0, [volts(2.0), volts(0.0), volts(2.0)]), None);
    }

    #[test]
    fn break_events_name_their_source() {
        let comparator = BreakEvent {
            flags: SR_B2IF,
            phases: 0b010,
        };
        assert!(comparator.over_current() && !comparator.system());
        let system = BreakEvent {
            flags: SR_BIF | SR_SBIF,
            phases: 0,
        };
        assert!(!system.over_current() && system.system());
    }
}
