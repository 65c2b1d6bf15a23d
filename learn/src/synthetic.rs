//! Networks with seeded random weights, for tests and benchmarks at any size (no training).

use crate::kernels::{Activation, Dense, LstmLayer, LstmStack, Mlp, Precision};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Seeded source of Glorot-uniform-like weights.
#[derive(Debug, Clone)]
pub struct RandomWeights {
    rng: Xoshiro256PlusPlus,
}

impl RandomWeights {
    /// Same seed ⇒ same networks.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
        }
    }

    /// Uniform in `[-scale, scale]`.
    pub fn uniform(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n)
            .map(|_| {
                let u = (self.rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32;
                (2.0 * u - 1.0) * scale
            })
            .collect()
    }

    /// A dense layer with weights scaled by `sqrt(6 / (in + out))`.
    pub fn dense(&mut self, inputs: usize, outputs: usize) -> Dense {
        let scale = (6.0 / (inputs + outputs) as f32).sqrt();
        let w = self.uniform(inputs * outputs, scale);
        let b = self.uniform(outputs, 0.1);
        match Dense::new(inputs, outputs, w, b) {
            Ok(d) => d,
            Err(e) => unreachable!("sizes are consistent by construction: {e}"),
        }
    }

    /// An MLP `inputs → width (× layers−1 dense layers) → outputs`; `layers` counts dense
    /// layers (≥ 1).
    pub fn mlp(
        &mut self,
        inputs: usize,
        width: usize,
        layers: usize,
        outputs: usize,
        max_batch: usize,
    ) -> Mlp {
        let layers = layers.max(1);
        let mut dense = Vec::with_capacity(layers);
        let mut n_in = inputs;
        for k in 0..layers {
            let n_out = if k + 1 == layers { outputs } else { width };
            dense.push(self.dense(n_in, n_out));
            n_in = n_out;
        }
        match Mlp::new(dense, Activation::Relu, max_batch) {
            Ok(m) => m,
            Err(e) => unreachable!("sizes are consistent by construction: {e}"),
        }
    }

    /// A stacked LSTM `inputs → hidden (× layers) → head outputs`.
    pub fn lstm(
        &mut self,
        inputs: usize,
        hidden: usize,
        layers: usize,
        outputs: usize,
    ) -> LstmStack {
        let mut stack = Vec::with_capacity(layers.max(1));
        let mut n_in = inputs;
        let scale = 1.0 / (hidden as f32).sqrt();
        for _ in 0..layers.max(1) {
            let w_ih = self.uniform(n_in * 4 * hidden, scale);
            let w_hh = self.uniform(hidden * 4 * hidden, scale);
            let b = self.uniform(4 * hidden, scale);
            match LstmLayer::new(n_in, hidden, w_ih, w_hh, b) {
                Ok(l) => stack.push(l),
                Err(e) => unreachable!("sizes are consistent by construction: {e}"),
            }
            n_in = hidden;
        }
        let head = self.dense(hidden, outputs);
        match LstmStack::new(stack, head) {
            Ok(s) => s,
            Err(e) => unreachable!("sizes are consistent by construction: {e}"),
        }
    }
}

/// Network sizes of a planner built from random weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sizes {
    /// Active joints J (states have 3·J channels).
    pub joints: usize,
    /// Prediction horizon n of the upper layer.
    pub horizon: usize,
    /// Number of motion primitives P.
    pub primitives: usize,
    /// Upper LSTM layers.
    pub upper_layers: usize,
    /// Upper LSTM hidden size.
    pub upper_hidden: usize,
    /// Dense layers per lower MLP.
    pub lower_layers: usize,
    /// Width of a lower MLP's hidden layers.
    pub lower_width: usize,
    /// Dense layers of the L-to-F MLP.
    pub ltof_layers: usize,
    /// Width of the L-to-F MLP's hidden layers.
    pub ltof_width: usize,
}

impl Sizes {
    /// The paper's sizes with 7 joints and 50 primitives, at the paper preset's horizon
    /// (`TrainConfig::paper().horizon`, 4 model steps).
    pub fn paper() -> Self {
        Self {
            joints: 7,
            horizon: 4,
            primitives: 50,
            upper_layers: 10,
            upper_hidden: 80,
            lower_layers: 8,
            lower_width: 200,
            ltof_layers: 10,
            ltof_width: 80,
        }
    }

    /// Small sizes for fast tests.
    pub fn tiny() -> Self {
        Self {
            joints: 2,
            horizon: 2,
            primitives: 4,
            upper_layers: 2,
            upper_hidden: 8,
            lower_layers: 3,
            lower_width: 16,
            ltof_layers: 3,
            ltof_width: 12,
        }
    }

    /// State channels 3·J.
    pub fn dim(&self) -> usize {
        3 * self.joints
    }
}

use crate::normalise::Normaliser;
use crate::planner::{
    BaselinePlanner, LearningPlanner, OutputLimits, SamplingConfig, SamplingPlanner,
};

impl RandomWeights {
    fn primitives(&mut self, s: &Sizes) -> Vec<Mlp> {
        let d = s.dim();
        (0..s.primitives)
            .map(|_| self.mlp(d + s.horizon * d, s.lower_width, s.lower_layers, d, 1))
            .collect()
    }

    /// A baseline planner of size `s`.
    pub fn baseline(&mut self, s: &Sizes, limits: OutputLimits) -> BaselinePlanner {
        let d = s.dim();
        let upper = self.lstm(d, s.upper_hidden, s.upper_layers, s.horizon * d);
        let lower = self.mlp(d + s.horizon * d, s.lower_width, s.lower_layers, d, 1);
        match BaselinePlanner::new(upper, lower, Normaliser::identity(d), limits) {
            Ok(p) => p,
            Err(e) => unreachable!("sizes are consistent by construction: {e}"),
        }
    }

    /// A learning-based planner of size `s` (f32 weights).
    pub fn learning(&mut self, s: &Sizes, limits: OutputLimits) -> LearningPlanner {
        self.learning_in(s, limits, Precision::F32)
    }

    /// A learning-based planner of size `s` whose primitive bank is stored in `precision`.
    pub fn learning_in(
        &mut self,
        s: &Sizes,
        limits: OutputLimits,
        precision: Precision,
    ) -> LearningPlanner {
        let d = s.dim();
        let upper = self.lstm(
            d,
            s.upper_hidden,
            s.upper_layers,
            s.horizon * d + s.primitives,
        );
        let prims = self
            .primitives(s)
            .into_iter()
            .map(|m| m.with_precision(precision))
            .collect();
        match LearningPlanner::new(upper, prims, Normaliser::identity(d), limits) {
            Ok(p) => p,
            Err(e) => unreachable!("sizes are consistent by construction: {e}"),
        }
    }

    /// A sampling-based planner of size `s`.
    pub fn sampling(
        &mut self,
        s: &Sizes,
        limits: OutputLimits,
        config: SamplingConfig,
    ) -> Result<SamplingPlanner, crate::LearnError> {
        let d = s.dim();
        let upper = self.lstm(d, s.upper_hidden, s.upper_layers, s.horizon * d);
        let prims = self.primitives(s);
        let n = s.primitives * config.samples_per_primitive;
        let ltof = self.mlp(2 * d, s.ltof_width, s.ltof_layers, d, n);
        SamplingPlanner::sampling(upper, prims, ltof, Normaliser::identity(d), limits, config)
    }

    /// A playback-based planner of size `s` following `trajectory` (`[len × 3J]`).
    pub fn playback(
        &mut self,
        s: &Sizes,
        trajectory: &[f32],
        limits: OutputLimits,
        config: SamplingConfig,
    ) -> Result<SamplingPlanner, crate::LearnError> {
        let d = s.dim();
        let prims = self.primitives(s);
        let n = s.primitives * config.samples_per_primitive;
        let ltof = self.mlp(2 * d, s.ltof_width, s.ltof_layers, d, n);
        SamplingPlanner::playback(
            trajectory,
            s.horizon,
            prims,
            ltof,
            Normaliser::identity(d),
            limits,
            config,
        )
    }
}

use crate::prepare::{Demo, Demonstrations};

/// Synthetic demonstrations of a two-joint arm at 1 kHz: the follower lags the leader by
/// 0.02 rad of phase and feels a spring-like reaction torque. Episode `e` is phase-shifted by 0.3·e rad.
/// Every episode's task is `synthetic`.
pub fn demonstrations(episodes: usize, ticks: usize) -> Demonstrations {
    let tasks = vec!["synthetic"; episodes];
    demonstrations_of_tasks(&tasks, ticks)
}

/// As [`demonstrations`], one episode per entry of `tasks` with that task name; the motion's
/// frequencies depend on the task (the k-th distinct task in order of first appearance runs
/// `1 + 0.25·k` times faster), so different tasks are different motions.
pub fn demonstrations_of_tasks(tasks: &[&str], ticks: usize) -> Demonstrations {
    let j = 2;
    let mut seen: Vec<&str> = Vec::new();
    let demos = tasks
        .iter()
        .enumerate()
        .map(|(e, &task)| {
            let k = seen.iter().position(|t| *t == task).unwrap_or_else(|| {
                seen.push(task);
                seen.len() - 1
            });
            let speed = 1.0 + 0.25 * k as f32;
            let (w1, w2) = (2.0 * speed, 3.0 * speed);
            let mut follower = Vec::with_capacity(ticks * 3 * j);
            let mut leader = Vec::with_capacity(ticks * 3 * j);
            for t in 0..ticks {
                let s = t as f32 / 1000.0;
                let phase = e as f32 * 0.3;
                let lt = [(s * w1 + phase).sin(), 0.5 * (s * w2 + phase).cos()];
                let lw = [
                    w1 * (s * w1 + phase).cos(),
                    -0.5 * w2 * (s * w2 + phase).sin(),
                ];
                let d = 0.02;
                let ft = [(s * w1 - d + phase).sin(), 0.5 * (s * w2 - d + phase).cos()];
                let fw = [
                    w1 * (s * w1 - d + phase).cos(),
                    -0.5 * w2 * (s * w2 - d + phase).sin(),
                ];
                let tau = [0.3 * ft[0], -0.2 * ft[1]];
                leader.extend_from_slice(&[lt[0], lt[1], lw[0], lw[1], -tau[0], -tau[1]]);
                follower.extend_from_slice(&[ft[0], ft[1], fw[0], fw[1], tau[0], tau[1]]);
            }
            Demo {
                episode: e,
                task: task.to_string(),
                follower,
                leader,
            }
        })
        .collect();
    Demonstrations {
        robot: "test-arm".into(),
        joint_names: vec!["j1".into(), "j2".into()],
        servo_rate_hz: 1000.0,
        dataset_hash: "synthetic".into(),
        demos,
    }
}
