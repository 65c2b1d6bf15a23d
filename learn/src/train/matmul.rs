//! Safe single-threaded matrix products on row-major `f32` slices (the `gemm` crate, which burn's
//! CPU backend also uses), for the hand-written gradients of [`super::bptt`].

/// A row-major `rows × cols` matrix, or the transpose of one (`t`: the data is stored as
/// `cols × rows` and read transposed).
#[derive(Clone, Copy)]
pub struct Mat<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    transposed: bool,
}

impl<'a> Mat<'a> {
    /// `data` as a row-major `rows × cols` matrix.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        assert!(
            data.len() >= rows * cols,
            "matrix {rows}×{cols} over {} values",
            data.len()
        );
        Self {
            data,
            rows,
            cols,
            transposed: false,
        }
    }

    /// The transpose of the row-major `stored_rows × stored_cols` matrix in `data`.
    pub fn t(data: &'a [f32], stored_rows: usize, stored_cols: usize) -> Self {
        Self {
            transposed: true,
            rows: stored_cols,
            cols: stored_rows,
            ..Self::new(data, stored_rows, stored_cols)
        }
    }

    /// (column stride, row stride) of the logical matrix, in elements.
    fn strides(&self) -> (isize, isize) {
        if self.transposed {
            // Logical (i, j) is stored at j·rows + i.
            (self.rows as isize, 1)
        } else {
            (1, self.cols as isize)
        }
    }
}

/// The longest inner dimension one `gemm` call is given. `gemm` cuts a longer one into blocks
/// sized from the CPU's L1 cache (at least 512), so every sum's order, and with it the last bits
/// of every trained weight, would depend on the machine: the upper LSTM's weight gradients sum
/// over all 6,336 steps of a quick batch, which an 8-way L1 (Zen 4) cuts into 13 blocks and a
/// 12-way one (Zen 5) into 7. Cut here into blocks of this size and added up in order, a product
/// no longer depends on the cache (`gemm` then never splits a block; its AVX-512 kernels are
/// off, so every x86 machine with AVX2 and FMA runs the same kernel).
pub const K_BLOCK: usize = 512;

/// `c = a · b` (`accumulate`: `c += a · b`), `c` row-major `a.rows × b.cols`; the inner
/// dimension is summed in blocks of [`K_BLOCK`], in order.
pub fn matmul(c: &mut [f32], a: Mat<'_>, b: Mat<'_>, accumulate: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k, "inner dimensions {k} and {}", b.rows);
    assert!(c.len() >= m * n, "product {m}×{n} into {} values", c.len());
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c[..m * n].fill(0.0);
        }
        return;
    }
    let (a_cs, a_rs) = a.strides();
    let (b_cs, b_rs) = b.strides();
    for k0 in (0..k).step_by(K_BLOCK) {
        let kb = K_BLOCK.min(k - k0);
        // SAFETY: the asserts above (and in `Mat::new`) keep every index the strides reach,
        // `(m − 1)·rs + (k − 1)·cs` and the like, inside the three slices; the block starts
        // `k0` columns into `a` and `k0` rows into `b` and reaches at most their column and
        // row `k − 1`; `c` is borrowed mutably, so it cannot alias `a` or `b`.
        unsafe {
            gemm::gemm(
                m,
                n,
                kb,
                c.as_mut_ptr(),
                1,
                n as isize,
                accumulate || k0 > 0,
                a.data.as_ptr().offset(k0 as isize * a_cs),
                a_cs,
                a_rs,
                b.data.as_ptr().offset(k0 as isize * b_rs),
                b_cs,
                b_rs,
                1.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
            }
        }
        c
    }

    fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
        let mut t = vec![0.0; v.len()];
        for i in 0..rows {
            for j in 0..cols {
                t[j * rows + i] = v[i * cols + j];
            }
        }
        t
    }

    #[test]
    fn products_of_plain_and_transposed_operands_match_the_definition() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|v| (v as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|v| (v as f32 * 0.11).cos()).collect();
        let want = naive(&a, &b, m, k, n);
        let (at, bt) = (transpose(&a, m, k), transpose(&b, k, n));
        for (x, y) in [
            (Mat::new(&a, m, k), Mat::new(&b, k, n)),
            (Mat::t(&at, k, m), Mat::new(&b, k, n)),
            (Mat::new(&a, m, k), Mat::t(&bt, n, k)),
            (Mat::t(&at, k, m), Mat::t(&bt, n, k)),
        ] {
            let mut c = vec![9.0; m * n];
            matmul(&mut c, x, y, false);
            for (g, w) in c.iter().zip(&want) {
                assert!((g - w).abs() < 1e-5, "{g} vs {w}");
            }
            matmul(&mut c, x, y, true);
            for (g, w) in c.iter().zip(&want) {
                assert!((g - 2.0 * w).abs() < 1e-5, "accumulated {g} vs {}", 2.0 * w);
            }
        }
    }

    /// Each block's sum, one fused multiply-add per step in order, added to the blocks before:
    /// nothing in it depends on the CPU's caches.
    fn blockwise(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut c = vec![0.0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                for k0 in (0..k).step_by(K_BLOCK) {
                    let mut acc = 0.0f32;
                    for p in k0..(k0 + K_BLOCK).min(k) {
                        acc = a[i * k + p].mul_add(b[p * n + j], acc);
                    }
                    c[i * n + j] = if k0 == 0 { acc } else { c[i * n + j] + acc };
                }
            }
        }
        c
    }

    #[test]
    fn a_long_inner_dimension_is_summed_in_fixed_blocks_on_every_machine() {
        // The upper LSTM's weight-gradient shape: a layer's inputs and hidden state by its four
        // gates, summed over far more steps than one block.
        let (m, k, n) = (53, 3 * K_BLOCK + 100, 128);
        let a: Vec<f32> = (0..m * k).map(|v| (v as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|v| (v as f32 * 0.11).cos()).collect();
        let want = blockwise(&a, &b, m, k, n);
        let at = transpose(&a, m, k);
        let mut c = vec![9.0; m * n];
        matmul(&mut c, Mat::t(&at, k, m), Mat::new(&b, k, n), false);
        let differ = c
            .iter()
            .zip(&want)
            .filter(|(g, w)| g.to_bits() != w.to_bits())
            .count();
        assert_eq!(differ, 0, "{differ} of {} sums differ in their bits", m * n);
    }
}
