//! Standard normal samples by Marsaglia and Tsang's ziggurat (128 layers), for the sensor
//! noise drawn several times per emulated PWM period.
//!
//! G. Marsaglia, W. W. Tsang, "The Ziggurat Method for Generating Random Variables",
//! J. Stat. Software 5(8), 2000, with J. A. Doornik's fix (2005): the layer index and the
//! sample's value come from disjoint bits of the random word. About 99 % of samples cost
//! one 32-bit draw, a table look-up, a compare and a multiply; the rest fall into a wedge
//! (one `expf`) or the tail beyond [`TAIL_START`] (Marsaglia's exponential method).
//!
//! The tables are computed at compile time (`const fn`, in f64) from the defining equations,
//! so they sit in flash on a Cortex-M target and cost nothing at run time.

use rand_core::Rng;

/// Number of layers (a power of two: the index is the low bits of a random word).
const LAYERS: usize = 128;
/// Where the tail starts: the base layer's right edge r (Marsaglia and Tsang, 128 layers).
pub const TAIL_START: f64 = 3.442_619_855_899;
/// Area of each layer, and of the base strip with its tail: v.
const LAYER_AREA: f64 = 9.912_563_035_262_17e-3;
/// Scale of the 25-bit signed value: |value| ≤ 2²⁴.
const VALUE_SCALE: f64 = 16_777_216.0;

/// The three ziggurat tables.
struct Tables {
    /// `k[i]`: a value whose magnitude is below this lies inside layer i's core rectangle
    /// (entirely under the density).
    k: [u32; LAYERS],
    /// `w[i]`: layer i's right edge x_i divided by [`VALUE_SCALE`] (for i = 0, the base
    /// strip's width q = v/f(r)).
    w: [f32; LAYERS],
    /// `f[i]`: the density exp(−x_i²/2) at layer i's right edge (f[0] = 1, the peak).
    f: [f32; LAYERS],
}

static TABLES: Tables = build_tables();

/// e^x for −40 ≤ x ≤ 0, in a `const fn`: x = −n·ln 2 + r with |r| ≤ ln2/2, a 20-term Taylor
/// series for e^r, then n halvings (relative error below 10⁻¹⁴, see the tests).
const fn exp_const(x: f64) -> f64 {
    const LN_2: f64 = core::f64::consts::LN_2;
    let n = (-x / LN_2 + 0.5) as i32; // round(−x / ln 2), x ≤ 0
    let r = x + n as f64 * LN_2;
    let mut term = 1.0;
    let mut sum = 1.0;
    let mut k = 1;
    while k <= 20 {
        term *= r / k as f64;
        sum += term;
        k += 1;
    }
    let mut i = 0;
    while i < n {
        sum *= 0.5;
        i += 1;
    }
    sum
}

/// ln y for 10⁻¹⁵ < y ≤ 1, in a `const fn`: Newton's iterations on e^z = y,
/// `z ← z − 1 + y·e^(−z)`, from z = 0 ≥ ln y (e^z is convex, so they descend monotonically
/// onto the root; error below 10⁻¹³, see the tests).
const fn ln_const(y: f64) -> f64 {
    let mut z = 0.0;
    let mut i = 0;
    while i < 80 {
        z = z - 1.0 + y / exp_const(z);
        i += 1;
    }
    z
}

/// √x for 0 < x ≤ 100, in a `const fn` (Newton's iterations from above).
const fn sqrt_const(x: f64) -> f64 {
    let mut s = if x > 1.0 { x } else { 1.0 };
    let mut i = 0;
    while i < 100 {
        s = 0.5 * (s + x / s);
        i += 1;
    }
    s
}

/// The tables from the layer recursion `x_(i−1) = √(−2·ln(v/x_i + f(x_i)))`, x_127 = r.
const fn build_tables() -> Tables {
    let mut k = [0u32; LAYERS];
    let mut w = [0f32; LAYERS];
    let mut f = [0f32; LAYERS];
    let mut dn = TAIL_START;
    let mut tn = dn;
    let density = exp_const(-0.5 * dn * dn);
    // The base strip is a rectangle of width q = v/f(r) (it stands for the tail's area too).
    let q = LAYER_AREA / density;
    k[0] = (dn / q * VALUE_SCALE) as u32;
    k[1] = 0;
    w[0] = (q / VALUE_SCALE) as f32;
    w[LAYERS - 1] = (dn / VALUE_SCALE) as f32;
    f[0] = 1.0;
    f[LAYERS - 1] = density as f32;
    let mut i = LAYERS - 2;
    while i >= 1 {
        dn = sqrt_const(-2.0 * ln_const(LAYER_AREA / dn + exp_const(-0.5 * dn * dn)));
        k[i + 1] = (dn / tn * VALUE_SCALE) as u32;
        tn = dn;
        f[i] = exp_const(-0.5 * dn * dn) as f32;
        w[i] = (dn / VALUE_SCALE) as f32;
        i -= 1;
    }
    Tables { k, w, f }
}

/// A uniform sample in the open interval `(0, 1)` from the top 24 bits of one word.
#[inline(always)]
fn open_uniform<R: Rng + ?Sized>(rng: &mut R) -> f32 {
    ((rng.next_u32() >> 8) as f32 + 0.5) * (1.0 / 16_777_216.0)
}

/// A standard normal sample drawn from `rng`.
#[inline(always)]
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f32 {
    let t = &TABLES;
    loop {
        let bits = rng.next_u32();
        let index = (bits as usize) & (LAYERS - 1);
        // The top 25 bits as a signed value in −2²⁴..2²⁴, disjoint from the index bits.
        let value = (bits as i32) >> 7;
        let x = value as f32 * t.w[index];
        if value.unsigned_abs() < t.k[index] {
            return x; // inside the layer's core rectangle: ~99 % of samples
        }
        if index == 0 {
            return tail(value < 0, rng);
        }
        // The wedge between the rectangle and the density curve.
        let y = t.f[index] + open_uniform(rng) * (t.f[index - 1] - t.f[index]);
        if y < libm::expf(-0.5 * x * x) {
            return x;
        }
    }
}

/// A sample from the normal tail beyond [`TAIL_START`] (Marsaglia 1964), signed.
#[cold]
fn tail<R: Rng + ?Sized>(negative: bool, rng: &mut R) -> f32 {
    let r = TAIL_START as f32;
    loop {
        let x = -libm::logf(open_uniform(rng)) / r;
        let y = -libm::logf(open_uniform(rng));
        if y + y >= x * x {
            return if negative { -(r + x) } else { r + x };
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    #[test]
    fn const_math_matches_std() {
        let mut worst: f64 = 0.0;
        for i in 0..=4000 {
            let x = -40.0 * f64::from(i) / 4000.0;
            worst = worst.max((exp_const(x) / x.exp() - 1.0).abs());
        }
        std::println!("exp_const worst relative error {worst:.2e} (bound 1e-14)");
        assert!(worst < 1e-14, "{worst}");
        let mut worst: f64 = 0.0;
        for i in 1..=4000 {
            let y = f64::from(i) / 4000.0;
            worst = worst.max((ln_const(y) - y.ln()).abs());
            let s = 50.0 * y;
            worst = worst.max((sqrt_const(s) / s.sqrt() - 1.0).abs());
        }
        std::println!("ln_const / sqrt_const worst error {worst:.2e} (bound 1e-13)");
        assert!(worst < 1e-13, "{worst}");
    }

    #[test]
    fn the_layers_have_equal_areas() {
        // Layer i ≥ 1 spans heights f[i]..f[i−1] and reaches out to x_i = w[i]·scale.
        let t = &TABLES;
        let mut worst: f64 = 0.0;
        for i in 1..LAYERS {
            let x = f64::from(t.w[i]) * VALUE_SCALE;
            let area = x * (f64::from(t.f[i - 1]) - f64::from(t.f[i]));
            worst = worst.max((area / LAYER_AREA - 1.0).abs());
        }
        std::println!("worst relative layer-area error {worst:.2e} (bound 1e-5)");
        assert!(worst < 1e-5, "{worst}");
        // The base strip: r·f(r) under the curve's rectangle plus the tail's area is v.
        let tail = 0.5
            * libm::erfc(TAIL_START / core::f64::consts::SQRT_2)
            * (2.0 * core::f64::consts::PI).sqrt();
        let strip = TAIL_START * f64::from(t.f[LAYERS - 1]);
        let error = (strip + tail) / LAYER_AREA - 1.0;
        assert!(error.abs() < 1e-5, "base strip {strip} + tail {tail}");
        assert_eq!(t.f[0], 1.0);
    }
}
