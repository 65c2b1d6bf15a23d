//! Stacked LSTM inference, one time step for one sequence (batch 1), state kept between calls,
//! followed by a dense output head.
//!
//! Each layer holds the four gates fused in one matrix, gate order input, forget, cell, output:
//! `z = x·W_ih + h·W_hh + b` with `W_ih: [inputs × 4H]`, `W_hh: [H × 4H]`, `b: [4H]`;
//! `i = σ(z_i)`, `f = σ(z_f)`, `g = tanh(z_g)`, `o = σ(z_o)`, `c = f·c + i·g`, `h = o·tanh(c)`.

use super::dense::Dense;
use crate::error::LearnError;

/// One LSTM layer: fused gate matrices and its state.
#[derive(Debug, Clone)]
pub struct LstmLayer {
    input: Dense,
    recurrent: Dense,
    hidden: usize,
    h: Vec<f32>,
    c: Vec<f32>,
    zx: Vec<f32>,
    zh: Vec<f32>,
}

impl LstmLayer {
    /// Builds a layer from fused weights: `w_ih [inputs × 4H]`, `w_hh [H × 4H]`, `bias [4H]`
    /// (the sum of the input and recurrent biases).
    pub fn new(
        inputs: usize,
        hidden: usize,
        w_ih: Vec<f32>,
        w_hh: Vec<f32>,
        bias: Vec<f32>,
    ) -> Result<Self, LearnError> {
        let input = Dense::new(inputs, 4 * hidden, w_ih, bias)?;
        let recurrent = Dense::new(hidden, 4 * hidden, w_hh, vec![0.0; 4 * hidden])?;
        Ok(Self {
            input,
            recurrent,
            hidden,
            h: vec![0.0; hidden],
            c: vec![0.0; hidden],
            zx: vec![0.0; 4 * hidden],
            zh: vec![0.0; 4 * hidden],
        })
    }

    /// Hidden size H.
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// Inputs per step.
    pub fn inputs(&self) -> usize {
        self.input.inputs()
    }

    fn step(&mut self, x: &[f32]) {
        let hn = self.hidden;
        self.input.forward(x, 1, &mut self.zx);
        self.recurrent.forward(&self.h, 1, &mut self.zh);
        for k in 0..hn {
            let i = sigmoid(self.zx[k] + self.zh[k]);
            let f = sigmoid(self.zx[hn + k] + self.zh[hn + k]);
            let g = (self.zx[2 * hn + k] + self.zh[2 * hn + k]).tanh();
            let o = sigmoid(self.zx[3 * hn + k] + self.zh[3 * hn + k]);
            let c = f * self.c[k] + i * g;
            self.c[k] = c;
            self.h[k] = o * c.tanh();
        }
    }

    fn reset(&mut self) {
        self.h.fill(0.0);
        self.c.fill(0.0);
    }

    fn weight_bytes(&self) -> usize {
        self.input.weight_bytes() + self.recurrent.weight_bytes()
    }
}

#[inline]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Stacked LSTM layers plus a dense head on the top layer's hidden state.
#[derive(Debug, Clone)]
pub struct LstmStack {
    layers: Vec<LstmLayer>,
    head: Dense,
    out: Vec<f32>,
    /// Steps of input history each [`LstmStack::step`] re-runs from the zero state (0: carry
    /// the state, one step per call).
    window: usize,
    /// The last `window` inputs, a ring starting at `oldest` once full.
    history: Vec<f32>,
    filled: usize,
    oldest: usize,
    /// Read the caller's input every `rollout` steps, in between feed back the first predicted
    /// state (0 or 1: always the caller's input).
    rollout: usize,
    /// The fed-back prediction is a change from the last input, not a state.
    rollout_residual: bool,
    /// Fraction of the way from the fed-back prediction to the caller's input taken at every
    /// step between anchors.
    rollout_pull: f32,
    /// The input of the last step.
    input: Vec<f32>,
    /// Steps since the last reset.
    steps: usize,
}

/// [`LstmStack::rollout`]'s `every` for a stack that reads the caller's input at the first
/// step only and then runs on its own predictions.
pub const FIRST_INPUT_ONLY: usize = usize::MAX;

impl LstmStack {
    /// Chains `layers` (each layer's hidden size must equal the next one's inputs) and the head.
    pub fn new(layers: Vec<LstmLayer>, head: Dense) -> Result<Self, LearnError> {
        if layers.is_empty() {
            return Err(LearnError::Shape {
                what: "LSTM layer count".into(),
                expected: 1,
                found: 0,
            });
        }
        for (k, pair) in layers.windows(2).enumerate() {
            if pair[0].hidden() != pair[1].inputs() {
                return Err(LearnError::Shape {
                    what: format!("LSTM layer {} inputs", k + 1),
                    expected: pair[0].hidden(),
                    found: pair[1].inputs(),
                });
            }
        }
        let top = layers[layers.len() - 1].hidden();
        if head.inputs() != top {
            return Err(LearnError::Shape {
                what: "LSTM head inputs".into(),
                expected: top,
                found: head.inputs(),
            });
        }
        let out = vec![0.0; head.outputs()];
        let input = vec![0.0; layers[0].inputs()];
        Ok(Self {
            layers,
            head,
            out,
            window: 0,
            history: Vec::new(),
            filled: 0,
            oldest: 0,
            rollout: 0,
            rollout_residual: false,
            rollout_pull: 0.0,
            input,
            steps: 0,
        })
    }

    /// Runs the way a stack trained on windows of `steps` inputs (each from the zero state)
    /// was trained: every [`step`](Self::step) re-runs the last `steps` inputs (all of them,
    /// while fewer have come) from the zero state, `steps` times the work of a stateful step.
    /// 0 (the default): stateful, for a stack trained on whole episodes.
    pub fn windowed(mut self, steps: usize) -> Self {
        self.window = steps;
        self.history = vec![0.0; steps * self.inputs()];
        self.filled = 0;
        self.oldest = 0;
        self
    }

    /// Runs the way a stack trained on its own predictions was trained
    /// (`TrainConfig::rollout_steps`): [`step`](Self::step) reads its input at the first
    /// step and every `every` steps after; in between it feeds itself the first predicted
    /// state of the step before (the last input plus the predicted change when `residual`),
    /// moved the fraction `pull` of the way to the caller's input. `every` 0 or 1 (the
    /// default): every input is the caller's; [`FIRST_INPUT_ONLY`]: only the first.
    ///
    /// # Errors
    /// [`LearnError::Shape`] if the head has fewer outputs than the stack has inputs.
    pub fn rollout(mut self, every: usize, pull: f32, residual: bool) -> Result<Self, LearnError> {
        if every > 1 && self.outputs() < self.inputs() {
            return Err(LearnError::Shape {
                what: "LSTM outputs fed back as inputs".into(),
                expected: self.inputs(),
                found: self.outputs(),
            });
        }
        self.rollout = every;
        self.rollout_residual = residual;
        self.rollout_pull = pull;
        Ok(self)
    }

    /// The input the last [`step`](Self::step) ran on: the caller's, or the fed-back
    /// prediction between [`rollout`](Self::rollout) anchors.
    pub fn input(&self) -> &[f32] {
        &self.input
    }

    /// The window set by [`windowed`](Self::windowed) (0: stateful).
    pub fn window(&self) -> usize {
        self.window
    }

    /// Inputs per step.
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs()
    }

    /// Head outputs per step.
    pub fn outputs(&self) -> usize {
        self.head.outputs()
    }

    /// Bytes of weights one step reads.
    pub fn weight_bytes(&self) -> usize {
        self.layers
            .iter()
            .map(LstmLayer::weight_bytes)
            .sum::<usize>()
            + self.head.weight_bytes()
    }

    /// Multiply-adds per step.
    pub fn fma_per_step(&self) -> usize {
        self.layers
            .iter()
            .map(|l| (l.inputs() + l.hidden()) * 4 * l.hidden())
            .sum::<usize>()
            + self.head.inputs() * self.head.outputs()
    }

    /// Advances every layer by one step on `x` and returns the head's output.
    ///
    /// # Panics
    /// If `x` is shorter than [`inputs`](Self::inputs).
    pub fn step(&mut self, x: &[f32]) -> &[f32] {
        let n = self.inputs();
        if self.rollout > 1 && !self.steps.is_multiple_of(self.rollout) {
            let pull = self.rollout_pull;
            for ((i, o), x) in self.input.iter_mut().zip(&self.out).zip(x) {
                let own = if self.rollout_residual { *i + o } else { *o };
                *i = own + pull * (x - own);
            }
        } else {
            self.input.copy_from_slice(&x[..n]);
        }
        self.steps += 1;
        let x = std::mem::take(&mut self.input);
        self.step_on(&x);
        self.input = x;
        &self.out
    }

    /// [`step`](Self::step) on the input `x` it chose.
    fn step_on(&mut self, x: &[f32]) {
        if self.window == 0 {
            self.advance(x);
            return;
        }
        let n = self.inputs();
        let w = self.window;
        let slot = if self.filled < w {
            self.filled += 1;
            self.filled - 1
        } else {
            let s = self.oldest;
            self.oldest = (self.oldest + 1) % w;
            s
        };
        self.history[slot * n..(slot + 1) * n].copy_from_slice(x);
        for l in &mut self.layers {
            l.reset();
        }
        let history = std::mem::take(&mut self.history);
        for k in 0..self.filled {
            let at = (self.oldest + k) % w;
            self.advance(&history[at * n..(at + 1) * n]);
        }
        self.history = history;
    }

    /// One stateful step of every layer and the head on `x`.
    fn advance(&mut self, x: &[f32]) {
        self.layers[0].step(x);
        for k in 1..self.layers.len() {
            let (below, above) = self.layers.split_at_mut(k);
            above[0].step(&below[k - 1].h);
        }
        let top = &self.layers[self.layers.len() - 1].h;
        self.head.forward(top, 1, &mut self.out);
    }

    /// Sets every hidden and cell state to zero and forgets the window's history (start of
    /// an episode).
    pub fn reset(&mut self) {
        for l in &mut self.layers {
            l.reset();
        }
        self.filled = 0;
        self.oldest = 0;
        self.steps = 0;
    }

    /// The last output of [`step`](Self::step).
    pub fn last_output(&self) -> &[f32] {
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::RandomWeights;

    /// Straight f64 transcription of the LSTM equations.
    struct Reference {
        w_ih: Vec<f32>,
        w_hh: Vec<f32>,
        b: Vec<f32>,
        n_in: usize,
        hid: usize,
        h: Vec<f64>,
        c: Vec<f64>,
    }

    impl Reference {
        fn step(&mut self, x: &[f64]) -> Vec<f64> {
            let hn = self.hid;
            let mut z = vec![0.0f64; 4 * hn];
            for (g, zg) in z.iter_mut().enumerate() {
                let mut s = self.b[g] as f64;
                for (i, xi) in x.iter().enumerate().take(self.n_in) {
                    s += xi * self.w_ih[i * 4 * hn + g] as f64;
                }
                for i in 0..hn {
                    s += self.h[i] * self.w_hh[i * 4 * hn + g] as f64;
                }
                *zg = s;
            }
            let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
            for k in 0..hn {
                let c = sig(z[hn + k]) * self.c[k] + sig(z[k]) * z[2 * hn + k].tanh();
                self.c[k] = c;
                self.h[k] = sig(z[3 * hn + k]) * c.tanh();
            }
            self.h.clone()
        }
    }

    #[test]
    fn two_layer_stack_matches_the_equations() {
        let (n_in, hid) = (5, 7);
        let mut rw = RandomWeights::new(3);
        let mut refs = Vec::new();
        let mut layers = Vec::new();
        for l in 0..2 {
            let inputs = if l == 0 { n_in } else { hid };
            let w_ih = rw.uniform(inputs * 4 * hid, 0.5);
            let w_hh = rw.uniform(hid * 4 * hid, 0.5);
            let b = rw.uniform(4 * hid, 0.5);
            refs.push(Reference {
                w_ih: w_ih.clone(),
                w_hh: w_hh.clone(),
                b: b.clone(),
                n_in: inputs,
                hid,
                h: vec![0.0; hid],
                c: vec![0.0; hid],
            });
            layers.push(LstmLayer::new(inputs, hid, w_ih, w_hh, b).expect("shapes"));
        }
        let head_w = rw.uniform(hid * 3, 0.5);
        let head = Dense::new(hid, 3, head_w.clone(), vec![0.0; 3]).expect("shapes");
        let mut stack = LstmStack::new(layers, head).expect("shapes");
        let mut worst = 0.0f64;
        for t in 0..20 {
            let x: Vec<f32> = (0..n_in)
                .map(|i| ((t * 5 + i) as f32 * 0.3).sin())
                .collect();
            let got = stack.step(&x).to_vec();
            let mut v: Vec<f64> = x.iter().map(|&a| a as f64).collect();
            for r in refs.iter_mut() {
                v = r.step(&v);
            }
            for (o, g) in got.iter().enumerate() {
                let want: f64 = (0..hid).map(|i| v[i] * head_w[i * 3 + o] as f64).sum();
                worst = worst.max((*g as f64 - want).abs());
            }
        }
        println!("LSTM stack vs f64 equations: max abs error {worst:e} (bound 1e-5)");
        assert!(worst < 1e-5);
        stack.reset();
        let again = stack.step(&[0.0; 5]).to_vec();
        assert!(again.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn a_windowed_stack_equals_a_fresh_run_over_the_last_inputs() {
        let stack = crate::synthetic::RandomWeights::new(11).lstm(4, 6, 2, 3);
        let inputs: Vec<Vec<f32>> = (0..9)
            .map(|t| (0..4).map(|i| ((t * 4 + i) as f32 * 0.7).sin()).collect())
            .collect();
        let mut windowed = stack.clone().windowed(3);
        for t in 0..inputs.len() {
            let got = windowed.step(&inputs[t]).to_vec();
            let mut fresh = stack.clone();
            let mut want = Vec::new();
            for x in &inputs[t.saturating_sub(2)..=t] {
                want = fresh.step(x).to_vec();
            }
            assert_eq!(got, want, "step {t}");
        }
        // After a reset the window starts empty again: the first output is a fresh first step.
        windowed.reset();
        let mut fresh = stack.clone();
        assert_eq!(windowed.step(&inputs[5]), fresh.step(&inputs[5]));
    }
}
