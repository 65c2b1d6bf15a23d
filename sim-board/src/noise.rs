//! Seeded, allocation-free random numbers for sensor noise and fault timing.

use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro128PlusPlus;

/// One independent random stream (xoshiro128++, 32-bit, cheap on a Cortex-M4).
///
/// Each consumer (ADC noise, bus noise, fault draws) owns its own stream derived from the
/// simulation seed and a stream number, so adding draws to one never shifts another.
#[derive(Debug, Clone)]
pub struct NoiseSource {
    rng: Xoshiro128PlusPlus,
}

impl NoiseSource {
    /// The stream `stream` of seed `seed`.
    pub fn new(seed: u64, stream: u64) -> Self {
        // SplitMix64 inside `seed_from_u64` decorrelates neighbouring seeds and streams.
        let mixed = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        Self {
            rng: Xoshiro128PlusPlus::seed_from_u64(mixed),
        }
    }

    /// A uniform sample in `[0, 1)`.
    pub fn uniform(&mut self) -> f32 {
        // The top 24 bits fill an f32 mantissa exactly.
        (self.rng.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }

    /// A uniform sample in `[low, high)`.
    pub fn uniform_in(&mut self, low: f32, high: f32) -> f32 {
        low + (high - low) * self.uniform()
    }

    /// A uniform integer in `0..n` (`n` ≥ 1; 0 is treated as 1).
    pub fn below(&mut self, n: u32) -> u32 {
        // Lemire's multiply-shift: bias < n / 2³², negligible here.
        ((self.rng.next_u32() as u64 * n.max(1) as u64) >> 32) as u32
    }

    /// A standard normal sample ([`crate::ziggurat`]: mostly one 32-bit draw each).
    #[inline]
    pub fn gaussian(&mut self) -> f32 {
        crate::ziggurat::standard_normal(&mut self.rng)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    #[test]
    fn same_seed_same_stream_is_identical_and_streams_differ() {
        let mut a = NoiseSource::new(7, 1);
        let mut b = NoiseSource::new(7, 1);
        let mut c = NoiseSource::new(7, 2);
        let mut differ = 0;
        for _ in 0..100 {
            let (x, y, z) = (a.gaussian(), b.gaussian(), c.gaussian());
            assert_eq!(x.to_bits(), y.to_bits());
            if x != z {
                differ += 1;
            }
        }
        assert!(
            differ > 95,
            "streams 1 and 2 differ in {differ} of 100 samples"
        );
    }

    #[test]
    fn gaussian_has_unit_variance() {
        let mut n = NoiseSource::new(1, 0);
        let count = 20_000;
        let (mut sum, mut sum2) = (0.0f64, 0.0f64);
        for _ in 0..count {
            let x = n.gaussian() as f64;
            sum += x;
            sum2 += x * x;
        }
        let mean = sum / count as f64;
        let var = sum2 / count as f64 - mean * mean;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.04, "variance {var}");
    }

    #[test]
    fn gaussian_follows_the_normal_distribution() {
        // Kolmogorov–Smirnov distance to Φ on a fine grid, and the two-sided tail shares
        // at 1, 2, 3 and beyond the ziggurat's tail start (3.44), from 2·10⁶ samples.
        let mut n = NoiseSource::new(3, 1);
        let count = 2_000_000usize;
        let edges: [f64; 4] = [1.0, 2.0, 3.0, crate::ziggurat::TAIL_START];
        let mut beyond = [0usize; 4];
        const BINS: usize = 800; // 0.01 wide, -4..4
        let mut histogram = [0usize; BINS + 2];
        for _ in 0..count {
            let x = f64::from(n.gaussian());
            for (b, e) in beyond.iter_mut().zip(edges) {
                if x.abs() > e {
                    *b += 1;
                }
            }
            let bin = ((x + 4.0) * 100.0).floor();
            let bin = if bin < 0.0 {
                0
            } else {
                (bin as usize + 1).min(BINS + 1)
            };
            histogram[bin] += 1;
        }
        let phi = |x: f64| 0.5 * libm::erfc(-x / core::f64::consts::SQRT_2);
        let (mut cumulative, mut ks) = (0usize, 0.0f64);
        for (i, &h) in histogram.iter().enumerate().take(BINS + 1) {
            cumulative += h;
            let x = -4.0 + i as f64 * 0.01;
            ks = ks.max((cumulative as f64 / count as f64 - phi(x)).abs());
        }
        std::println!("gaussian KS distance {ks:.2e} (bound 1.5e-3)");
        assert!(ks < 1.5e-3, "KS distance {ks}");
        for (b, e) in beyond.iter().zip(edges) {
            let expected = 2.0 * (1.0 - phi(e));
            let share = *b as f64 / count as f64;
            let sigma = (expected * (1.0 - expected) / count as f64).sqrt();
            std::println!("P(|z| > {e:.2}) = {share:.5}, expected {expected:.5} ± {sigma:.5}");
            assert!((share - expected).abs() < 5.0 * sigma, "tail beyond {e}");
        }
    }
}
