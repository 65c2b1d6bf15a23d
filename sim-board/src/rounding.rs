//! Bit-exact stand-ins for libm's `floor` and `roundf` on the emulation's hot paths.
//!
//! Without SSE4.1 (the default x86-64 target) libm's `floor`/`roundf` are software
//! routines; these use one float-to-integer conversion instead and give the same bits as
//! libm for every input (NaN, infinities and values too large to have a fraction go to
//! libm itself). The unit tests compare them with libm.

/// 2⁵²: every f64 at or above it in magnitude is an integer.
const F64_INTEGRAL: f64 = 4_503_599_627_370_496.0;
/// 2²³: every f32 at or above it in magnitude is an integer.
const F32_INTEGRAL: f32 = 8_388_608.0;

/// The largest integer ≤ `x`, as f64; same bits as `libm::floor` (including −0.0).
#[inline(always)]
pub fn floor(x: f64) -> f64 {
    if x.abs() < F64_INTEGRAL {
        // Truncation towards zero is exact here; copysign keeps −0.0 for −1 < x ≤ −0.
        let t = (x as i64 as f64).copysign(x);
        if t > x {
            t - 1.0
        } else {
            t
        }
    } else {
        libm::floor(x)
    }
}

/// `x` rounded to the nearest integer, halves away from zero, as f32; same bits as
/// `libm::roundf`.
#[inline(always)]
pub fn roundf(x: f32) -> f32 {
    if x.abs() < F32_INTEGRAL {
        let t = (x as i32 as f32).copysign(x);
        // x − t is exact (the fraction of x).
        if (x - t).abs() >= 0.5 {
            t + 1.0f32.copysign(x)
        } else {
            t
        }
    } else {
        libm::roundf(x)
    }
}

/// 1.5·2²³: adding and subtracting it rounds an f32 of magnitude ≤ 2²² to an integer.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// `x` rounded to the nearest integer, ties to even, for |x| ≤ 2²² (callers clamp first),
/// branch-free: adding 1.5·2²³ leaves no fraction bits, and the round-to-nearest-even of that
/// addition is the rounding. Outside that range the result is wrong; NaN stays NaN.
#[inline(always)]
pub fn round_small(x: f32) -> f32 {
    (x + ROUND_MAGIC) - ROUND_MAGIC
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use rand_core::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro128PlusPlus;

    const SPECIAL_F64: [f64; 14] = [
        0.0,
        -0.0,
        0.5,
        -0.5,
        1.0,
        -1.0,
        -1e-300,
        F64_INTEGRAL - 0.5,
        -F64_INTEGRAL + 0.5,
        F64_INTEGRAL,
        1e300,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
    ];

    #[test]
    fn floor_matches_libm_bit_for_bit() {
        let mut rng = Xoshiro128PlusPlus::seed_from_u64(1);
        let random = (0..200_000).map(|_| {
            // Random bit patterns of every exponent, and small values with fractions.
            let bits = (u64::from(rng.next_u32()) << 32) | u64::from(rng.next_u32());
            if bits & 1 == 0 {
                f64::from_bits(bits)
            } else {
                (bits >> 11) as f64 / (1u64 << 40) as f64 - 4096.0
            }
        });
        for x in SPECIAL_F64.into_iter().chain(random) {
            let (fast, exact) = (floor(x), libm::floor(x));
            assert!(
                fast.to_bits() == exact.to_bits() || (fast.is_nan() && exact.is_nan()),
                "floor({x:e}) = {fast:e}, libm {exact:e}"
            );
        }
    }

    #[test]
    fn roundf_matches_libm_bit_for_bit() {
        let mut rng = Xoshiro128PlusPlus::seed_from_u64(2);
        let halves = (-40..40).map(|k| k as f32 * 0.5);
        let near_half = [0.499_999_97f32, -0.499_999_97, 0.500_000_06, -0.500_000_06];
        let random = (0..400_000).map(|_| {
            let bits = rng.next_u32();
            if bits & 1 == 0 {
                f32::from_bits(bits)
            } else {
                (bits >> 8) as f32 / 1024.0 - 8192.0
            }
        });
        let special = [0.0f32, -0.0, F32_INTEGRAL, -F32_INTEGRAL, 1e30, f32::NAN];
        for x in special
            .into_iter()
            .chain(halves)
            .chain(near_half)
            .chain(random)
        {
            let (fast, exact) = (roundf(x), libm::roundf(x));
            assert!(
                fast.to_bits() == exact.to_bits() || (fast.is_nan() && exact.is_nan()),
                "roundf({x:e}) = {fast:e}, libm {exact:e}"
            );
        }
    }

    #[test]
    fn round_small_rounds_to_nearest_even_within_its_range() {
        let mut rng = Xoshiro128PlusPlus::seed_from_u64(3);
        let limit = 4_194_304.0f32; // 2²²
        let random = (0..400_000).map(|_| {
            let bits = rng.next_u32();
            if bits & 1 == 0 {
                (bits >> 1) as f32 / 2_147_483_648.0 * 2.0 * limit - limit
            } else {
                (bits >> 8) as f32 / 1024.0 - 8192.0
            }
        });
        let special = [
            0.0f32,
            0.5,
            1.5,
            2.5,
            -0.5,
            -1.5,
            limit,
            -limit,
            limit - 0.5,
        ];
        for x in special.into_iter().chain(random) {
            let exact = x.round_ties_even();
            assert_eq!(round_small(x), exact, "round_small({x:e})");
        }
    }
}
