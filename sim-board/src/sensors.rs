//! Sensor models: current-sense ADC and absolute encoder quantisation.

use core::f64::consts::TAU;

use crate::noise::NoiseSource;
use crate::rounding::{floor, roundf};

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

    /// The reading of true current `current`, A, drawing noise from `noise`.
    #[inline]
    pub fn sample(&self, current: f32, noise: &mut NoiseSource) -> f32 {
        let noisy = if self.noise_std > 0.0 {
            self.gain * current + self.offset + self.noise_std * noise.gaussian()
        } else {
            self.gain * current + self.offset
        };
        self.quantise(noisy)
    }

    /// `value`, A, rounded to the nearest code and clamped to the converter's codes.
    #[inline]
    pub fn quantise(&self, value: f32) -> f32 {
        let lsb = self.lsb();
        let half = (1i64 << (self.bits - 1)) as f32;
        let code = roundf(value / lsb);
        // A NaN input reads as the lowest code, like a railed converter.
        let code = if code >= half - 1.0 {
            half - 1.0
        } else if code > -half {
            code
        } else {
            -half
        };
        code * lsb
    }
}

/// An absolute single-turn encoder of `bits` bits per turn: the reading is the rotor angle
/// rounded down to a whole count, in `0..TAU`.
pub fn encoder_reading(rotor_angle: f64, bits: u8) -> f32 {
    let counts = (1u64 << bits) as f64;
    let turn_fraction = rotor_angle / TAU - floor(rotor_angle / TAU);
    let mut count = floor(turn_fraction * counts);
    if count.is_nan() || count >= counts {
        count = 0.0; // rounding of a fraction just below 1, or NaN
    }
    (count * (TAU / counts)) as f32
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
