//! Dense (fully connected) layer kernels: `y = x·W + b` for one row or a batch of rows.
//!
//! The logical weights are `[inputs × outputs]` (burn's `Linear` layout). They are stored
//! **panel-packed** for the SIMD kernel: the outputs are cut into column panels of 16 (the last
//! one 8 or 16 wide, zero-padded), and each panel is stored contiguously as `inputs` rows of its
//! width. One panel is then a single sequential stream whose 16 outputs stay in registers for
//! the whole dot product: a single row streams every weight exactly once, in memory order (the
//! memory-bound primitive bank), and a batch reuses each loaded weight vector for 6 rows held in
//! 12 accumulators (the compute-bound L-to-F batch, a register-blocked matrix-matrix product).
//!
//! Weights can be stored as f32 (default), bf16, or int8 with one scale per output channel,
//! computed in f32: one generic kernel serves these precisions and every instruction set: it is
//! stamped out inside `#[target_feature]` functions for AVX2+FMA and AVX-512 (chosen at run time,
//! see [`Isa`]) and compiled plainly as the portable fallback. [`Precision::Int8Int16`] keeps the
//! same int8 weights but computes in integers (activations quantised to int16 per row, see
//! [`super::integer`]).

use super::integer::{PairPacked, QuantScratch};
use super::isa::Isa;
use crate::error::LearnError;

/// Storage precision of a layer's weights (compute is always f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// 4 bytes per weight; matches the training framework to 1e-5.
    #[default]
    F32,
    /// bfloat16 (the top 16 bits of an f32, round to nearest even): half the bytes to stream,
    /// about 3 significant digits per weight.
    Bf16,
    /// int8 with one f32 scale per output channel (`w ≈ scale[o]·q`, `q ∈ [−127, 127]`,
    /// `scale[o] = max_i |W[i,o]| / 127`): a quarter of the bytes to stream; each weight is
    /// off by at most half a step, `scale[o] / 2`.
    Int8,
    /// The same int8 weights, computed in integers: each input row is quantised to int16 with
    /// its own scale (`max |x| / 32767`), products summed exactly in int32 (AVX2 `vpmaddwd`),
    /// one f32 rescale per output. No int8→f32 conversion per weight; the activation rounding
    /// adds at most `(s_x/2)·Σ_i |w_io|` to the weight rounding of [`Precision::Int8`].
    #[serde(rename = "int8-int16")]
    Int8Int16,
}

impl std::str::FromStr for Precision {
    type Err = LearnError;

    /// Parses the names the config files use: `f32`, `bf16`, `int8`, `int8-int16`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "f32" => Ok(Precision::F32),
            "bf16" => Ok(Precision::Bf16),
            "int8" => Ok(Precision::Int8),
            "int8-int16" => Ok(Precision::Int8Int16),
            _ => Err(LearnError::Config {
                field: "precision",
                value: s.to_string(),
                reason: "expected f32, bf16, int8 or int8-int16",
            }),
        }
    }
}

/// Width of a column panel (outputs computed together), elements.
const PANEL: usize = 16;
/// Width of the narrow last panel, elements (outputs are padded to a multiple of this).
const NARROW: usize = 8;
/// Rows of a batch that share each loaded weight vector.
const ROW_BLOCK: usize = 6;

/// Packed weights in one of the precisions.
#[derive(Debug, Clone)]
enum Store {
    F32(Vec<f32>),
    Bf16(Vec<u16>),
    Int8 { q: Vec<i8>, scale: Vec<f32> },
    Int8Pairs(PairPacked),
}

/// One dense layer with its panel-packed weights and bias.
#[derive(Debug, Clone)]
pub struct Dense {
    inputs: usize,
    outputs: usize,
    /// Outputs rounded up to a multiple of [`NARROW`]: the packed column count.
    padded: usize,
    store: Store,
    /// `[padded]`, zero past `outputs`.
    bias: Vec<f32>,
    isa: Isa,
}

impl Dense {
    /// Builds a layer; `weight` is `[inputs × outputs]` row-major, `bias` is `[outputs]`
    /// (pass zeros for a layer without bias). Stored as f32.
    pub fn new(
        inputs: usize,
        outputs: usize,
        weight: Vec<f32>,
        bias: Vec<f32>,
    ) -> Result<Self, LearnError> {
        if weight.len() != inputs * outputs {
            return Err(LearnError::Shape {
                what: format!("dense {inputs}x{outputs} weight"),
                expected: inputs * outputs,
                found: weight.len(),
            });
        }
        if bias.len() != outputs {
            return Err(LearnError::Shape {
                what: format!("dense {inputs}x{outputs} bias"),
                expected: outputs,
                found: bias.len(),
            });
        }
        let padded = outputs.div_ceil(NARROW) * NARROW;
        let mut padded_bias = bias;
        padded_bias.resize(padded, 0.0);
        let store = Store::F32(pack(&weight, inputs, outputs, padded, |w| w));
        Ok(Self {
            inputs,
            outputs,
            padded,
            store,
            bias: padded_bias,
            isa: Isa::from_env_or_detect(),
        })
    }

    /// Stores the weights in `precision` from now on (converted from the current storage, so
    /// going back from bf16/int8 to f32 keeps the rounding).
    pub fn with_precision(mut self, precision: Precision) -> Self {
        if precision == self.precision() {
            return self;
        }
        let w = self.weight_rows();
        let (i, o, p) = (self.inputs, self.outputs, self.padded);
        self.store = match precision {
            Precision::F32 => Store::F32(pack(&w, i, o, p, |v| v)),
            Precision::Bf16 => Store::Bf16(pack(&w, i, o, p, f32_to_bf16)),
            Precision::Int8 => {
                let scale = int8_scales(&w, i, o, p);
                let q = pack_indexed(i, o, p, |r, col| int8_code(&w, o, &scale, r, col));
                Store::Int8 { q, scale }
            }
            Precision::Int8Int16 => {
                let scale = int8_scales(&w, i, o, p);
                Store::Int8Pairs(PairPacked::new(i, o, &scale, |r, col| {
                    int8_code(&w, o, &scale, r, col)
                }))
            }
        };
        self
    }

    /// The precision the weights are stored in.
    pub fn precision(&self) -> Precision {
        match self.store {
            Store::F32(_) => Precision::F32,
            Store::Bf16(_) => Precision::Bf16,
            Store::Int8 { .. } => Precision::Int8,
            Store::Int8Pairs(_) => Precision::Int8Int16,
        }
    }

    /// Number of inputs per row.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Number of outputs per row.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// Bias, `[outputs]`.
    pub fn bias(&self) -> &[f32] {
        &self.bias[..self.outputs]
    }

    /// The weights as stored (after any rounding of the precision), unpacked to
    /// `[inputs × outputs]` row-major f32.
    pub fn weight_rows(&self) -> Vec<f32> {
        let (i, o) = (self.inputs, self.outputs);
        let mut w = vec![0.0f32; i * o];
        for r in 0..i {
            for col in 0..o {
                let at = packed_index(i, self.padded, r, col);
                w[r * o + col] = match &self.store {
                    Store::F32(v) => v[at],
                    Store::Bf16(v) => bf16_to_f32(v[at]),
                    Store::Int8 { q, scale } => q[at] as f32 * scale[col],
                    Store::Int8Pairs(pp) => pp.weight(r, col),
                };
            }
        }
        w
    }

    /// Bytes of weights, scales and bias read by one forward pass (including panel padding).
    pub fn weight_bytes(&self) -> usize {
        let w = match &self.store {
            Store::F32(v) => v.len() * 4,
            Store::Bf16(v) => v.len() * 2,
            Store::Int8 { q, scale } => q.len() + scale.len() * 4,
            Store::Int8Pairs(pp) => pp.bytes(),
        };
        w + self.bias.len() * 4
    }

    /// Scale of output channel `col` of int8 weights (`w ≈ scale·q`); `None` for f32/bf16.
    pub fn int8_scale(&self, col: usize) -> Option<f32> {
        match &self.store {
            Store::Int8 { scale, .. } => scale.get(col).copied(),
            Store::Int8Pairs(pp) => (col < self.outputs).then(|| pp.scale(col)),
            _ => None,
        }
    }

    /// Pins the instruction set this layer's kernel runs with (tests compare them); an
    /// instruction set the CPU lacks falls back to the best one it has.
    pub fn with_isa(mut self, isa: Isa) -> Self {
        self.isa = isa.or_best_supported();
        self
    }

    /// As [`forward`](Self::forward), with room for the quantised activations of the integer
    /// kernel ([`Precision::Int8Int16`]) in `scratch` (no allocation if `scratch` was sized for
    /// `batch` rows of this layer's inputs; other precisions do not touch it).
    pub fn forward_with(&self, x: &[f32], batch: usize, y: &mut [f32], scratch: &mut QuantScratch) {
        match &self.store {
            Store::Int8Pairs(pp) => pp.forward(self.isa, x, batch, &self.bias, y, scratch),
            _ => self.forward(x, batch, y),
        }
    }

    /// `y[r] = x[r]·W + b` for `batch` rows; `x` is `[batch × inputs]`, `y` is
    /// `[batch × outputs]` (both row-major; extra trailing elements are ignored).
    ///
    /// An [`Precision::Int8Int16`] layer allocates its activation scratch here on every call;
    /// loops use [`forward_with`](Self::forward_with) instead.
    ///
    /// # Panics
    /// If `x` or `y` is shorter than `batch` rows (a programming error of the caller, which
    /// sizes its buffers once at construction).
    pub fn forward(&self, x: &[f32], batch: usize, y: &mut [f32]) {
        if let Store::Int8Pairs(pp) = &self.store {
            let mut scratch = QuantScratch::new(batch, self.inputs);
            pp.forward(self.isa, x, batch, &self.bias, y, &mut scratch);
            return;
        }
        let x = &x[..batch * self.inputs];
        let y = &mut y[..batch * self.outputs];
        let shape = Shape {
            inputs: self.inputs,
            outputs: self.outputs,
            padded: self.padded,
        };
        let b = &self.bias;
        match (&self.store, self.isa) {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::detect` only returns Avx512 when the CPU has AVX-512F, AVX2 and FMA.
            (Store::F32(w), Isa::Avx512) => unsafe { run_avx512(shape, w, b, None, x, batch, y) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            (Store::Bf16(w), Isa::Avx512) => unsafe { run_avx512(shape, w, b, None, x, batch, y) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            (Store::Int8 { q, scale }, Isa::Avx512) => unsafe {
                run_avx512(shape, q, b, Some(scale), x, batch, y)
            },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::detect` only returns Avx2Fma when the CPU has AVX2 and FMA.
            (Store::F32(w), Isa::Avx2Fma) => unsafe { run_avx2(shape, w, b, None, x, batch, y) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            (Store::Bf16(w), Isa::Avx2Fma) => unsafe { run_avx2(shape, w, b, None, x, batch, y) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            (Store::Int8 { q, scale }, Isa::Avx2Fma) => unsafe {
                run_avx2(shape, q, b, Some(scale), x, batch, y)
            },
            (Store::F32(w), _) => run::<Plain, f32>(shape, w, b, None, x, batch, y),
            (Store::Bf16(w), _) => run::<Plain, u16>(shape, w, b, None, x, batch, y),
            (Store::Int8 { q, scale }, _) => {
                run::<Plain, i8>(shape, q, b, Some(scale), x, batch, y)
            }
            (Store::Int8Pairs(_), _) => unreachable!("handled above"),
        }
    }
}

/// Per-output int8 scales `max_i |W[i,o]| / 127` (`[padded]`, zero past `outputs` and for
/// columns that are all zero or not finite).
fn int8_scales(w: &[f32], inputs: usize, outputs: usize, padded: usize) -> Vec<f32> {
    let mut scale = vec![0.0f32; padded];
    for (col, s) in scale.iter_mut().enumerate().take(outputs) {
        let max = (0..inputs)
            .map(|r| w[r * outputs + col].abs())
            .fold(0.0f32, f32::max);
        *s = if max.is_finite() { max / 127.0 } else { 0.0 };
    }
    scale
}

/// int8 code of weight `(r, col)` of row-major `w` with `outputs` columns.
fn int8_code(w: &[f32], outputs: usize, scale: &[f32], r: usize, col: usize) -> i8 {
    let s = scale[col];
    if s > 0.0 {
        (w[r * outputs + col] / s).round().clamp(-127.0, 127.0) as i8
    } else {
        0
    }
}

/// Index of logical weight `(row, col)` in the panel-packed storage.
fn packed_index(inputs: usize, padded: usize, row: usize, col: usize) -> usize {
    let panel_start = col / PANEL * PANEL;
    let width = PANEL.min(padded - panel_start);
    panel_start * inputs + row * width + (col - panel_start)
}

/// Packs `[inputs × outputs]` row-major `w` into panels, converting each value with `conv`.
fn pack<T: Copy + Default>(
    w: &[f32],
    inputs: usize,
    outputs: usize,
    padded: usize,
    conv: impl Fn(f32) -> T,
) -> Vec<T> {
    pack_indexed(inputs, outputs, padded, |r, c| conv(w[r * outputs + c]))
}

/// Packs the values `value(row, col)` into panels; padding columns get `T::default()`.
fn pack_indexed<T: Copy + Default>(
    inputs: usize,
    outputs: usize,
    padded: usize,
    value: impl Fn(usize, usize) -> T,
) -> Vec<T> {
    let mut out = vec![T::default(); inputs * padded];
    for r in 0..inputs {
        for c in 0..outputs {
            out[packed_index(inputs, padded, r, c)] = value(r, c);
        }
    }
    out
}

/// f32 → bf16 bits, round to nearest even (NaN stays NaN).
pub fn f32_to_bf16(v: f32) -> u16 {
    let b = v.to_bits();
    if v.is_nan() {
        return ((b >> 16) as u16) | 0x40;
    }
    let round = 0x7fff + ((b >> 16) & 1);
    (b.wrapping_add(round) >> 16) as u16
}

/// bf16 bits → f32 (exact).
#[inline(always)]
pub fn bf16_to_f32(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// A stored weight type, widened to f32 in registers.
trait Weight: Copy {
    fn widen(self) -> f32;
}

impl Weight for f32 {
    #[inline(always)]
    fn widen(self) -> f32 {
        self
    }
}

impl Weight for u16 {
    #[inline(always)]
    fn widen(self) -> f32 {
        bf16_to_f32(self)
    }
}

impl Weight for i8 {
    #[inline(always)]
    fn widen(self) -> f32 {
        self as f32
    }
}

/// How a multiply-add is spelled: fused (only inside FMA-enabled code) or plain.
trait MulAdd {
    fn mul_add(a: f32, b: f32, c: f32) -> f32;
}

struct Fused;
impl MulAdd for Fused {
    #[inline(always)]
    fn mul_add(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

struct Plain;
impl MulAdd for Plain {
    #[inline(always)]
    fn mul_add(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// Logical and packed sizes of a layer.
#[derive(Clone, Copy)]
struct Shape {
    inputs: usize,
    outputs: usize,
    padded: usize,
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn run_avx512<T: Weight>(
    s: Shape,
    w: &[T],
    b: &[f32],
    scale: Option<&[f32]>,
    x: &[f32],
    batch: usize,
    y: &mut [f32],
) {
    run::<Fused, T>(s, w, b, scale, x, batch, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2<T: Weight>(
    s: Shape,
    w: &[T],
    b: &[f32],
    scale: Option<&[f32]>,
    x: &[f32],
    batch: usize,
    y: &mut [f32],
) {
    run::<Fused, T>(s, w, b, scale, x, batch, y)
}

/// Every panel, every row: panels outer (one panel's weights stay in L1 while the rows pass).
#[inline(always)]
fn run<M: MulAdd, T: Weight>(
    s: Shape,
    w: &[T],
    b: &[f32],
    scale: Option<&[f32]>,
    x: &[f32],
    batch: usize,
    y: &mut [f32],
) {
    let mut col = 0;
    while col < s.padded {
        let width = PANEL.min(s.padded - col);
        let panel = &w[col * s.inputs..(col + width) * s.inputs];
        let cols = Cols {
            start: col,
            valid: width.min(s.outputs - col),
            bias: &b[col..col + width],
            scale: scale.map(|sc| &sc[col..col + width]),
        };
        if width == PANEL {
            panel_rows::<M, T, PANEL>(s, panel, &cols, x, batch, y);
        } else {
            panel_rows::<M, T, NARROW>(s, panel, &cols, x, batch, y);
        }
        col += width;
    }
}

/// The output columns one panel covers.
struct Cols<'a> {
    start: usize,
    valid: usize,
    bias: &'a [f32],
    scale: Option<&'a [f32]>,
}

/// One panel of width `W` for all rows: blocks of [`ROW_BLOCK`] rows, then pairs, then one.
#[inline(always)]
fn panel_rows<M: MulAdd, T: Weight, const W: usize>(
    s: Shape,
    panel: &[T],
    cols: &Cols<'_>,
    x: &[f32],
    batch: usize,
    y: &mut [f32],
) {
    let mut row = 0;
    while row + ROW_BLOCK <= batch {
        let acc = block::<M, T, ROW_BLOCK, W>(s.inputs, panel, &x[row * s.inputs..]);
        store(&acc, cols, &mut y[row * s.outputs..], s.outputs);
        row += ROW_BLOCK;
    }
    while row + 2 <= batch {
        let acc = block::<M, T, 2, W>(s.inputs, panel, &x[row * s.inputs..]);
        store(&acc, cols, &mut y[row * s.outputs..], s.outputs);
        row += 2;
    }
    if row < batch {
        let acc = single::<M, T, W>(s.inputs, panel, &x[row * s.inputs..(row + 1) * s.inputs]);
        store(&[acc], cols, &mut y[row * s.outputs..], s.outputs);
    }
}

/// `R` rows × `W` columns: each weight vector is loaded once and used `R` times.
#[inline(always)]
fn block<M: MulAdd, T: Weight, const R: usize, const W: usize>(
    n_in: usize,
    panel: &[T],
    x: &[f32],
) -> [[f32; W]; R] {
    let mut acc = [[0.0f32; W]; R];
    let x = &x[..R * n_in];
    for (i, wrow) in panel.chunks_exact(W).enumerate().take(n_in) {
        let wv: [f32; W] = std::array::from_fn(|c| wrow[c].widen());
        for (r, a) in acc.iter_mut().enumerate() {
            let xv = x[r * n_in + i];
            for c in 0..W {
                a[c] = M::mul_add(xv, wv[c], a[c]);
            }
        }
    }
    acc
}

/// One row × `W` columns, even and odd inputs in separate accumulators (two independent
/// dependency chains hide the FMA latency when the weights come from cache).
#[inline(always)]
fn single<M: MulAdd, T: Weight, const W: usize>(n_in: usize, panel: &[T], x: &[f32]) -> [f32; W] {
    let mut even = [0.0f32; W];
    let mut odd = [0.0f32; W];
    let pairs = panel.chunks_exact(2 * W);
    let tail = pairs.remainder();
    let step = std::mem::size_of::<T>() * 2 * W;
    for (k, (wp, xp)) in pairs.zip(x.chunks_exact(2)).enumerate() {
        let ahead = panel
            .as_ptr()
            .cast::<u8>()
            .wrapping_add(k * step + PREFETCH_BYTES);
        let mut line = 0;
        while line < step {
            prefetch(ahead.wrapping_add(line));
            line += 64;
        }
        let (x0, x1) = (xp[0], xp[1]);
        for c in 0..W {
            even[c] = M::mul_add(x0, wp[c].widen(), even[c]);
            odd[c] = M::mul_add(x1, wp[W + c].widen(), odd[c]);
        }
    }
    if n_in % 2 == 1 {
        let xl = x[n_in - 1];
        for c in 0..W {
            even[c] = M::mul_add(xl, tail[c].widen(), even[c]);
        }
    }
    std::array::from_fn(|c| even[c] + odd[c])
}

/// How far ahead of the weights being read a single row prefetches, bytes. A single row does
/// little work per byte, so without it the stream from DRAM is latency-bound (each cache line
/// is asked for only when the loop reaches it).
const PREFETCH_BYTES: usize = 1024;

/// Asks the cache hierarchy for the line holding `p` (a hint: never faults, any address).
#[inline(always)]
fn prefetch(p: *const u8) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is only a hint; it never faults, whatever the address.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p.cast::<i8>())
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// Writes `bias + scale·acc` (or `bias + acc`) for the panel's valid columns of each row.
#[inline(always)]
fn store<const W: usize>(acc: &[[f32; W]], cols: &Cols<'_>, y: &mut [f32], n_out: usize) {
    for (r, a) in acc.iter().enumerate() {
        let out = &mut y[r * n_out + cols.start..r * n_out + cols.start + cols.valid];
        match cols.scale {
            Some(sc) => {
                for (c, o) in out.iter_mut().enumerate() {
                    *o = cols.bias[c] + sc[c] * a[c];
                }
            }
            None => {
                for (c, o) in out.iter_mut().enumerate() {
                    *o = cols.bias[c] + a[c];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::RandomWeights;

    /// f64 product with the weights as stored (after the precision's rounding).
    fn reference(x: &[f32], batch: usize, d: &Dense) -> Vec<f64> {
        let w = d.weight_rows();
        let (n_in, n_out) = (d.inputs, d.outputs);
        let mut y = vec![0.0f64; batch * n_out];
        for r in 0..batch {
            for o in 0..n_out {
                let mut s = d.bias[o] as f64;
                for i in 0..n_in {
                    s += x[r * n_in + i] as f64 * w[i * n_out + o] as f64;
                }
                y[r * n_out + o] = s;
            }
        }
        y
    }

    fn isas() -> Vec<Isa> {
        let best = Isa::detect();
        [Isa::Portable, Isa::Avx2Fma, Isa::Avx512]
            .into_iter()
            .filter(|i| match i {
                Isa::Portable => true,
                Isa::Avx2Fma => best != Isa::Portable,
                Isa::Avx512 => best == Isa::Avx512,
            })
            .collect()
    }

    #[test]
    fn every_isa_and_precision_matches_a_float64_reference() {
        // Output counts cover a full panel, a narrow last panel, a padded wide last panel.
        for (n_in, n_out) in [(37, 70), (5, 3), (16, 16), (9, 24), (42, 21)] {
            let weight: Vec<f32> = (0..n_in * n_out)
                .map(|k| ((k * 7919 % 1000) as f32 / 500.0 - 1.0) * 0.3)
                .collect();
            let bias: Vec<f32> = (0..n_out).map(|k| k as f32 * 0.01 - 0.3).collect();
            let f32_layer = Dense::new(n_in, n_out, weight, bias).expect("shapes agree");
            for precision in [Precision::F32, Precision::Bf16, Precision::Int8] {
                let mut d = f32_layer.clone().with_precision(precision);
                assert_eq!(d.precision(), precision);
                for batch in [1, 2, 3, 6, 7, 13] {
                    let x: Vec<f32> = (0..batch * n_in)
                        .map(|k| (k * 104729 % 997) as f32 / 498.0 - 1.0)
                        .collect();
                    let want = reference(&x, batch, &d);
                    for isa in isas() {
                        d.isa = isa;
                        let mut y = vec![f32::NAN; batch * n_out + 1];
                        d.forward(&x, batch, &mut y);
                        assert!(y[batch * n_out].is_nan(), "wrote past the outputs");
                        let worst = y[..batch * n_out]
                            .iter()
                            .zip(&want)
                            .map(|(a, b)| (*a as f64 - b).abs())
                            .fold(0.0, f64::max);
                        assert!(
                            worst < 1e-5,
                            "{n_in}x{n_out} {precision:?} {isa:?} batch {batch}: \
                             max error {worst:e} ≥ 1e-5"
                        );
                    }
                }
            }
        }
    }

    /// Output error of bf16 and int8 storage against the f32 layer, on random weights at the
    /// primitive bank's size (200 × 200), per output `o` bounded by the worst-case weight
    /// rounding: bf16 `|Δy_o| ≤ 2⁻⁸ Σ_i |x_i·w_io|` (relative rounding ≤ 2⁻⁹ per weight, doubled
    /// for f32 summation slack), int8 `|Δy_o| ≤ (scale_o / 2)·Σ_i |x_i|` (+1e-6 slack).
    #[test]
    fn bf16_and_int8_stay_within_their_rounding_bounds() {
        let (n_in, n_out) = (200, 200);
        let mut rw = RandomWeights::new(11);
        let f = rw.dense(n_in, n_out);
        let w = f.weight_rows();
        let x = rw.uniform(n_in, 1.0);
        let mut want = vec![0.0f32; n_out];
        f.forward(&x, 1, &mut want);
        let max_y = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for precision in [Precision::Bf16, Precision::Int8] {
            let d = f.clone().with_precision(precision);
            let mut y = vec![0.0f32; n_out];
            d.forward(&x, 1, &mut y);
            let mut worst_ratio = 0.0f64;
            let mut worst_abs = 0.0f32;
            for o in 0..n_out {
                let bound = match precision {
                    Precision::Bf16 => {
                        (0..n_in)
                            .map(|i| (x[i] * w[i * n_out + o]).abs())
                            .sum::<f32>()
                            / 256.0
                    }
                    _ => {
                        let Store::Int8 { scale, .. } = &d.store else {
                            unreachable!("int8 layer")
                        };
                        scale[o] / 2.0 * x.iter().map(|v| v.abs()).sum::<f32>()
                    }
                } + 1e-6;
                let err = (y[o] - want[o]).abs();
                worst_abs = worst_abs.max(err);
                worst_ratio = worst_ratio.max(err as f64 / bound as f64);
            }
            println!(
                "{precision:?} 200x200: max |Δy| {worst_abs:.2e} = {:.2e} of max |y|; \
                 worst error / rounding bound {worst_ratio:.3} (bound 1)",
                worst_abs / max_y
            );
            assert!(worst_ratio <= 1.0);
            let rel_bound = if precision == Precision::Bf16 {
                1e-2
            } else {
                5e-2
            };
            println!(
                "{precision:?}: relative error {:.2e} (bound {rel_bound:e})",
                worst_abs / max_y
            );
            assert!(worst_abs / max_y < rel_bound);
        }
        assert_eq!(
            f.clone().with_precision(Precision::Int8).weight_bytes(),
            n_in * n_out + 2 * n_out * 4
        );
        assert_eq!(bf16_to_f32(f32_to_bf16(1.0)), 1.0);
        assert!(bf16_to_f32(f32_to_bf16(f32::NAN)).is_nan());
    }

    #[test]
    fn packed_weights_unpack_to_the_originals() {
        let (n_in, n_out) = (13, 37);
        let weight: Vec<f32> = (0..n_in * n_out).map(|k| k as f32).collect();
        let d = Dense::new(n_in, n_out, weight.clone(), vec![0.0; n_out]).expect("shapes");
        assert_eq!(d.weight_rows(), weight);
        assert_eq!(d.weight_bytes(), (n_in * 40 + 40) * 4);
        let back = d
            .with_precision(Precision::Bf16)
            .with_precision(Precision::F32);
        assert_eq!(back.precision(), Precision::F32);
        // Integers below 256 are exact in bf16.
        assert_eq!(back.weight_rows()[..200], weight[..200]);
    }

    #[test]
    fn wrong_shapes_are_rejected() {
        assert!(Dense::new(2, 3, vec![0.0; 5], vec![0.0; 3]).is_err());
        assert!(Dense::new(2, 3, vec![0.0; 6], vec![0.0; 2]).is_err());
    }
}
