//! Integer kernel for int8 weights: `y = b + s_x·s_w[o]·Σ_i q_x[i]·q_w[i,o]`.
//!
//! The weights are int8 with one scale per output channel (as [`Precision::Int8`]); each input
//! row is quantised on the fly to int16 with its own scale (`s_x = max_i |x_i| / L`, codes in
//! `[−L, L]`), the products are summed exactly in int32 with `vpmaddwd` (AVX2: 16 multiply-adds
//! per instruction, the int8 weights sign-extended to int16 in registers), and each output is
//! rescaled once to f32. int16 activations keep the activation rounding far below the int8
//! weight rounding and avoid `vpmaddubsw`'s int16 saturation altogether; `L` is 32767, lowered
//! for layers wide enough that `2·pairs·L·127` could overflow int32.
//!
//! Weights are packed in **input pairs**: outputs are cut into panels of 16 (the last one 8 or
//! 16 wide, zero-padded) and, within a panel, input pair `k` stores
//! `[w(2k,c), w(2k+1,c)]` for every column `c` of the panel — exactly the operand layout of
//! `vpmaddwd` against a broadcast pair `(x_2k, x_2k+1)`. A single row streams the panel once in
//! memory order; a batch reuses each widened weight vector for 5 rows.
//!
//! Speed: `vpmaddwd` does 16 multiply-adds per instruction and needs no int8→f32 conversion
//! per weight, which is what limited the f32-compute int8 path on single rows (the primitive
//! bank). Its peak rate is the CPU's: on the AVX2 machine measured here (Zen-1-class, one
//! integer-multiply pipe) it equals the f32 FMA peak, so a compute-bound batch (the L-to-F MLP)
//! runs as fast as in f32, not faster; CPUs with two integer-multiply pipes or VNNI would gain.
//!
//! The portable fallback computes the same integers (integer sums are exact in any order) and
//! the same f32 quantisation and rescale operations, so both paths give bit-identical outputs.
//!
//! [`Precision::Int8`]: super::Precision::Int8

use super::isa::Isa;

/// Width of a column panel (outputs computed together), elements.
const PANEL: usize = 16;
/// Width of the narrow last panel, elements.
const NARROW: usize = 8;
/// Rows of a batch that share each loaded weight vector: 5 rows × 2 registers of accumulators,
/// plus 2 weight vectors, the broadcast codes and `vpmaddwd`'s separate result register, fit
/// the 16 AVX2 registers without spilling (6 rows spill).
const ROW_BLOCK: usize = 5;
/// How far ahead of the weights being read a single row prefetches, bytes.
const PREFETCH_BYTES: usize = 1024;

/// Largest activation code `L` for a layer with `pairs` input pairs: `2·pairs` products of at
/// most `L·127` each must sum without overflowing int32.
pub fn activation_limit(pairs: usize) -> i32 {
    let per_pair = 2 * 127 * pairs.max(1) as i64;
    (i32::MAX as i64 / per_pair).min(i16::MAX as i64) as i32
}

/// Preallocated room for the quantised activations of a batch: int16 codes packed two per
/// int32 (even input in the low half), plus one scale per row.
#[derive(Debug, Clone, Default)]
pub struct QuantScratch {
    codes: Vec<i32>,
    scales: Vec<f32>,
}

impl QuantScratch {
    /// Room for `rows` rows of up to `inputs` inputs (so that no call within that size
    /// allocates).
    pub fn new(rows: usize, inputs: usize) -> Self {
        Self {
            codes: vec![0; rows * inputs.div_ceil(2)],
            scales: vec![0.0; rows],
        }
    }

    /// Grows the buffers if `rows × pairs` does not fit (never when sized by [`Self::new`]).
    fn fit(&mut self, rows: usize, pairs: usize) {
        if self.codes.len() < rows * pairs {
            self.codes.resize(rows * pairs, 0);
        }
        if self.scales.len() < rows {
            self.scales.resize(rows, 0.0);
        }
    }
}

/// int8 weights packed in input pairs, with one scale per output channel.
#[derive(Debug, Clone)]
pub struct PairPacked {
    inputs: usize,
    outputs: usize,
    /// Outputs rounded up to a multiple of [`NARROW`].
    padded: usize,
    /// `ceil(inputs / 2)`.
    pairs: usize,
    /// `[padded/…panels × pairs × width × 2]`, zero in the padding.
    q: Vec<i8>,
    /// `[padded]`, zero past `outputs`.
    scale: Vec<f32>,
    /// Largest activation code, see [`activation_limit`].
    limit: i32,
}

impl PairPacked {
    /// Packs the codes `code(row, col)` (`row < inputs`, `col < outputs`) with the per-output
    /// scales `scale` (`[outputs]` or longer; entries past `outputs` are ignored).
    pub fn new(
        inputs: usize,
        outputs: usize,
        scale: &[f32],
        code: impl Fn(usize, usize) -> i8,
    ) -> Self {
        let padded = outputs.div_ceil(NARROW) * NARROW;
        let pairs = inputs.div_ceil(2);
        let mut q = vec![0i8; pairs * 2 * padded];
        for r in 0..inputs {
            for c in 0..outputs {
                q[pair_index(pairs, padded, r, c)] = code(r, c);
            }
        }
        let mut s = scale[..outputs].to_vec();
        s.resize(padded, 0.0);
        Self {
            inputs,
            outputs,
            padded,
            pairs,
            q,
            scale: s,
            limit: activation_limit(pairs),
        }
    }

    /// Weight `(row, col)` as stored (`scale[col]·q`).
    pub fn weight(&self, row: usize, col: usize) -> f32 {
        self.q[pair_index(self.pairs, self.padded, row, col)] as f32 * self.scale[col]
    }

    /// Scale of output channel `col`.
    pub fn scale(&self, col: usize) -> f32 {
        self.scale[col]
    }

    /// The largest activation code `L` this layer quantises its inputs to.
    pub fn activation_limit(&self) -> i32 {
        self.limit
    }

    /// Bytes of codes and scales one forward pass reads (including padding).
    pub fn bytes(&self) -> usize {
        self.q.len() + self.scale.len() * 4
    }

    /// `y[r] = bias + x[r]·W` for `batch` rows (`x: [batch × inputs]`, `y: [batch × outputs]`,
    /// `bias: [padded]`), activations quantised into `scratch`.
    pub fn forward(
        &self,
        isa: Isa,
        x: &[f32],
        batch: usize,
        bias: &[f32],
        y: &mut [f32],
        scratch: &mut QuantScratch,
    ) {
        let (n_in, pairs) = (self.inputs, self.pairs);
        scratch.fit(batch, pairs);
        let codes = &mut scratch.codes[..batch * pairs];
        let scales = &mut scratch.scales[..batch];
        let x = &x[..batch * n_in];
        let y = &mut y[..batch * self.outputs];
        // Row blocks outer: a block's codes and (for the L-to-F sizes) the whole weight matrix
        // stay in L1 while its panels pass; each block is quantised just before use.
        let mut row = 0;
        while row < batch {
            let rows = match batch - row {
                left if left >= ROW_BLOCK => ROW_BLOCK,
                left if left >= 2 => 2,
                _ => 1,
            };
            let block_codes = &mut codes[row * pairs..(row + rows) * pairs];
            for ((xr, dst), s) in x[row * n_in..(row + rows) * n_in]
                .chunks_exact(n_in)
                .zip(block_codes.chunks_exact_mut(pairs))
                .zip(scales[row..row + rows].iter_mut())
            {
                *s = quantise_row(isa, xr, self.limit, dst);
            }
            let (block_codes, sx) = (&block_codes[..], &scales[row..row + rows]);
            let out = &mut y[row * self.outputs..(row + rows) * self.outputs];
            match rows {
                ROW_BLOCK => self.row_block::<ROW_BLOCK>(isa, block_codes, sx, bias, out),
                2 => self.row_block::<2>(isa, block_codes, sx, bias, out),
                _ => self.row_block::<1>(isa, block_codes, sx, bias, out),
            }
            row += rows;
        }
    }

    /// `R` rows (quantised `codes`, scales `sx`) through every panel into `y` (`R` rows).
    #[inline(always)]
    fn row_block<const R: usize>(
        &self,
        isa: Isa,
        codes: &[i32],
        sx: &[f32],
        bias: &[f32],
        y: &mut [f32],
    ) {
        let pairs = self.pairs;
        let mut col = 0;
        while col < self.padded {
            let width = PANEL.min(self.padded - col);
            let panel = &self.q[col * 2 * pairs..(col + width) * 2 * pairs];
            let cols = Cols {
                stride: self.outputs,
                start: col,
                valid: width.min(self.outputs - col),
                bias: &bias[col..col + width],
                scale: &self.scale[col..col + width],
            };
            if width == PANEL {
                block::<R, 2, PANEL>(isa, pairs, panel, codes, &cols, sx, y);
            } else {
                block::<R, 1, NARROW>(isa, pairs, panel, codes, &cols, sx, y);
            }
            col += width;
        }
    }
}

/// Index of code `(row, col)` in the pair-packed storage.
fn pair_index(pairs: usize, padded: usize, row: usize, col: usize) -> usize {
    let start = col / PANEL * PANEL;
    let width = PANEL.min(padded - start);
    start * 2 * pairs + (row / 2) * width * 2 + (col - start) * 2 + row % 2
}

/// The output columns one panel covers.
struct Cols<'a> {
    /// Row stride of the output (the layer's output count).
    stride: usize,
    start: usize,
    valid: usize,
    bias: &'a [f32],
    scale: &'a [f32],
}

/// Quantises one row to int16 codes packed in pairs (`dst: [ceil(len/2)]`) and returns its
/// scale `max|x| / limit` (0 for an all-zero row, NaN if any value is not finite: the outputs
/// then become NaN, as the f32 kernel's would).
fn quantise_row(isa: Isa, x: &[f32], limit: i32, dst: &mut [i32]) -> f32 {
    let (max, finite) = match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::detect` returns Avx2Fma or Avx512 only when the CPU has AVX2.
        Isa::Avx2Fma | Isa::Avx512 => unsafe { avx2::max_abs(x) },
        _ => max_abs_portable(x),
    };
    if !finite {
        dst.fill(0);
        return f32::NAN;
    }
    if max == 0.0 {
        dst.fill(0);
        return 0.0;
    }
    let inv = limit as f32 / max;
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        Isa::Avx2Fma | Isa::Avx512 => unsafe { avx2::codes(x, inv, limit, dst) },
        _ => codes_portable(x, inv, limit, dst),
    }
    max / limit as f32
}

/// `(max |x_i|, every x_i finite)`.
fn max_abs_portable(x: &[f32]) -> (f32, bool) {
    let mut max = 0.0f32;
    let mut finite = true;
    for &v in x {
        finite &= v.is_finite();
        let a = v.abs();
        if a > max {
            max = a;
        }
    }
    (max, finite)
}

/// One code: `x·inv` rounded to nearest (ties to even, as `cvtps2dq`), clamped to `±limit`.
#[inline(always)]
fn code(v: f32, inv: f32, limit: i32) -> i32 {
    ((v * inv).round_ties_even() as i32).clamp(-limit, limit)
}

/// Packs two int16 codes into one int32 (even input in the low half).
#[inline(always)]
fn pack_pair(even: i32, odd: i32) -> i32 {
    ((even as u32 & 0xffff) | ((odd as u32) << 16)) as i32
}

/// The two int16 codes of a packed pair.
#[inline(always)]
fn unpack_pair(p: i32) -> (i32, i32) {
    (p as i16 as i32, (p >> 16) as i16 as i32)
}

/// Codes for `x[from..]` (from even), scalar; shared by both paths for the tail.
fn codes_tail(x: &[f32], from: usize, inv: f32, limit: i32, dst: &mut [i32]) {
    let mut k = from;
    while k < x.len() {
        let even = code(x[k], inv, limit);
        let odd = x.get(k + 1).map_or(0, |&v| code(v, inv, limit));
        dst[k / 2] = pack_pair(even, odd);
        k += 2;
    }
}

fn codes_portable(x: &[f32], inv: f32, limit: i32, dst: &mut [i32]) {
    codes_tail(x, 0, inv, limit, dst);
}

/// `R` rows × `W` columns: integer sums over every input pair, rescaled into `y` (rows
/// `cols.stride` apart).
#[inline(always)]
fn block<const R: usize, const H: usize, const W: usize>(
    isa: Isa,
    pairs: usize,
    panel: &[i8],
    codes: &[i32],
    cols: &Cols<'_>,
    scales: &[f32],
    y: &mut [f32],
) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as in `quantise_row`.
        Isa::Avx2Fma | Isa::Avx512 => unsafe {
            avx2::block::<R, H, W>(pairs, panel, codes, cols, scales, y)
        },
        _ => {
            let acc = block_portable::<R, W>(pairs, panel, codes);
            store(&acc, cols, scales, y);
        }
    }
}

fn block_portable<const R: usize, const W: usize>(
    pairs: usize,
    panel: &[i8],
    codes: &[i32],
) -> [[i32; W]; R] {
    let mut acc = [[0i32; W]; R];
    for (k, wp) in panel.chunks_exact(2 * W).enumerate().take(pairs) {
        for (r, a) in acc.iter_mut().enumerate() {
            let (x0, x1) = unpack_pair(codes[r * pairs + k]);
            for (c, a) in a.iter_mut().enumerate() {
                *a += wp[2 * c] as i32 * x0 + wp[2 * c + 1] as i32 * x1;
            }
        }
    }
    acc
}

/// Writes `bias + (s_x·s_w)·acc` for the panel's valid columns of each row (same f32 operations
/// for every instruction set).
#[inline(always)]
fn store<const W: usize>(acc: &[[i32; W]], cols: &Cols<'_>, scales: &[f32], y: &mut [f32]) {
    let n_out = cols.stride;
    for (r, (a, &sx)) in acc.iter().zip(scales).enumerate() {
        let out = &mut y[r * n_out + cols.start..r * n_out + cols.start + cols.valid];
        for (c, o) in out.iter_mut().enumerate() {
            *o = a[c] as f32 * (sx * cols.scale[c]) + cols.bias[c];
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! The AVX2 bodies of the quantisation and the integer block.
    use super::{codes_tail, store, Cols, PREFETCH_BYTES};
    use std::arch::x86_64::*;

    /// `(max |x_i|, every x_i finite)`: `x·0` is NaN exactly for the non-finite values.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn max_abs(x: &[f32]) -> (f32, bool) {
        let abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
        let zero = _mm256_setzero_ps();
        let mut max = zero;
        let mut probe = zero;
        let chunks = x.chunks_exact(8);
        let tail = chunks.remainder();
        for c in chunks {
            // SAFETY: `c` holds 8 f32.
            let v = unsafe { _mm256_loadu_ps(c.as_ptr()) };
            max = _mm256_max_ps(max, _mm256_and_ps(v, abs_mask));
            probe = _mm256_add_ps(probe, _mm256_mul_ps(v, zero));
        }
        let mut lanes = [0.0f32; 8];
        let mut probes = [0.0f32; 8];
        // SAFETY: both arrays hold 8 f32.
        unsafe {
            _mm256_storeu_ps(lanes.as_mut_ptr(), max);
            _mm256_storeu_ps(probes.as_mut_ptr(), probe);
        }
        let (tail_max, tail_finite) = super::max_abs_portable(tail);
        let mut m = tail_max;
        for v in lanes {
            if v > m {
                m = v;
            }
        }
        (m, tail_finite && probes.iter().all(|p| *p == 0.0))
    }

    /// Codes of `x` (see `super::code`), 16 values per step, the rest scalar.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn codes(x: &[f32], inv: f32, limit: i32, dst: &mut [i32]) {
        let scale = _mm256_set1_ps(inv);
        let hi = _mm256_set1_epi32(limit);
        let lo = _mm256_set1_epi32(-limit);
        let mut done = 0;
        for (c, d) in x.chunks_exact(16).zip(dst.chunks_exact_mut(8)) {
            // SAFETY: `c` holds 16 f32, `d` 8 i32.
            unsafe {
                let a = _mm256_cvtps_epi32(_mm256_mul_ps(_mm256_loadu_ps(c.as_ptr()), scale));
                let b =
                    _mm256_cvtps_epi32(_mm256_mul_ps(_mm256_loadu_ps(c.as_ptr().add(8)), scale));
                let a = _mm256_min_epi32(_mm256_max_epi32(a, lo), hi);
                let b = _mm256_min_epi32(_mm256_max_epi32(b, lo), hi);
                // packs works per 128-bit lane: [a0-3 b0-3 | a4-7 b4-7]; reorder the quarters.
                let p = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi32(a, b));
                _mm256_storeu_si256(d.as_mut_ptr().cast(), p);
            }
            done += 16;
        }
        codes_tail(x, done, inv, limit, dst);
    }

    /// `R` rows × `W = 8·H` columns: each input pair's weights are loaded and sign-extended
    /// once, then `vpmaddwd` against each row's broadcast code pair; the sums are rescaled
    /// with the same f32 operations as `super::store` (convert, multiply by `s_x·s_w`, add the
    /// bias), eight outputs at a time when the panel is full.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn block<const R: usize, const H: usize, const W: usize>(
        pairs: usize,
        panel: &[i8],
        codes: &[i32],
        cols: &Cols<'_>,
        scales: &[f32],
        y: &mut [f32],
    ) {
        let n_out = cols.stride;
        // The loop below reads `panel[k·2W .. (k+1)·2W]` and `codes[r·pairs + k]` for
        // `k < pairs`, `r < R` without bounds checks (they cost as much as the multiplies).
        assert!(panel.len() >= pairs * 2 * W && codes.len() >= R * pairs);
        let mut acc = [[_mm256_setzero_si256(); H]; R];
        let (base, xs) = (panel.as_ptr(), codes.as_ptr());
        for k in 0..pairs {
            let wp = base.wrapping_add(k * 2 * W);
            if R == 1 {
                // A single row is a stream from memory: ask for the lines ahead.
                _mm_prefetch::<_MM_HINT_T0>(wp.wrapping_add(PREFETCH_BYTES).cast());
            }
            // SAFETY: `k < pairs`, so the 2·W = 16·H bytes at `wp` are inside `panel`.
            let wv: [__m256i; H] = std::array::from_fn(|h| unsafe {
                _mm256_cvtepi8_epi16(_mm_loadu_si128(wp.add(16 * h).cast()))
            });
            for (r, a) in acc.iter_mut().enumerate() {
                // SAFETY: `r·pairs + k < R·pairs ≤ codes.len()`.
                let xv = _mm256_set1_epi32(unsafe { *xs.add(r * pairs + k) });
                for (a, w) in a.iter_mut().zip(wv) {
                    *a = _mm256_add_epi32(*a, _mm256_madd_epi16(w, xv));
                }
            }
        }
        if cols.valid == W {
            for (r, (a, &sx)) in acc.iter().zip(scales).enumerate() {
                let sxv = _mm256_set1_ps(sx);
                let out = &mut y[r * n_out + cols.start..r * n_out + cols.start + W];
                for (h, v) in a.iter().enumerate() {
                    // SAFETY: `out`, `cols.scale` and `cols.bias` hold W = 8·H values; chunk
                    // h is 8 of them.
                    unsafe {
                        let m = _mm256_mul_ps(sxv, _mm256_loadu_ps(cols.scale.as_ptr().add(8 * h)));
                        let b = _mm256_loadu_ps(cols.bias.as_ptr().add(8 * h));
                        let o = _mm256_add_ps(_mm256_mul_ps(_mm256_cvtepi32_ps(*v), m), b);
                        _mm256_storeu_ps(out.as_mut_ptr().add(8 * h), o);
                    }
                }
            }
            return;
        }
        let mut sums = [[0i32; W]; R];
        for (o, a) in sums.iter_mut().zip(acc) {
            for (h, v) in a.into_iter().enumerate() {
                // SAFETY: `o` holds W = 8·H i32; chunk h is 8 of them.
                unsafe { _mm256_storeu_si256(o.as_mut_ptr().add(8 * h).cast(), v) };
            }
        }
        store(&sums, cols, scales, y);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_pack_and_unpack() {
        for (e, o) in [(0, 0), (-1, 1), (32767, -32767), (-5, -7)] {
            assert_eq!(unpack_pair(pack_pair(e, o)), (e, o));
        }
        assert_eq!(activation_limit(100), 32767);
        let l = activation_limit(100_000);
        assert!(l < 32767 && 2 * 127 * 100_000 * l as i64 <= i32::MAX as i64);
    }

    #[test]
    fn quantisation_is_the_same_on_every_isa() {
        let x: Vec<f32> = (0..37)
            .map(|k| ((k * 37 % 23) as f32 - 11.0) * 0.173)
            .collect();
        let mut want = vec![0i32; 19];
        let s = quantise_row(Isa::Portable, &x, 32767, &mut want);
        let max = x.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert_eq!(s, max / 32767.0);
        if Isa::detect() != Isa::Portable {
            let mut got = vec![7i32; 19];
            assert_eq!(quantise_row(Isa::Avx2Fma, &x, 32767, &mut got), s);
            assert_eq!(got, want);
        }
        for (k, &v) in x.iter().enumerate() {
            let (e, o) = unpack_pair(want[k / 2]);
            let q = if k % 2 == 0 { e } else { o };
            assert!((q as f32 * s - v).abs() <= s * 0.5 * 1.0001, "input {k}");
        }
        let mut bad = x.clone();
        bad[30] = f32::INFINITY;
        for isa in [Isa::Portable, Isa::detect()] {
            assert!(quantise_row(isa, &bad, 32767, &mut want).is_nan());
            assert_eq!(quantise_row(isa, &[0.0; 5], 32767, &mut want[..3]), 0.0);
        }
    }
}
