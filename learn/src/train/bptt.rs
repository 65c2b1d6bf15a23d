//! The upper LSTMs' training losses and their gradients by hand-written back-propagation through
//! time, and the Adam step that applies them.
//!
//! An upper LSTM trains on whole episodes (a few hundred sequential model steps) run on its own
//! predictions between anchors. Under burn's autodiff every step is some forty small tensor
//! operations, each recorded on the tape, and that bookkeeping, not arithmetic, took most of a
//! batch. Here a step is one matrix product per layer forward and one back; the weight
//! gradients are one product per layer over the whole batch. The losses are exactly those of
//! `Ctx::lstm_loss` and `learning_loss` in [`super`] (the burn versions are kept as the
//! reference the tests compare against, loss and gradient).

use super::matmul::{matmul, Mat};
use super::nets::{to_vec, LstmLayerNet, LstmNet, MlpNet};
use crate::error::LearnError;
use crate::kernels::Activation;
use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::{Device, TensorData};

/// How a batch is run and scored: what the losses read from the training configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSpec {
    /// State width D (7 joints × θ, ω, τ = 21).
    pub dim: usize,
    /// Plan horizon n: the head's first n·D outputs are the plan `F̂(k+1..k+n)`.
    pub horizon: usize,
    /// The recorded state is read at step 0 and every this many steps; in between the LSTM is
    /// fed its own prediction. ≤ 1: every step (teacher forcing).
    pub every: usize,
    /// Fraction of the way from its own prediction to the recorded state the fed-back input
    /// moves at every step.
    pub pull: f32,
    /// Predictions (and targets) are changes from the present state.
    pub residual: bool,
}

impl RunSpec {
    /// How an upper LSTM runs on `data`: re-anchored every `every` steps, pulled by `pull`.
    pub fn of(data: &crate::prepare::Prepared, every: usize, pull: f32) -> Self {
        Self {
            dim: data.dim,
            horizon: data.horizon,
            every,
            pull,
            residual: data.residual,
        }
    }

    /// Whether step `t`'s input is the LSTM's own prediction rather than the recorded state.
    fn fed_back(&self, t: usize) -> bool {
        self.every > 1 && !t.is_multiple_of(self.every)
    }

    /// Whether residual predictions are re-expressed from the inputs the LSTM saw to the
    /// recorded inputs, the targets' frame.
    fn reframed(&self) -> bool {
        self.residual && self.every > 1
    }
}

/// A stacked LSTM with a dense head, its weights in one flat vector (the layout Adam steps):
/// per layer the gate weights of `[input, previous hidden]` stacked as one row-major
/// `(in + H) × 4H` matrix (gates input, forget, cell, output) and the bias `4H`; then the head
/// `H × outputs` and its bias.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatLstm {
    /// Input width.
    pub inputs: usize,
    /// Hidden units per layer.
    pub hidden: usize,
    /// Stacked layers.
    pub layers: usize,
    /// Head outputs.
    pub outputs: usize,
    /// Every weight, in the layout above.
    pub params: Vec<f32>,
}

impl FlatLstm {
    fn layer_inputs(&self, k: usize) -> usize {
        if k == 0 {
            self.inputs
        } else {
            self.hidden
        }
    }

    /// Offset of layer `k`'s stacked weight matrix (its bias follows it).
    fn layer_offset(&self, k: usize) -> usize {
        let h4 = 4 * self.hidden;
        (0..k)
            .map(|j| (self.layer_inputs(j) + self.hidden + 1) * h4)
            .sum()
    }

    /// Offset of the head's weight matrix (its bias follows it).
    fn head_offset(&self) -> usize {
        self.layer_offset(self.layers)
    }

    /// The weights of a burn LSTM.
    pub fn from_net(net: &LstmNet) -> Result<Self, LearnError> {
        let [inputs, h4] = net.layers[0].input.weight.dims();
        let hidden = h4 / 4;
        let [_, outputs] = net.head.weight.dims();
        let mut params = Vec::new();
        let bias = |l: &Linear, n: usize| match &l.bias {
            Some(b) => to_vec(b.val()),
            None => Ok(vec![0.0; n]),
        };
        for layer in &net.layers {
            params.extend(to_vec(layer.input.weight.val())?);
            params.extend(to_vec(layer.recurrent.weight.val())?);
            let b = bias(&layer.input, h4)?;
            let rb = bias(&layer.recurrent, h4)?;
            params.extend(b.iter().zip(&rb).map(|(a, b)| a + b));
        }
        params.extend(to_vec(net.head.weight.val())?);
        params.extend(bias(&net.head, outputs)?);
        Ok(Self {
            inputs,
            hidden,
            layers: net.layers.len(),
            outputs,
            params,
        })
    }

    /// These weights as a burn LSTM on `device`.
    pub fn to_net(&self, device: &Device) -> LstmNet {
        let (h, h4) = (self.hidden, 4 * self.hidden);
        let linear = |w: &[f32], rows: usize, cols: usize, b: Option<&[f32]>| Linear {
            weight: Param::from_data(TensorData::new(w.to_vec(), [rows, cols]), device),
            bias: b.map(|b| Param::from_data(TensorData::new(b.to_vec(), [cols]), device)),
        };
        let layers = (0..self.layers)
            .map(|k| {
                let (n_in, o) = (self.layer_inputs(k), self.layer_offset(k));
                let p = &self.params[o..];
                LstmLayerNet {
                    input: linear(&p[..n_in * h4], n_in, h4, Some(&p[(n_in + h) * h4..][..h4])),
                    recurrent: linear(&p[n_in * h4..(n_in + h) * h4], h, h4, None),
                }
            })
            .collect();
        let p = &self.params[self.head_offset()..];
        let head = linear(
            &p[..h * self.outputs],
            h,
            self.outputs,
            Some(&p[h * self.outputs..][..self.outputs]),
        );
        LstmNet { layers, head }
    }
}

/// A frozen MLP of the primitive bank (weights `in × out` row-major, as burn's `Linear`).
#[derive(Debug, Clone)]
struct FlatMlp {
    /// `(weight, bias, inputs, outputs)` per dense layer, input first.
    layers: Vec<(Vec<f32>, Vec<f32>, usize, usize)>,
}

impl FlatMlp {
    fn from_net(net: &MlpNet) -> Result<Self, LearnError> {
        let layers = net
            .layers
            .iter()
            .map(|l| {
                let [i, o] = l.weight.dims();
                let b = match &l.bias {
                    Some(b) => to_vec(b.val())?,
                    None => vec![0.0; o],
                };
                Ok((to_vec(l.weight.val())?, b, i, o))
            })
            .collect::<Result<_, LearnError>>()?;
        Ok(Self { layers })
    }

    /// Primitive `id`'s weights as stored in a library.
    fn from_store(
        store: &crate::model::TensorStore,
        m: &crate::model::LibraryManifest,
        id: usize,
    ) -> Result<Self, LearnError> {
        let name = crate::model::names::primitive(id);
        let sizes = m
            .networks
            .iter()
            .find_map(|n| match &n.shape {
                crate::model::NetworkShape::Mlp { sizes } if n.name == name => Some(sizes),
                _ => None,
            })
            .ok_or_else(|| LearnError::Data(format!("library has no MLP `{name}`")))?;
        let layers = (0..sizes.len() - 1)
            .map(|k| {
                let (i, o) = (sizes[k], sizes[k + 1]);
                let w = store.get(&format!("{name}.{k}.weight"), &[i, o])?.to_vec();
                let b = store.get(&format!("{name}.{k}.bias"), &[o])?.to_vec();
                Ok((w, b, i, o))
            })
            .collect::<Result<_, LearnError>>()?;
        Ok(Self { layers })
    }

    /// Runs `rows` rows of `input`; `acts[l]` gets layer `l`'s output (activated but for the
    /// last layer, whose output is the network's).
    fn forward(&self, input: &[f32], rows: usize, act: Activation, acts: &mut Vec<Vec<f32>>) {
        acts.resize_with(self.layers.len(), Vec::new);
        let last = self.layers.len() - 1;
        for (l, (w, b, i, o)) in self.layers.iter().enumerate() {
            let (before, rest) = acts.split_at_mut(l);
            let src = if l == 0 { input } else { &before[l - 1] };
            let dst = &mut rest[0];
            dst.resize(rows * o, 0.0);
            for r in dst.chunks_mut(*o) {
                r.copy_from_slice(b);
            }
            matmul(dst, Mat::new(src, rows, *i), Mat::new(w, *i, *o), true);
            if l < last {
                match act {
                    Activation::Relu => dst.iter_mut().for_each(|v| *v = v.max(0.0)),
                    Activation::Tanh => dst.iter_mut().for_each(|v| *v = tanh(*v)),
                }
            }
        }
    }

    /// Adds the gradient with respect to the input of `grad_out` (at the output) to `grad_in`,
    /// given the activations of the forward pass; `work` is scratch.
    fn input_gradient(
        &self,
        acts: &[Vec<f32>],
        grad_out: &mut Vec<f32>,
        rows: usize,
        act: Activation,
        work: &mut Vec<f32>,
        grad_in: &mut [f32],
    ) {
        for l in (0..self.layers.len()).rev() {
            let (w, _, i, o) = &self.layers[l];
            if l == 0 {
                matmul(
                    grad_in,
                    Mat::new(grad_out, rows, *o),
                    Mat::t(w, *i, *o),
                    true,
                );
                return;
            }
            work.resize(rows * i, 0.0);
            matmul(work, Mat::new(grad_out, rows, *o), Mat::t(w, *i, *o), false);
            let below = &acts[l - 1];
            match act {
                Activation::Relu => work
                    .iter_mut()
                    .zip(below)
                    .for_each(|(g, &a)| *g = if a > 0.0 { *g } else { 0.0 }),
                Activation::Tanh => work
                    .iter_mut()
                    .zip(below)
                    .for_each(|(g, &a)| *g *= 1.0 - a * a),
            }
            std::mem::swap(grad_out, work);
        }
    }
}

/// The frozen primitive MLPs the learning-based upper LSTM weighs with its proportion head.
#[derive(Debug, Clone)]
pub struct PrimitiveBank {
    prims: Vec<FlatMlp>,
    activation: Activation,
}

impl PrimitiveBank {
    /// The weights of `prims` (each `[F(k), F̂(k+1..k+n)] → L̂(k+1)`), hidden layers `activation`.
    pub fn new(prims: &[MlpNet], activation: Activation) -> Result<Self, LearnError> {
        Ok(Self {
            prims: prims
                .iter()
                .map(FlatMlp::from_net)
                .collect::<Result<_, _>>()?,
            activation,
        })
    }

    /// The primitives at table positions `positions` of `library`, with its activation.
    pub fn from_library(
        library: &crate::model::Library,
        positions: &[usize],
    ) -> Result<Self, LearnError> {
        let m = library.manifest();
        let prims = positions
            .iter()
            .map(|&p| {
                let id = m.primitives.get(p).map(|q| q.id).ok_or(LearnError::Shape {
                    what: "learning-based primitive position".into(),
                    expected: m.primitives.len(),
                    found: p,
                })?;
                FlatMlp::from_store(library.store(), m, id)
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            prims,
            activation: m.activation,
        })
    }

    fn len(&self) -> usize {
        self.prims.len()
    }
}

/// The model steps the proportion loss scores: every `stride`-th step of each window from
/// step `offset`. Running the frozen primitives costs most of a learning-based batch; a
/// strided subset with a fresh offset each batch scores the same loss in expectation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Steps {
    /// Every this many steps (≥ 1).
    pub stride: usize,
    /// From this step (< `stride`).
    pub offset: usize,
}

impl Steps {
    /// Every step.
    pub const ALL: Steps = Steps {
        stride: 1,
        offset: 0,
    };
}

/// One batch of whole windows, batch-major as [`crate::prepare::Prepared::window_batch`] writes
/// them: inputs `x [B, S, D]` (noise already added), plan targets `yf [B, S, n·D]`, leader
/// targets `yl [B, S, D]` (read only with a primitive bank).
#[derive(Debug, Clone, Copy)]
pub struct Batch<'a> {
    /// Inputs.
    pub x: &'a [f32],
    /// Plan targets.
    pub yf: &'a [f32],
    /// Leader targets.
    pub yl: &'a [f32],
    /// Windows B.
    pub windows: usize,
    /// Steps per window S.
    pub steps: usize,
}

/// Buffers of one forward and backward pass, kept between batches (time-major `[S, B, ·]`).
#[derive(Debug, Default)]
pub struct Tape {
    x: Vec<f32>,
    yf: Vec<f32>,
    yl: Vec<f32>,
    /// The inputs the LSTM saw.
    seen: Vec<f32>,
    /// Per layer `[input, previous hidden]` at every step `[S, B, in + H]`.
    a: Vec<Vec<f32>>,
    /// Per layer the activated gates `[S, B, 4H]` (then, backward, their pre-activation
    /// gradients).
    gates: Vec<Vec<f32>>,
    /// Per layer the cell state `[S + 1, B, H]` (row 0: zero).
    c: Vec<Vec<f32>>,
    /// Top layer's hidden state `[S, B, H]`.
    top: Vec<f32>,
    /// Head outputs `[S, B, outputs]`.
    out: Vec<f32>,
    d_out: Vec<f32>,
    d_seen: Vec<f32>,
    /// The rows the proportion loss scores.
    rows: Vec<usize>,
    lower_in: Vec<f32>,
    lhat: Vec<f32>,
    weights: Vec<f32>,
    /// Per primitive, its layers' activations on one chunk of rows.
    acts: Vec<Vec<Vec<f32>>>,
    grad_a: Vec<f32>,
    grad_b: Vec<f32>,
    d_lower_in: Vec<f32>,
    d_weights: Vec<f32>,
}

/// `[B, S, w]` → `[S, B, w]`.
fn time_major(src: &[f32], b: usize, s: usize, w: usize, dst: &mut Vec<f32>) {
    dst.resize(b * s * w, 0.0);
    for (bi, window) in src.chunks(s * w).enumerate().take(b) {
        for (t, row) in window.chunks(w).enumerate() {
            dst[(t * b + bi) * w..][..w].copy_from_slice(row);
        }
    }
}

/// Rows the primitive bank runs at a time (its activations for 30 quick-preset primitives:
/// about 9 MB); a few in tests, so that they cross chunk boundaries.
const PRIMITIVE_ROWS: usize = if cfg!(test) { 16 } else { 512 };

fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

/// `tanh` as `2σ(2v) − 1`: one `exp`, where libm's `tanhf` (an `expm1f` and a division) took
/// a seventh of a training batch; within 1e-7 of it.
fn tanh(v: f32) -> f32 {
    2.0 * sigmoid(2.0 * v) - 1.0
}

/// The batch's loss under `net` (the upper loss `mse(plan, yf)`, plus with `bank` the
/// proportion loss `mse(Σ softmax(w)·primitive, yl)` on the bank's [`Steps`]), and with
/// `grad` its gradient with respect to `net.params` (overwritten).
pub fn loss(
    net: &FlatLstm,
    run: &RunSpec,
    bank: Option<(&PrimitiveBank, Steps)>,
    batch: &Batch<'_>,
    tape: &mut Tape,
    grad: Option<&mut [f32]>,
) -> f64 {
    let (b, s, d, n) = (batch.windows, batch.steps, run.dim, run.horizon);
    let o = net.outputs;
    let nd = n * d;
    let np = bank.map_or(0, |(bank, _)| bank.len());
    assert_eq!(net.inputs, d, "LSTM inputs vs state width");
    assert!(
        o >= nd + np,
        "head {o} outputs for a plan of {nd} and {np} proportions"
    );
    let rows = b * s;
    time_major(batch.x, b, s, d, &mut tape.x);
    time_major(batch.yf, b, s, nd, &mut tape.yf);
    forward(net, run, b, s, tape);

    // Upper loss: the plan in the targets' frame against the targets.
    tape.d_out.clear();
    tape.d_out.resize(rows * o, 0.0);
    tape.d_seen.clear();
    tape.d_seen.resize(rows * d, 0.0);
    let scale = 2.0 / (rows * nd) as f32;
    let mut sum = 0.0f64;
    for r in 0..rows {
        let (seen, x) = (&tape.seen[r * d..][..d], &tape.x[r * d..][..d]);
        let out = &tape.out[r * o..][..nd];
        let yf = &tape.yf[r * nd..][..nd];
        let d_out = &mut tape.d_out[r * o..][..nd];
        let d_seen = &mut tape.d_seen[r * d..][..d];
        for j in 0..nd {
            let shift = if run.reframed() {
                seen[j % d] - x[j % d]
            } else {
                0.0
            };
            let e = out[j] + shift - yf[j];
            sum += f64::from(e * e);
            d_out[j] = scale * e;
            if run.reframed() {
                d_seen[j % d] += scale * e;
            }
        }
    }
    let mut total = sum / (rows * nd) as f64;
    if let Some((bank, steps)) = bank {
        time_major(batch.yl, b, s, d, &mut tape.yl);
        tape.rows.clear();
        let stride = steps.stride.max(1);
        for t in (steps.offset.min(s)..s).step_by(stride) {
            tape.rows.extend(t * b..(t + 1) * b);
        }
        total += proportion_loss(bank, run, o, tape, grad.is_some());
    }
    if let Some(grad) = grad {
        backward(net, run, b, s, tape, grad);
    }
    total
}

/// The tapes of a batch split into chunks of its windows ([`chunked_loss`]): each chunk's
/// [`Tape`] and gradient, kept between batches.
#[derive(Debug, Default)]
pub struct Tapes(Vec<(Tape, Vec<f32>)>);

impl Tapes {
    /// Tapes for `chunks` chunks (at least one).
    pub fn new(chunks: usize) -> Self {
        Self((0..chunks.max(1)).map(|_| Default::default()).collect())
    }
}

/// [`loss`] with the batch's windows split into as many chunks of near-equal size as `tapes` holds,
/// each run on its own thread (the first on this one), and the chunks' losses and gradients
/// averaged by their window counts, in chunk order: the result depends on the number of
/// chunks, never on the number of cores. With one chunk it is [`loss`] itself.
///
/// Each loss is a mean over its rows, so the weighted average is the whole batch's loss up to
/// rounding.
pub fn chunked_loss(
    net: &FlatLstm,
    run: &RunSpec,
    bank: Option<(&PrimitiveBank, Steps)>,
    batch: &Batch<'_>,
    tapes: &mut Tapes,
    grad: Option<&mut [f32]>,
) -> f64 {
    let (b, s, d, nd) = (batch.windows, batch.steps, run.dim, run.dim * run.horizon);
    let chunks = tapes.0.len();
    if chunks == 1 {
        return loss(net, run, bank, batch, &mut tapes.0[0].0, grad);
    }
    let want_grad = grad.is_some();
    let part = |c: usize| {
        let (w0, w1) = (c * b / chunks, (c + 1) * b / chunks);
        /// Windows `w0..w1` of `v` (`width` values each); an unused, empty `v` stays empty.
        fn cut(v: &[f32], w0: usize, w1: usize, width: usize) -> &[f32] {
            if v.is_empty() {
                v
            } else {
                &v[w0 * width..w1 * width]
            }
        }
        (
            w1 - w0,
            Batch {
                x: cut(batch.x, w0, w1, s * d),
                yf: cut(batch.yf, w0, w1, s * nd),
                yl: cut(batch.yl, w0, w1, s * d),
                windows: w1 - w0,
                steps: s,
            },
        )
    };
    let run_one = |c: usize, (tape, g): &mut (Tape, Vec<f32>)| -> (usize, f64) {
        let (windows, sub) = part(c);
        if windows == 0 {
            return (0, 0.0);
        }
        if want_grad {
            g.resize(net.params.len(), 0.0);
        }
        let value = loss(
            net,
            run,
            bank,
            &sub,
            tape,
            want_grad.then_some(g.as_mut_slice()),
        );
        (windows, value)
    };
    let (first, rest) = tapes.0.split_first_mut().expect("at least one chunk");
    let results: Vec<(usize, f64)> = std::thread::scope(|scope| {
        let handles: Vec<_> = rest
            .iter_mut()
            .enumerate()
            .map(|(i, work)| scope.spawn(move || run_one(i + 1, work)))
            .collect();
        let mut results = vec![run_one(0, first)];
        results.extend(
            handles
                .into_iter()
                .map(|h| h.join().expect("a chunk's loss panicked")),
        );
        results
    });
    let mut total = 0.0;
    for &(windows, value) in &results {
        total += value * windows as f64 / b as f64;
    }
    if let Some(grad) = grad {
        grad.fill(0.0);
        for (&(windows, _), (_, g)) in results.iter().zip(&tapes.0) {
            if windows == 0 {
                continue;
            }
            let share = windows as f32 / b as f32;
            for (acc, v) in grad.iter_mut().zip(g) {
                *acc += share * v;
            }
        }
    }
    total
}

/// Runs the windows `x [B, S, D]` (batch-major) through `net` the way `run` says, without
/// gradients: returns the outputs `[B, S, outputs]` and the inputs it saw `[B, S, D]`.
pub fn run_windows(
    net: &FlatLstm,
    run: &RunSpec,
    x: &[f32],
    windows: usize,
    steps: usize,
) -> (Vec<f32>, Vec<f32>) {
    let mut tape = Tape::default();
    time_major(x, windows, steps, run.dim, &mut tape.x);
    forward(net, run, windows, steps, &mut tape);
    let (mut out, mut seen) = (Vec::new(), Vec::new());
    // `[S, B, w]` is `[B', S', w]` with B' = S, S' = B: the same reshuffle transposes back.
    time_major(&tape.out, steps, windows, net.outputs, &mut out);
    time_major(&tape.seen, steps, windows, run.dim, &mut seen);
    (out, seen)
}

/// Runs the batch in `tape.x` through `net` the way it runs in closed loop, filling the tape.
fn forward(net: &FlatLstm, run: &RunSpec, b: usize, s: usize, tape: &mut Tape) {
    let (d, h, h4, o) = (run.dim, net.hidden, 4 * net.hidden, net.outputs);
    let rows = b * s;
    tape.seen.resize(rows * d, 0.0);
    tape.a.resize_with(net.layers, Vec::new);
    tape.gates.resize_with(net.layers, Vec::new);
    tape.c.resize_with(net.layers, Vec::new);
    for k in 0..net.layers {
        let w = net.layer_inputs(k) + h;
        tape.a[k].resize(rows * w, 0.0);
        tape.gates[k].resize(rows * h4, 0.0);
        tape.c[k].clear();
        tape.c[k].resize((s + 1) * b * h, 0.0);
    }
    tape.top.resize(rows * h, 0.0);
    tape.out.resize(rows * o, 0.0);
    let head = &net.params[net.head_offset()..];
    let (head_w, head_b) = head.split_at(h * o);
    for t in 0..s {
        let cur = t * b * d..(t + 1) * b * d;
        if t > 0 && run.fed_back(t) {
            let (done, now) = tape.seen.split_at_mut(t * b * d);
            let prev = &done[(t - 1) * b * d..];
            for bi in 0..b {
                let step = &tape.out[((t - 1) * b + bi) * o..][..d];
                for (j, &change) in step.iter().enumerate() {
                    let i = bi * d + j;
                    let own = if run.residual {
                        prev[i] + change
                    } else {
                        change
                    };
                    now[i] = if run.pull > 0.0 {
                        own * (1.0 - run.pull) + tape.x[cur.start + i] * run.pull
                    } else {
                        own
                    };
                }
            }
        } else {
            tape.seen[cur.clone()].copy_from_slice(&tape.x[cur]);
        }
        for k in 0..net.layers {
            let n_in = net.layer_inputs(k);
            let w = n_in + h;
            let a_now = &mut tape.a[k][t * b * w..][..b * w];
            for bi in 0..b {
                let row = &mut a_now[bi * w..][..w];
                // The layer's input: the state seen, or the layer below's h(t), which `top`
                // holds until this layer overwrites it with its own.
                let input = if k == 0 {
                    &tape.seen[(t * b + bi) * d..][..d]
                } else {
                    &tape.top[(t * b + bi) * h..][..h]
                };
                row[..n_in].copy_from_slice(input);
                // The previous hidden state h(t−1) was written here by step t − 1.
                if t == 0 {
                    row[n_in..].fill(0.0);
                }
            }
            let off = net.layer_offset(k);
            let (wm, bias) = (
                &net.params[off..off + w * h4],
                &net.params[off + w * h4..][..h4],
            );
            let z = &mut tape.gates[k][t * b * h4..][..b * h4];
            for r in z.chunks_mut(h4) {
                r.copy_from_slice(bias);
            }
            matmul(z, Mat::new(a_now, b, w), Mat::new(wm, w, h4), true);
            let (c_done, c_now) = tape.c[k].split_at_mut((t + 1) * b * h);
            let c_prev = &c_done[t * b * h..];
            for bi in 0..b {
                let g = &mut z[bi * h4..][..h4];
                for u in 0..h {
                    let (i, f, gg, og) = (
                        sigmoid(g[u]),
                        sigmoid(g[h + u]),
                        tanh(g[2 * h + u]),
                        sigmoid(g[3 * h + u]),
                    );
                    g[u] = i;
                    g[h + u] = f;
                    g[2 * h + u] = gg;
                    g[3 * h + u] = og;
                    let c = f * c_prev[bi * h + u] + i * gg;
                    c_now[bi * h + u] = c;
                    tape.top[(t * b + bi) * h + u] = og * tanh(c);
                }
            }
            // This layer's h(t) is the next step's previous hidden state.
            if t + 1 < s {
                let (_, a_next) = tape.a[k].split_at_mut((t + 1) * b * w);
                for bi in 0..b {
                    a_next[bi * w + n_in..][..h]
                        .copy_from_slice(&tape.top[(t * b + bi) * h..][..h]);
                }
            }
        }
        let out = &mut tape.out[t * b * o..][..b * o];
        for r in out.chunks_mut(o) {
            r.copy_from_slice(head_b);
        }
        matmul(
            out,
            Mat::new(&tape.top[t * b * h..][..b * h], b, h),
            Mat::new(head_w, h, o),
            true,
        );
    }
}

/// The proportion loss of the learning-based model on the forward pass in `tape`, over the
/// (time-major) rows `tape.rows`; with `grad`, its gradient added to `tape.d_out` and
/// `tape.d_seen`.
fn proportion_loss(
    bank: &PrimitiveBank,
    run: &RunSpec,
    o: usize,
    tape: &mut Tape,
    grad: bool,
) -> f64 {
    let rows = tape.rows.len();
    let (d, nd, np) = (run.dim, run.dim * run.horizon, bank.len());
    let wl = d + nd;
    // Proportions: softmax of the head's outputs after the plan.
    tape.weights.resize(rows * np, 0.0);
    for (i, &r) in tape.rows.iter().enumerate() {
        let logits = &tape.out[r * o + nd..][..np];
        let w = &mut tape.weights[i * np..][..np];
        let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut z = 0.0;
        for (w, &l) in w.iter_mut().zip(logits) {
            *w = (l - max).exp();
            z += *w;
        }
        w.iter_mut().for_each(|w| *w /= z);
    }
    // The primitives' input: the state seen and the plan in absolute terms.
    tape.lower_in.resize(rows * wl, 0.0);
    for (i, &r) in tape.rows.iter().enumerate() {
        let seen = &tape.seen[r * d..][..d];
        let row = &mut tape.lower_in[i * wl..][..wl];
        row[..d].copy_from_slice(seen);
        for j in 0..nd {
            let base = if run.residual { seen[j % d] } else { 0.0 };
            row[d + j] = tape.out[r * o + j] + base;
        }
    }
    tape.lhat.clear();
    tape.lhat.resize(rows * d, 0.0);
    if grad {
        tape.d_lower_in.clear();
        tape.d_lower_in.resize(rows * wl, 0.0);
        tape.d_weights.clear();
        tape.d_weights.resize(rows * np, 0.0);
    }
    tape.acts.resize_with(np, Vec::new);
    let mut sum = 0.0f64;
    let scale = 2.0 / (rows * d) as f32;
    // Rows are independent here: a chunk at a time, every primitive's activations are kept
    // from the forward pass to the backward one without holding them for the whole batch.
    for start in (0..rows).step_by(PRIMITIVE_ROWS) {
        let n = PRIMITIVE_ROWS.min(rows - start);
        let input = &tape.lower_in[start * wl..][..n * wl];
        let lhat = &mut tape.lhat[start * d..][..n * d];
        for (k, prim) in bank.prims.iter().enumerate() {
            prim.forward(input, n, bank.activation, &mut tape.acts[k]);
            let y = &tape.acts[k][prim.layers.len() - 1];
            for r in 0..n {
                let w = tape.weights[(start + r) * np + k];
                for j in 0..d {
                    lhat[r * d + j] += y[r * d + j] * w;
                }
            }
        }
        for (l, &r) in lhat.chunks_mut(d).zip(&tape.rows[start..]) {
            for (l, y) in l.iter_mut().zip(&tape.yl[r * d..][..d]) {
                let e = *l - y;
                sum += f64::from(e * e);
                // From here on `lhat` holds the loss gradient at the weighted sum.
                *l = scale * e;
            }
        }
        if !grad {
            continue;
        }
        for (k, prim) in bank.prims.iter().enumerate() {
            let y = &tape.acts[k][prim.layers.len() - 1];
            tape.grad_a.resize(n * d, 0.0);
            for r in 0..n {
                let w = tape.weights[(start + r) * np + k];
                let mut dw = 0.0;
                for j in 0..d {
                    let g = lhat[r * d + j];
                    dw += y[r * d + j] * g;
                    tape.grad_a[r * d + j] = g * w;
                }
                tape.d_weights[(start + r) * np + k] = dw;
            }
            prim.input_gradient(
                &tape.acts[k],
                &mut tape.grad_a,
                n,
                bank.activation,
                &mut tape.grad_b,
                &mut tape.d_lower_in[start * wl..][..n * wl],
            );
        }
    }
    if grad {
        for (i, &r) in tape.rows.iter().enumerate() {
            let w = &tape.weights[i * np..][..np];
            let dw = &tape.d_weights[i * np..][..np];
            let mean: f32 = w.iter().zip(dw).map(|(w, g)| w * g).sum();
            let d_logits = &mut tape.d_out[r * o + nd..][..np];
            for ((dl, w), g) in d_logits.iter_mut().zip(w).zip(dw) {
                *dl += w * (g - mean);
            }
            let dli = &tape.d_lower_in[i * wl..][..wl];
            let d_seen = &mut tape.d_seen[r * d..][..d];
            for j in 0..d {
                d_seen[j] += dli[j];
            }
            for j in 0..nd {
                tape.d_out[r * o + j] += dli[d + j];
                if run.residual {
                    d_seen[j % d] += dli[d + j];
                }
            }
        }
    }
    sum / (rows * d) as f64
}

/// Back-propagates `tape.d_out` and `tape.d_seen` through the steps, writing the weight
/// gradient into `grad`.
fn backward(net: &FlatLstm, run: &RunSpec, b: usize, s: usize, tape: &mut Tape, grad: &mut [f32]) {
    let (d, h, h4, o) = (run.dim, net.hidden, 4 * net.hidden, net.outputs);
    let rows = b * s;
    let head_off = net.head_offset();
    let head_w = &net.params[head_off..head_off + h * o];
    // Running gradients: at each layer's h(t) and c(t) from step t + 1, at the input of t + 1.
    let mut dh_next: Vec<Vec<f32>> = vec![vec![0.0; b * h]; net.layers];
    let mut dc_next: Vec<Vec<f32>> = vec![vec![0.0; b * h]; net.layers];
    let mut d_input_next = vec![0.0f32; b * d];
    let mut dh = vec![0.0f32; b * h];
    let max_w = (0..net.layers)
        .map(|k| net.layer_inputs(k) + h)
        .max()
        .unwrap_or(0);
    let mut da = vec![0.0f32; b * max_w];
    let mut carry = vec![0.0f32; b * d];
    for t in (0..s).rev() {
        // The input of t + 1 was built from this step's output (and input).
        carry.fill(0.0);
        if t + 1 < s && run.fed_back(t + 1) {
            let keep = 1.0 - if run.pull > 0.0 { run.pull } else { 0.0 };
            for bi in 0..b {
                for j in 0..d {
                    let g = keep * d_input_next[bi * d + j];
                    tape.d_out[(t * b + bi) * o + j] += g;
                    if run.residual {
                        carry[bi * d + j] = g;
                    }
                }
            }
        }
        matmul(
            &mut dh,
            Mat::new(&tape.d_out[t * b * o..][..b * o], b, o),
            Mat::t(head_w, h, o),
            false,
        );
        for k in (0..net.layers).rev() {
            let n_in = net.layer_inputs(k);
            let w = n_in + h;
            let c_prev = &tape.c[k][t * b * h..][..b * h];
            let c_now = &tape.c[k][(t + 1) * b * h..][..b * h];
            let g = &mut tape.gates[k][t * b * h4..][..b * h4];
            for bi in 0..b {
                for u in 0..h {
                    let x = bi * h + u;
                    let (i, f, gg, og) = (
                        g[bi * h4 + u],
                        g[bi * h4 + h + u],
                        g[bi * h4 + 2 * h + u],
                        g[bi * h4 + 3 * h + u],
                    );
                    let dhx = dh[x] + dh_next[k][x];
                    let tc = tanh(c_now[x]);
                    let dc = dc_next[k][x] + dhx * og * (1.0 - tc * tc);
                    dc_next[k][x] = dc * f;
                    g[bi * h4 + u] = dc * gg * i * (1.0 - i);
                    g[bi * h4 + h + u] = dc * c_prev[x] * f * (1.0 - f);
                    g[bi * h4 + 2 * h + u] = dc * i * (1.0 - gg * gg);
                    g[bi * h4 + 3 * h + u] = dhx * tc * og * (1.0 - og);
                }
            }
            let off = net.layer_offset(k);
            let wm = &net.params[off..off + w * h4];
            let da = &mut da[..b * w];
            matmul(da, Mat::new(g, b, h4), Mat::t(wm, w, h4), false);
            for bi in 0..b {
                dh_next[k][bi * h..][..h].copy_from_slice(&da[bi * w + n_in..][..h]);
            }
            if k > 0 {
                for bi in 0..b {
                    dh[bi * h..][..h].copy_from_slice(&da[bi * w..][..h]);
                }
            } else {
                for bi in 0..b {
                    for j in 0..d {
                        d_input_next[bi * d + j] =
                            da[bi * w + j] + tape.d_seen[(t * b + bi) * d + j] + carry[bi * d + j];
                    }
                }
            }
        }
    }
    // Weight gradients: one product per layer over every step and window.
    for k in 0..net.layers {
        let w = net.layer_inputs(k) + h;
        let off = net.layer_offset(k);
        let (gw, rest) = grad[off..].split_at_mut(w * h4);
        matmul(
            gw,
            Mat::t(&tape.a[k], rows, w),
            Mat::new(&tape.gates[k], rows, h4),
            false,
        );
        column_sums(&tape.gates[k], h4, &mut rest[..h4]);
    }
    let (gw, rest) = grad[head_off..].split_at_mut(h * o);
    matmul(
        gw,
        Mat::t(&tape.top, rows, h),
        Mat::new(&tape.d_out, rows, o),
        false,
    );
    column_sums(&tape.d_out, o, &mut rest[..o]);
}

fn column_sums(m: &[f32], cols: usize, dst: &mut [f32]) {
    dst.fill(0.0);
    for r in m.chunks(cols) {
        for (s, v) in dst.iter_mut().zip(r) {
            *s += v;
        }
    }
}

/// Adam with burn's defaults and update rule (β₁ 0.9, β₂ 0.999, ε 1e-5, no weight decay), on
/// a flat parameter vector.
#[derive(Debug, Clone, Default)]
pub struct Adam {
    m: Vec<f32>,
    v: Vec<f32>,
    steps: i32,
}

impl Adam {
    const BETA1: f32 = 0.9;
    const BETA2: f32 = 0.999;
    const EPSILON: f32 = 1e-5;

    /// One step of `params` against `grad` at learning rate `lr`.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32], lr: f32) {
        if self.m.len() != params.len() {
            self.m = vec![0.0; params.len()];
            self.v = vec![0.0; params.len()];
            self.steps = 0;
        }
        self.steps += 1;
        let bc2 = (1.0 - Self::BETA2.powi(self.steps)).sqrt();
        let factor = bc2 / (1.0 - Self::BETA1.powi(self.steps));
        for (((p, g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = *m * Self::BETA1 + g * (1.0 - Self::BETA1);
            *v = *v * Self::BETA2 + g * g * (1.0 - Self::BETA2);
            *p -= lr * (*m * factor) / (v.sqrt() + Self::EPSILON * bc2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::RandomWeights;
    use crate::train::nets::Init;

    /// A strided proportion loss (which burn's reference does not have) against central
    /// differences of the loss itself.
    #[test]
    fn the_gradient_of_a_strided_proportion_loss_matches_finite_differences() {
        let (d, n, np, b, s) = (3, 2, 2, 2, 9);
        let device = Device::flex();
        let mut init = Init::new(9);
        let prims: Vec<MlpNet> = (0..np)
            .map(|_| MlpNet::new(&[d + n * d, 5, d], &mut init, &device))
            .collect();
        let bank = PrimitiveBank::new(&prims, Activation::Tanh).expect("bank");
        let net = LstmNet::new(d, 4, 2, n * d + np, &mut init, &device);
        let mut flat = FlatLstm::from_net(&net).expect("flat");
        let mut random = RandomWeights::new(4);
        let (x, yf, yl) = (
            random.uniform(b * s * d, 1.0),
            random.uniform(b * s * n * d, 0.3),
            random.uniform(b * s * d, 0.5),
        );
        let batch = Batch {
            x: &x,
            yf: &yf,
            yl: &yl,
            windows: b,
            steps: s,
        };
        let run = RunSpec {
            dim: d,
            horizon: n,
            every: 3,
            pull: 0.0,
            residual: true,
        };
        let steps = Steps {
            stride: 3,
            offset: 1,
        };
        let mut tape = Tape::default();
        let mut grad = vec![0.0; flat.params.len()];
        loss(
            &flat,
            &run,
            Some((&bank, steps)),
            &batch,
            &mut tape,
            Some(&mut grad),
        );
        let scale = grad.iter().fold(0.0f32, |m, g| m.max(g.abs()));
        let eps = 3e-3;
        for k in (0..flat.params.len()).step_by(7) {
            let p = flat.params[k];
            flat.params[k] = p + eps;
            let up = loss(&flat, &run, Some((&bank, steps)), &batch, &mut tape, None);
            flat.params[k] = p - eps;
            let down = loss(&flat, &run, Some((&bank, steps)), &batch, &mut tape, None);
            flat.params[k] = p;
            let numeric = (up - down) / (2.0 * f64::from(eps));
            assert!(
                (numeric - f64::from(grad[k])).abs() <= 0.02 * f64::from(scale),
                "parameter {k}: {} against finite differences {numeric} (largest {scale})",
                grad[k]
            );
        }
        // Other steps give another loss: the stride does select.
        let all = loss(
            &flat,
            &run,
            Some((&bank, Steps::ALL)),
            &batch,
            &mut tape,
            None,
        );
        let some = loss(&flat, &run, Some((&bank, steps)), &batch, &mut tape, None);
        assert!((all - some).abs() > 1e-6, "{all} vs {some}");
    }
}
