//! Open-loop error of each trained network on the held-out episodes, beside "no change"
//! (persistence): a network that does not beat persistence on the joint angles is not
//! trained, whatever its loss curve says.
//!
//! Errors are mean squared errors in normalised units (z-scores of the leader data), per
//! channel, over every held-out sample. Persistence predicts the present follower state
//! `F(k)`: for the upper LSTM `F̂(k+1) = F(k)`, for a lower MLP `L̂(k+1) = F(k)`, for the
//! L-to-F MLP `F̂(k+1) = F(k)`.

use super::bptt::{self, FlatLstm, RunSpec};
use super::nets::{matrix, to_vec, LstmNet, MlpNet};
use crate::error::LearnError;
use crate::gripper;
use crate::kernels::Activation;
pub use crate::model::HeldOutError;
use crate::prepare::{Prepared, SampleAt};
use burn::tensor::Device;

/// Held-out samples evaluated per network at most (a seeded-free, evenly strided subset).
const MAX_SAMPLES: usize = 20_000;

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
) -> Result<Option<HeldOutError>, LearnError> {
    let (d, s, n) = (data.dim, data.sequence_length, data.horizon);
    let flat = FlatLstm::from_net(net)?;
    let mut acc = Acc::new(d);
    for chunk in samples.chunks(16) {
        let (mut x, mut yf, mut yl) = (Vec::new(), Vec::new(), Vec::new());
        data.window_batch(chunk, &mut x, &mut yf, &mut yl);
        let (pred, _) = bptt::run_windows(&flat, &RunSpec::of(data, 1, 0.0), &x, chunk.len(), s);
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

/// Runs an upper LSTM over the windows `samples` fed its own predictions, as in closed loop
/// (re-anchored to the recording every `every` model steps, pulled the fraction `pull` of the
/// way to it at every other step), and hands `visit` each window's recorded inputs, the inputs
/// the LSTM saw (both `[S, D]` rows, normalised) and its steps inside the episode.
fn rollouts(
    data: &Prepared,
    net: &LstmNet,
    every: usize,
    pull: f32,
    samples: &[SampleAt],
    mut visit: impl FnMut(&[f32], &[f32], usize),
) -> Result<(), LearnError> {
    let (d, s) = (data.dim, data.sequence_length);
    let flat = FlatLstm::from_net(net)?;
    for chunk in samples.chunks(16) {
        let (mut x, mut yf, mut yl) = (Vec::new(), Vec::new(), Vec::new());
        data.window_batch(chunk, &mut x, &mut yf, &mut yl);
        let (_, seen) = bptt::run_windows(
            &flat,
            &RunSpec::of(data, every.max(1), pull),
            &x,
            chunk.len(),
            s,
        );
        for (b, &(p, t0)) in chunk.iter().enumerate() {
            let rows = b * s * d..(b + 1) * s * d;
            visit(
                &x[rows.clone()],
                &seen[rows],
                s.min(valid_steps(data, p, t0)),
            );
        }
    }
    Ok(())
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
) -> Result<Option<HeldOutError>, LearnError> {
    let d = data.dim;
    let every = every.max(1);
    let mut acc = Acc::new(d);
    rollouts(data, net, every, pull, samples, |x, seen, valid| {
        for k in 0..valid {
            let anchor = k - k % every;
            acc.add(
                &seen[k * d..(k + 1) * d],
                &x[k * d..(k + 1) * d],
                &x[anchor * d..(anchor + 1) * d],
            );
        }
    })?;
    Ok(acc.finish(name))
}

/// How far an upper LSTM's plan, run as in closed loop (as [`lstm_rollout_error`]), is from
/// the demonstrated arm pose where the gripper acts: per held-out window, the worst over its
/// gripper events of [`gripper::pose_error_near`] (rad, largest over the joints other than
/// joint `gripper`), averaged over the windows. `period_s` is the model period. `None` when no
/// window has a gripper event.
#[allow(clippy::too_many_arguments)]
pub fn grasp_pose_error(
    data: &Prepared,
    net: &LstmNet,
    every: usize,
    pull: f32,
    gripper_joint: usize,
    period_s: f64,
    samples: &[SampleAt],
) -> Result<Option<f64>, LearnError> {
    let d = data.dim;
    let joints = d / 3;
    let arm: Vec<usize> = (0..joints).filter(|&c| c != gripper_joint).collect();
    let window = (gripper::EVENT_WINDOW_S / period_s).round() as usize;
    let (mut sum, mut windows) = (0.0, 0);
    rollouts(data, net, every, pull, samples, |x, seen, valid| {
        let (mut recorded, mut plan) = (x[..valid * d].to_vec(), seen[..valid * d].to_vec());
        data.norm.denormalise_rows(&mut recorded);
        data.norm.denormalise_rows(&mut plan);
        let angle: Vec<f32> = recorded.chunks(d).map(|r| r[gripper_joint]).collect();
        let worst = gripper::events(&angle, period_s)
            .iter()
            .map(|e| gripper::pose_error_near(&plan, &recorded, d, &arm, e.step, window))
            .fold(None, |w: Option<f32>, e| Some(w.map_or(e, |w| w.max(e))));
        if let Some(w) = worst {
            sum += f64::from(w);
            windows += 1;
        }
    })?;
    Ok((windows > 0).then(|| sum / windows as f64))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lower_target::LowerTarget;
    use crate::prepare::{prepare, Demo, Demonstrations, PrepareConfig};
    use crate::roles::Roles;
    use crate::train::nets::Init;
    use burn::module::Param;
    use burn::tensor::Tensor;

    /// Servo ticks per second and per model step of the test episodes.
    const RATE_HZ: f64 = 100.0;
    const DECIMATION: usize = 4;

    /// An arm joint moving 0 → 0.3 rad over the first second, a gripper (joint 1) closing
    /// from 1.0 to 0.5 rad over 0.2 s from 2 s on; 4 s at `RATE_HZ`, ω and τ zero.
    fn episode(e: usize) -> Demo {
        let follower: Vec<f32> = (0..400)
            .flat_map(|t| {
                let s = t as f32 / RATE_HZ as f32;
                let arm = 0.3 * s.min(1.0);
                let grip = 1.0 - 2.5 * (s - 2.0).clamp(0.0, 0.2);
                [arm, grip, 0.0, 0.0, 0.0, 0.0]
            })
            .collect();
        Demo {
            episode: e,
            task: "pick".into(),
            leader: follower.clone(),
            follower,
        }
    }

    #[test]
    fn a_plan_that_stands_still_misses_the_grasp_pose_by_as_far_as_the_arm_moved() {
        let data = Demonstrations {
            robot: "test-arm".into(),
            joint_names: vec!["joint1".into(), "gripper".into()],
            servo_rate_hz: RATE_HZ,
            dataset_hash: "h".into(),
            demos: (0..5).map(episode).collect(),
        };
        let cfg = PrepareConfig {
            decimation: DECIMATION,
            horizon: 1,
            sequence_length: 0,
            residual: true,
            residual_l_to_f: true,
            lower_target: LowerTarget::Leader,
            std_floor: 0.05,
            validation_fraction: 0.2,
            primitives_per_demo: 2,
            segment_jitter: 0.1,
            segment_overlap: 0.25,
            limit_margin: 0.1,
            seed: 1,
            normaliser: None,
        };
        let prepared = prepare(&data, &Roles::every(5), &cfg).expect("valid data");
        assert!(!prepared.windows.1.is_empty(), "an episode is held out");
        let device = Device::flex();
        let mut net = LstmNet::new(6, 8, 1, 6, &mut Init::new(2), &device);
        // A zero head predicts no change: the plan holds the first state (arm at 0 rad).
        net.head.weight = Param::from_tensor(Tensor::zeros([8, 6], &device));
        net.head.bias = Some(Param::from_tensor(Tensor::zeros([6], &device)));
        let period_s = DECIMATION as f64 / RATE_HZ;
        let e = grasp_pose_error(&prepared, &net, 1000, 0.0, 1, period_s, &prepared.windows.1)
            .expect("runs")
            .expect("the gripper closes in every held-out window");
        // At the grasp (2 s) the arm is at 0.3 rad, and the plan holds the arm where its
        // window started (tick t0 of the decimation phase, 0.003 rad per tick); the gripper's
        // own 0.5 rad is not counted.
        let w = &prepared.windows.1;
        let expected = w
            .iter()
            .map(|&(_, t0)| 0.3 - 0.003 * t0 as f64)
            .sum::<f64>()
            / w.len() as f64;
        assert!(
            (e - expected).abs() < 1e-4,
            "grasp-pose error {e}, expected {expected}"
        );
        assert!(
            expected < 0.3 && expected > 0.29,
            "every phase is held out: {w:?}"
        );
    }
}
