//! Sensor models: current-sense ADC and absolute encoder quantisation.

use core::f64::consts::TAU;

use crate::noise::NoiseSource;
use crate::rounding::{round_small, roundf};

/// A bipolar current-sense channel: gain error, offset, Gaussian noise, then an N-bit
/// converter over `±range` (readings saturate at the ends of the range).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentAdc {
    /// Gain (1.0 = exact).
    pub gain: f32,
    /// Offset, A.
    pub offset: f32,
    /// Noise standard deviation, A.
    pub noise_std: f32,
    /// Resolution, bits.
    pub bits: u8,
    /// Full scale, A.
    pub range: f32,
}

impl CurrentAdc {
    /// One quantisation step, A.
    #[inline]
    pub fn lsb(&self) -> f32 {
        2.0 * self.range / (1u32 << self.bits) as f32
    }

    /// This channel with its constants folded into converter codes, for sampling often.
    pub fn converter(&self) -> AdcConverter {
        let lsb = self.lsb();
        let per_code = 1.0 / lsb;
        let half = (1i64 << (self.bits - 1)) as f32;
        AdcConverter {
            codes_per_amp: self.gain * per_code,
            offset_codes: self.offset * per_code,
            noise_codes: self.noise_std * per_code,
            codes_per_reading_amp: per_code,
            lowest: -half,
            highest: half - 1.0,
            lsb,
            wide: self.bits > MAX_FAST_ROUND_BITS,
        }
    }

    /// The reading of true current `current`, A, drawing noise from `noise` (the same as
    /// [`AdcConverter::sample`] of [`CurrentAdc::converter`]).
    #[inline]
    pub fn sample(&self, current: f32, noise: &mut NoiseSource) -> f32 {
        self.converter().sample(current, noise)
    }

    /// `value`, A, rounded to the nearest code and clamped to the converter's codes.
    #[inline]
    pub fn quantise(&self, value: f32) -> f32 {
        self.converter().quantise(value)
    }
}

/// Widest converter whose codes [`round_small`] rounds (codes up to 2²² in magnitude).
const MAX_FAST_ROUND_BITS: u8 = 23;

/// A [`CurrentAdc`] with gain, offset, noise and range expressed in converter codes: one
/// sample is a multiply-add, a clamp and a branch-free rounding, with no division.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdcConverter {
    /// Codes per ampere of true current (gain / lsb).
    codes_per_amp: f32,
    /// The offset, codes.
    offset_codes: f32,
    /// The noise standard deviation, codes.
    noise_codes: f32,
    /// Codes per ampere of an already gained value (1 / lsb).
    codes_per_reading_amp: f32,
    /// Lowest and highest code.
    lowest: f32,
    highest: f32,
    /// One code, A.
    lsb: f32,
    /// More than [`MAX_FAST_ROUND_BITS`] bits: round with libm.
    wide: bool,
}

impl AdcConverter {
    /// The reading of true current `current`, A, drawing one Gaussian from `noise` unless
    /// the channel is noiseless: `(gain·current + offset + σ·n)` rounded to the nearest code
    /// (ties to even) and clamped to the converter's codes, A.
    #[inline]
    pub fn sample(&self, current: f32, noise: &mut NoiseSource) -> f32 {
        let mut codes = self.codes_per_amp * current + self.offset_codes;
        if self.noise_codes > 0.0 {
            codes += self.noise_codes * noise.gaussian();
        }
        self.reading(codes)
    }

    /// `value`, A, rounded to the nearest code and clamped to the converter's codes.
    #[inline]
    pub fn quantise(&self, value: f32) -> f32 {
        self.reading(value * self.codes_per_reading_amp)
    }

    /// The reading, A, of a converter input of `codes` (fractional) codes. The clamp comes
    /// first (the bounds are whole codes, so clamping then rounding is rounding then
    /// clamping); a NaN input reads as the lowest code, like a railed converter.
    #[inline(always)]
    fn reading(&self, codes: f32) -> f32 {
        let clamped = codes.max(self.lowest).min(self.highest);
        let code = if self.wide {
            roundf(clamped)
        } else {
            round_small(clamped)
        };
        code * self.lsb
    }
}

/// An absolute single-turn encoder's quantiser with its constants folded: the reading is the
/// rotor angle rounded down to a whole count, in `0..TAU`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderCounts {
    /// Counts per radian.
    counts_per_rad: f64,
    /// Radians per count.
    rad_per_count: f64,
    /// Counts per turn − 1 (a power of two minus one: the count within the turn is the
    /// unwrapped count's low bits).
    mask: i64,
}

impl EncoderCounts {
    /// The quantiser of a `bits`-bit encoder (1..=24 bits per turn).
    pub fn new(bits: u8) -> Self {
        let counts = (1u64 << bits) as f64;
        Self {
            counts_per_rad: counts / TAU,
            rad_per_count: TAU / counts,
            mask: (1i64 << bits) - 1,
        }
    }

    /// The reading of unwrapped rotor angle `rotor_angle`, rad: rounded down to a whole
    /// count, within one turn, rad (a non-finite angle reads 0).
    #[inline]
    pub fn reading(&self, rotor_angle: f64) -> f32 {
        let x = rotor_angle * self.counts_per_rad;
        if !x.is_finite() {
            return 0.0;
        }
        // Round down: truncation, one less where it rounded a negative value up.
        let truncated = x as i64;
        let count = truncated - i64::from((truncated as f64) > x);
        ((count & self.mask) as f64 * self.rad_per_count) as f32
    }
}

/// An absolute single-turn encoder of `bits` bits per turn: the reading is the rotor angle
/// rounded down to a whole count, in `0..TAU` (see [`EncoderCounts`]).
pub fn encoder_reading(rotor_angle: f64, bits: u8) -> f32 {
    EncoderCounts::new(bits).reading(rotor_angle)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantisation_rounds_and_saturates() {
        let adc = CurrentAdc {
            gain: 1.0,
            offset: 0.0,
            noise_std: 0.0,
            bits: 12,
            range: 25.0,
        };
        let lsb = adc.lsb();
        assert!((lsb - 50.0 / 4096.0).abs() < 1e-9);
        assert_eq!(adc.quantise(0.4 * lsb), 0.0);
        assert_eq!(adc.quantise(0.6 * lsb), lsb);
        assert_eq!(adc.quantise(100.0), 2047.0 * lsb);
        assert_eq!(adc.quantise(-100.0), -25.0);
    }

    #[test]
    fn encoder_wraps_into_one_turn() {
        let lsb = TAU / 16384.0;
        assert_eq!(encoder_reading(0.0, 14), 0.0);
        assert_eq!(encoder_reading(TAU, 14), 0.0);
        assert!((encoder_reading(-0.5 * lsb, 14) as f64 - (TAU - lsb)).abs() < 1e-6);
        assert!((encoder_reading(3.0 * TAU + 2.5 * lsb, 14) as f64 - 2.0 * lsb).abs() < 1e-6);
    }
}
