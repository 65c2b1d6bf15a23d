//! Open-loop error of each trained network on the held-out episodes, beside "no change"
//! (persistence): a network that does not beat persistence on the joint angles is not
//! trained, whatever its loss curve says.
//!
//! Errors are mean squared errors in normalised units (z-scores of the leader data), per
//! channel, over every held-out sample. Persistence predicts the present follower state
//! `F(k)`: for the upper LSTM `F̂(k+1) = F(k)`, for a lower MLP `L̂(k+1) = F(k)`, for the
//! L-to-F MLP `F̂(k+1) = F(k)`.

use super::nets::{cube, matrix, to_vec, LstmNet, MlpNet};
use crate::error::LearnError;
use crate::kernels::Activation;
use crate::prepare::{Prepared, SampleAt};
use burn::tensor::Device;
use serde::Serialize;

/// Held-out samples evaluated per network at most (a seeded-free, evenly strided subset).
const MAX_SAMPLES: usize = 20_000;

/// One network's held-out error beside persistence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeldOutError {
    /// Network name.
    pub network: String,
    /// Held-out samples (model steps) evaluated.
    pub samples: usize,
    /// Per channel `[θ… ω… τ…]`, the network's MSE (normalised units).
    pub model: Vec<f64>,
    /// Per channel, persistence's MSE.
    pub persistence: Vec<f64>,
}

impl HeldOutError {
    fn part(v: &[f64], which: usize) -> f64 {
        let j = v.len() / 3;
        let s = &v[which * j..(which + 1) * j];
        s.iter().sum::<f64>() / j.max(1) as f64
    }

    /// Mean over joints of `[θ, ω, τ]` MSE: (network, persistence).
    pub fn by_kind(&self) -> [(f64, f64); 3] {
        [0, 1, 2].map(|k| (Self::part(&self.model, k), Self::part(&self.persistence, k)))
    }

    /// Network θ MSE over persistence θ MSE (below 1: it beats "no change").
    pub fn theta_ratio(&self) -> f64 {
        let [(m, p), _, _] = self.by_kind();
        m / p
    }

    /// Whether it beats persistence on the joint angles.
    pub fn beats_persistence(&self) -> bool {
        self.theta_ratio() < 1.0
    }
}

/// Evenly strided subset of at most [`MAX_SAMPLES`].
fn subset(at: &[SampleAt]) -> Vec<SampleAt> {
    let step = at.len().div_ceil(MAX_SAMPLES).max(1);
    at.iter().step_by(step).copied().collect()
}

/// Accumulates squared errors per channel of a prediction and of persistence (the present
/// state) against the truth, all absolute states.
struct Acc {
    model: Vec<f64>,
    none: Vec<f64>,
    n: usize,
}

impl Acc {
    fn new(d: usize) -> Acc {
        Acc {
            model: vec![0.0; d],
            none: vec![0.0; d],
            n: 0,
        }
    }

    fn add(&mut self, pred: &[f32], y: &[f32], present: &[f32]) {
        for c in 0..y.len() {
            let e = f64::from(pred[c] - y[c]);
            let p = y[c] - present[c];
            self.model[c] += e * e;
            self.none[c] += f64::from(p) * f64::from(p);
        }
        self.n += 1;
    }

    fn finish(self, network: &str) -> Option<HeldOutError> {
        (self.n > 0).then(|| {
            let n = self.n as f64;
            HeldOutError {
                network: network.to_string(),
                samples: self.n,
                model: self.model.iter().map(|v| v / n).collect(),
                persistence: self.none.iter().map(|v| v / n).collect(),
            }
        })
    }
}

/// Which batch an MLP reads.
#[derive(Debug, Clone, Copy)]
pub enum MlpKind {
    /// A lower MLP (baseline or primitive): `[F(t), F(t+D..t+nD)] → L(t+D)`.
    Lower,
    /// The L-to-F MLP: `[F(t), L(t+D)] → F(t+D)`.
    LToF,
}

/// Held-out error of an MLP over `samples` (`None` without samples).
pub fn mlp_error(
    data: &Prepared,
    net: &MlpNet,
    kind: MlpKind,
    act: Activation,
    name: &str,
    samples: &[SampleAt],
    device: &Device,
) -> Result<Option<HeldOutError>, LearnError> {
    let d = data.dim;
    let mut acc = Acc::new(d);
    for chunk in subset(samples).chunks(1024) {
        let (mut x, mut y) = (Vec::new(), Vec::new());
        let width = match kind {
            MlpKind::Lower => {
                data.lower_batch(chunk, &mut x, &mut y);
                (1 + data.horizon) * d
            }
            MlpKind::LToF => {
                data.ltof_batch(chunk, &mut x, &mut y);
                2 * d
            }
        };
        let pred = to_vec(net.forward(matrix(x.clone(), chunk.len(), width, device), act))?;
        for r in 0..chunk.len() {
            // Inputs start `[F(t), F(t+D) | L(t+D), …]`.
            let (present, next) = x[r * width..r * width + 2 * d].split_at(d);
            let (mut p, mut t) = (
                pred[r * d..(r + 1) * d].to_vec(),
                y[r * d..(r + 1) * d].to_vec(),
            );
            for v in [&mut p, &mut t] {
                match kind {
                    MlpKind::Lower => data.lower_target.to_leader(v, present, next),
                    MlpKind::LToF if data.residual_l_to_f => crate::planner::add_state(v, present),
                    MlpKind::LToF => {}
                }
            }
            acc.add(&p, &t, present);
        }
    }
    Ok(acc.finish(name))
}

/// Steps of the window at `(p, t0)` inside its episode (whole-episode windows are padded).
fn valid_steps(data: &Prepared, p: u32, t0: u32) -> usize {
    if data.whole_episodes {
        data.steps_of(p)
            .saturating_sub(t0 as usize / data.decimation.max(1))
    } else {
        data.sequence_length
    }
}

/// Held-out error of an upper LSTM's first predicted state `F̂(k+1)` over the windows
/// `samples` (padding past an episode's end left out); `outputs` is the LSTM's output width.
pub fn lstm_error(
    data: &Prepared,
    net: &LstmNet,
    outputs: usize,
    name: &str,
    samples: &[SampleAt],
    device: &Device,
) -> Result<Option<HeldOutError>, LearnError> {
    let (d, s, n) = (data.dim, data.sequence_length, data.horizon);
    let mut acc = Acc::new(d);
    for chunk in samples.chunks(16) {
        let (mut x, mut yf, mut yl) = (Vec::new(), Vec::new(), Vec::new());
        data.window_batch(chunk, &mut x, &mut yf, &mut yl);
        let pred = to_vec(net.forward(cube(x.clone(), chunk.len(), s, d, device)))?;
        for (b, &(p, t0)) in chunk.iter().enumerate() {
            let valid = valid_steps(data, p, t0);
            for k in 0..s.min(valid) {
                let row = b * s + k;
                let present = &x[row * d..(row + 1) * d];
                let mut p = pred[row * outputs..row * outputs + d].to_vec();
                let mut t = yf[row * n * d..row * n * d + d].to_vec();
                if data.residual {
                    crate::planner::add_state(&mut p, present);
                    crate::planner::add_state(&mut t, present);
                }
                acc.add(&p, &t, present);
            }
        }
    }
    Ok(acc.finish(name))
}

/// Held-out drift of an upper LSTM fed its own predictions, as in closed loop: re-anchored
/// to the recording every `every` model steps (pulled the fraction `pull` of the way to it at
/// every other step), the states it rolls to are scored against the recorded ones, beside
/// persistence holding the anchor state (standing still).
#[allow(clippy::too_many_arguments)]
pub fn lstm_rollout_error(
    data: &Prepared,
    net: &LstmNet,
    every: usize,
    pull: f32,
    name: &str,
    samples: &[SampleAt],
    device: &Device,
) -> Result<Option<HeldOutError>, LearnError> {
    let (d, s) = (data.dim, data.sequence_length);
    let every = every.max(1);
    let mut acc = Acc::new(d);
    for chunk in samples.chunks(16) {
        let (mut x, mut yf, mut yl) = (Vec::new(), Vec::new(), Vec::new());
        data.window_batch(chunk, &mut x, &mut yf, &mut yl);
        let (_, seen) = net.rollout(
            cube(x.clone(), chunk.len(), s, d, device),
            every,
            pull,
            data.residual,
        );
        let seen = to_vec(seen)?;
        for (b, &(p, t0)) in chunk.iter().enumerate() {
            let valid = valid_steps(data, p, t0);
            for k in 0..s.min(valid) {
                let row = b * s + k;
                let anchor = b * s + k - k % every;
                acc.add(
                    &seen[row * d..(row + 1) * d],
                    &x[row * d..(row + 1) * d],
                    &x[anchor * d..(anchor + 1) * d],
                );
            }
        }
    }
    Ok(acc.finish(name))
}

impl HeldOutError {
    /// One Markdown table row: network, samples, θ/ω/τ MSE beside persistence, and whether
    /// θ beats persistence.
    pub fn markdown_row(&self) -> String {
        let [t, w, q] = self.by_kind();
        format!(
            "| {} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {} |",
            self.network,
            self.samples,
            t.0,
            t.1,
            w.0,
            w.1,
            q.0,
            q.1,
            if self.beats_persistence() {
                "yes"
            } else {
                "**no**"
            }
        )
    }
}

/// The table `hpm train` prints: per network, held-out θ/ω/τ MSE beside persistence, and a
/// mark where θ does not beat it.
pub fn table(rows: &[HeldOutError]) -> String {
    let mut out = String::from(
        "held-out open-loop error (normalised MSE; persistence = no change)\n\
         network                    samples   θ model / none     ω model / none     τ model / none\n",
    );
    for r in rows {
        let [t, w, q] = r.by_kind();
        out.push_str(&format!(
            "{:<26} {:>7}   {:.4} / {:.4}    {:.4} / {:.4}    {:.4} / {:.4}{}\n",
            r.network,
            r.samples,
            t.0,
            t.1,
            w.0,
            w.1,
            q.0,
            q.1,
            if r.beats_persistence() {
                ""
            } else {
                "   ← does not beat persistence on θ"
            }
        ));
    }
    out
}
