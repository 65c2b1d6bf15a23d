//! The integer int8 kernel ([`Precision::Int8Int16`]) against an f64 product with the original
//! f32 weights, within the bound both quantisations allow, and bit-identical on every
//! instruction set.
//!
//! Bound, per output `o` of a row `x` (`n` inputs): with the weights `w_io = s_o·k_io + d_io`
//! (`|d_io| ≤ s_o/2`, `s_o = max_i |w_io| / 127`) and the activations `x_i = s_x·q_i + e_i`
//! (`|e_i| ≤ s_x/2`, `s_x = max_i |x_i| / L`, `L` = [`activation_limit`]),
//! `|y_o − ŷ_o| ≤ (s_o/2)·Σ|x_i| + (s_x/2)·Σ|w_io| + n·s_x·s_o/4 + ε`, where
//! `ε = 2⁻²⁰·(Σ|x_i·w_io| + |b_o|)` covers the f32 scale, code and rescale roundings.

use learn::kernels::integer::activation_limit;
use learn::kernels::{Dense, Isa, Precision};
use learn::synthetic::RandomWeights;

/// f64 `b + x·W` with the original (unrounded) weights, and the bound above, per output.
fn reference_and_bound(
    x: &[f32],
    w: &[f32],
    bias: &[f32],
    d: &Dense,
    n_out: usize,
) -> (Vec<f64>, Vec<f64>) {
    let n_in = x.len();
    let max_x = x.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64));
    let s_x = max_x / activation_limit(n_in.div_ceil(2)) as f64;
    let sum_x: f64 = x.iter().map(|v| v.abs() as f64).sum();
    let (mut y, mut bound) = (vec![0.0; n_out], vec![0.0; n_out]);
    for o in 0..n_out {
        let s_o = d.int8_scale(o).expect("int8 layer") as f64;
        let mut exact = bias[o] as f64;
        let (mut sum_w, mut sum_xw) = (0.0f64, 0.0f64);
        for i in 0..n_in {
            let wio = w[i * n_out + o] as f64;
            exact += x[i] as f64 * wio;
            sum_w += wio.abs();
            sum_xw += (x[i] as f64 * wio).abs();
        }
        y[o] = exact;
        bound[o] = s_o / 2.0 * sum_x
            + s_x / 2.0 * sum_w
            + n_in as f64 * s_x * s_o / 4.0
            + (sum_xw + (bias[o] as f64).abs()) / (1u64 << 20) as f64;
    }
    (y, bound)
}

#[test]
fn integer_kernel_is_within_both_quantisations_of_a_float64_product() {
    let mut rw = RandomWeights::new(3);
    let mut worst_ratio = 0.0f64;
    let mut worst_rel = 0.0f64;
    // Full, narrow and padded last panels, odd input counts, and a layer wide enough
    // (1101 inputs) that the activation limit drops below 32767.
    for (n_in, n_out) in [
        (42, 200),
        (200, 200),
        (200, 21),
        (80, 80),
        (37, 70),
        (5, 3),
        (1101, 24),
    ] {
        let w = rw.uniform(n_in * n_out, (6.0 / (n_in + n_out) as f32).sqrt());
        let bias = rw.uniform(n_out, 0.1);
        let f32_layer = Dense::new(n_in, n_out, w.clone(), bias.clone()).expect("shapes");
        let int = f32_layer.with_precision(Precision::Int8Int16);
        assert_eq!(int.precision(), Precision::Int8Int16);
        for batch in [1usize, 2, 3, 6, 7, 13] {
            // Signed inputs (as a first layer sees), rows of growing magnitude (own scales).
            let mut x = rw.uniform(batch * n_in, 1.0);
            for (r, row) in x.chunks_exact_mut(n_in).enumerate() {
                row.iter_mut().for_each(|v| *v *= 1.0 + 3.0 * r as f32);
            }
            let mut outputs = Vec::new();
            for isa in [Isa::Portable, Isa::detect()] {
                let layer = int.clone().with_isa(isa);
                let mut y = vec![f32::NAN; batch * n_out + 1];
                layer.forward(&x, batch, &mut y);
                assert!(y[batch * n_out].is_nan(), "wrote past the outputs");
                for r in 0..batch {
                    let xr = &x[r * n_in..(r + 1) * n_in];
                    let (want, bound) = reference_and_bound(xr, &w, &bias, &layer, n_out);
                    let max_y = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    for o in 0..n_out {
                        let err = (y[r * n_out + o] as f64 - want[o]).abs();
                        worst_ratio = worst_ratio.max(err / bound[o]);
                        worst_rel = worst_rel.max(err / max_y);
                        assert!(
                            err <= bound[o],
                            "{n_in}x{n_out} {isa:?} batch {batch} row {r} out {o}: \
                             |Δy| {err:e} > bound {:e}",
                            bound[o]
                        );
                    }
                }
                outputs.push(y);
            }
            let (a, b) = (&outputs[0], &outputs[1]);
            assert!(
                a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits()),
                "{n_in}x{n_out} batch {batch}: portable and {:?} differ",
                Isa::detect()
            );
        }
    }
    println!(
        "int8×int16 kernel vs f64 with f32 weights: worst |Δy| / bound {worst_ratio:.3} \
         (bound 1); worst |Δy| / max |y| {worst_rel:.2e}"
    );
    assert!(worst_ratio <= 1.0);
}

#[test]
fn zero_and_non_finite_rows() {
    let mut rw = RandomWeights::new(4);
    let layer = rw.dense(9, 20).with_precision(Precision::Int8Int16);
    let bias = layer.bias().to_vec();
    let mut x = vec![0.0f32; 3 * 9];
    x[9 + 4] = f32::NAN;
    x[18..].iter_mut().for_each(|v| *v = 0.5);
    let mut y = vec![0.0f32; 3 * 20];
    layer.forward(&x, 3, &mut y);
    assert_eq!(&y[..20], &bias[..], "an all-zero row gives the bias");
    assert!(
        y[20..40].iter().all(|v| v.is_nan()),
        "a non-finite input row gives NaN outputs, not a finite guess"
    );
    assert!(y[40..].iter().all(|v| v.is_finite()));
    // Int8 and Int8Int16 hold the same weights: switching is lossless.
    let back = layer.clone().with_precision(Precision::Int8);
    assert_eq!(back.weight_rows(), layer.weight_rows());
}
