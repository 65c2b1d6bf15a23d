//! Sampling-based (MC-MPC) and playback-based planners.
//!
//! Each update: every primitive computes its `L̂(k+1)` once; `S` samples per primitive are that
//! output plus seeded Gaussian noise (noise after the network: `P` forwards, not `P·S`); the
//! L-to-F MLP maps `[F(k), sample]` to a predicted `F(k+1)` for all `P·S` samples in one batch;
//! the cost `α·MSE(θ) + β·MSE(ω) + γ·MSE(τ)` against the target `F(k+1)` — the upper LSTM's
//! prediction (sampling) or the recorded demonstration (playback) — is turned into weights by
//! [`weigh_samples`]; the command is the weighted mean of the samples.

use super::baseline::{expect, upper_horizon};
use super::config::SamplingConfig;
use super::guard::{OutputGuard, OutputLimits, PlannerStats};
use super::helper::{Helper, ROW_ALIGN};
use super::weighting::{weigh_samples, WeightOutcome};
use super::{Planner, Proportions};
use crate::error::{LearnError, PlanError};
use crate::kernels::{LstmStack, Mlp};
use crate::lower_target::LowerTarget;
use crate::normalise::Normaliser;
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::time::Instant;

/// Wall-clock time of each phase of the last update, seconds (for benchmarks; measuring costs
/// six clock reads per update).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTimes {
    /// Normalising `F(k)` and the plan: the upper LSTM step (sampling) or the playback lookup.
    pub plan: f64,
    /// The primitive bank: every lower MLP once.
    pub primitives: f64,
    /// Noise: the `P·S` samples and the L-to-F input rows.
    pub noise: f64,
    /// The L-to-F MLP over all samples (one batch).
    pub l_to_f: f64,
    /// Costs, weights and the weighted command.
    pub weighting: f64,
}

/// Where the target follower state comes from.
#[derive(Debug, Clone)]
enum Target {
    /// The upper LSTM's `F̂(k+1..k+n)`.
    Upper(Box<LstmStack>),
    /// A recorded follower trajectory (normalised, `[len × D]`) aligned by time index.
    Playback {
        rows: Vec<f32>,
        len: usize,
        next: usize,
    },
}

/// MC-MPC over motion primitives; see the module documentation.
#[derive(Debug, Clone)]
pub struct SamplingPlanner {
    target: Target,
    horizon: usize,
    primitives: Vec<Mlp>,
    l_to_f: Mlp,
    norm: Normaliser,
    guard: OutputGuard,
    config: SamplingConfig,
    rng: Xoshiro256PlusPlus,
    lower_in: Vec<f32>,
    prim_out: Vec<f32>,
    samples: Vec<f32>,
    ltof_in: Vec<f32>,
    ltof_out: Vec<f32>,
    costs: Vec<f32>,
    weights: Vec<f32>,
    order: Vec<u32>,
    proportions: Vec<f32>,
    out_norm: Vec<f32>,
    last_outcome: WeightOutcome,
    phases: PhaseTimes,
    residual: bool,
    lower_target: LowerTarget,
    residual_l_to_f: bool,
    /// A second core's worker ([`Self::with_helper`]).
    helper: Option<Helper>,
}

impl SamplingPlanner {
    /// Sampling-based planner: the target is the upper LSTM's prediction
    /// (`upper: D → n·D`). Primitives are `D + n·D → D`; `l_to_f` is `2D → D` with
    /// `max_batch ≥ P·S`.
    pub fn sampling(
        upper: LstmStack,
        primitives: Vec<Mlp>,
        l_to_f: Mlp,
        norm: Normaliser,
        limits: OutputLimits,
        config: SamplingConfig,
    ) -> Result<Self, LearnError> {
        let horizon = upper_horizon(&upper, norm.dim(), 0)?;
        Self::build(
            Target::Upper(Box::new(upper)),
            horizon,
            primitives,
            l_to_f,
            norm,
            limits,
            config,
        )
    }

    /// Playback-based planner: the target is `trajectory`, a recorded follower trajectory at the
    /// model period (`[len × D]`, physical units), step `k` of the run aligned with row `k`.
    /// `horizon` is the `n` the primitives were trained with.
    #[allow(clippy::too_many_arguments)]
    pub fn playback(
        trajectory: &[f32],
        horizon: usize,
        primitives: Vec<Mlp>,
        l_to_f: Mlp,
        norm: Normaliser,
        limits: OutputLimits,
        config: SamplingConfig,
    ) -> Result<Self, LearnError> {
        let d = norm.dim();
        let rows = super::normalised_trajectory(trajectory, &norm, "playback trajectory")?;
        let len = rows.len() / d;
        Self::build(
            Target::Playback { rows, len, next: 0 },
            horizon,
            primitives,
            l_to_f,
            norm,
            limits,
            config,
        )
    }

    fn build(
        target: Target,
        horizon: usize,
        primitives: Vec<Mlp>,
        l_to_f: Mlp,
        norm: Normaliser,
        limits: OutputLimits,
        config: SamplingConfig,
    ) -> Result<Self, LearnError> {
        config.validate()?;
        let d = norm.dim();
        let p = primitives.len();
        if p == 0 || horizon == 0 {
            return Err(LearnError::Shape {
                what: "primitive count and horizon".into(),
                expected: 1,
                found: 0,
            });
        }
        for (k, m) in primitives.iter().enumerate() {
            expect(
                &format!("primitive {k} inputs"),
                d + horizon * d,
                m.inputs(),
            )?;
            expect(&format!("primitive {k} outputs"), d, m.outputs())?;
        }
        expect("L-to-F inputs", 2 * d, l_to_f.inputs())?;
        expect("L-to-F outputs", d, l_to_f.outputs())?;
        expect("output limits", d, limits.dim())?;
        let primitives: Vec<Mlp> = primitives
            .into_iter()
            .map(|m| m.with_precision(config.primitive_precision))
            .collect();
        let l_to_f = l_to_f.with_precision(config.l_to_f_precision);
        let n = p * config.samples_per_primitive;
        if l_to_f.max_batch() < n {
            return Err(LearnError::Shape {
                what: "L-to-F max batch (primitives × samples)".into(),
                expected: n,
                found: l_to_f.max_batch(),
            });
        }
        Ok(Self {
            target,
            horizon,
            rng: Xoshiro256PlusPlus::seed_from_u64(config.seed),
            lower_in: vec![0.0; d + horizon * d],
            prim_out: vec![0.0; p * d],
            samples: vec![0.0; n * d],
            ltof_in: vec![0.0; n * 2 * d],
            ltof_out: vec![0.0; n * d],
            costs: vec![0.0; n],
            weights: vec![0.0; n],
            order: vec![0; n],
            proportions: vec![0.0; p],
            out_norm: vec![0.0; d],
            guard: OutputGuard::new(limits),
            last_outcome: WeightOutcome::NoFiniteCost,
            phases: PhaseTimes::default(),
            residual: false,
            lower_target: LowerTarget::Leader,
            residual_l_to_f: false,
            helper: None,
            primitives,
            l_to_f,
            norm,
            config,
        })
    }

    /// The same planner with a persistent worker thread on a second core: the second half of
    /// the primitive bank and of the L-to-F batch run there while this thread runs the first
    /// halves. The commands are bit-identical to one thread's.
    pub fn with_helper(mut self) -> Self {
        let p = self.primitives.len();
        if p >= 2 {
            let d = self.norm.dim();
            let n = p * self.config.samples_per_primitive;
            let half = self.primitives[p - p / 2..].to_vec();
            self.helper = Some(Helper::spawn(
                half,
                self.l_to_f.clone(),
                d,
                self.lower_in.len(),
                n,
            ));
        }
        self
    }

    /// [`Self::with_helper`] if `helper`.
    pub fn with_helper_if(self, helper: bool) -> Self {
        if helper {
            self.with_helper()
        } else {
            self
        }
    }

    /// Residual networks (see [`crate::model::Manifest::residual`] and
    /// [`crate::model::Manifest::lower_target`]): the upper LSTM's plan is a change from
    /// `F(k)`, every primitive outputs what `lower_target` says.
    pub fn with_residual(mut self, residual: bool, lower_target: LowerTarget) -> Self {
        self.residual = residual;
        self.lower_target = lower_target;
        self
    }

    /// The L-to-F MLP predicts `F(k+1) − F(k)` ([`crate::model::Manifest::residual_l_to_f`]).
    pub fn with_residual_l_to_f(mut self, residual: bool) -> Self {
        self.residual_l_to_f = residual;
        self
    }

    /// The settings in use.
    pub fn config(&self) -> &SamplingConfig {
        &self.config
    }

    /// How the last update's samples were weighted.
    pub fn last_outcome(&self) -> WeightOutcome {
        self.last_outcome
    }

    /// Time spent in each phase of the last update.
    pub fn last_phase_times(&self) -> PhaseTimes {
        self.phases
    }

    /// Per-sample weights of the last update (`P·S`, primitive-major).
    pub fn sample_weights(&self) -> &[f32] {
        &self.weights
    }

    /// Per-sample costs of the last update (`P·S`, primitive-major).
    pub fn sample_costs(&self) -> &[f32] {
        &self.costs
    }

    /// Horizon `n` of the plan fed to the primitives.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Fills `lower_in[D..]` with the plan `F̂(k+1..k+n)`; its first state is the cost target.
    fn plan(&mut self) {
        let d = self.norm.dim();
        let (f, plan) = self.lower_in.split_at_mut(d);
        match &mut self.target {
            Target::Upper(lstm) => {
                plan.copy_from_slice(lstm.step(f));
                if self.residual {
                    super::add_state(plan, lstm.input());
                }
            }
            Target::Playback { rows, len, next } => {
                let k = *next;
                for (step, dst) in plan.chunks_exact_mut(d).enumerate() {
                    let row = (k + 1 + step).min(*len - 1);
                    dst.copy_from_slice(&rows[row * d..(row + 1) * d]);
                }
                *next = k + 1;
            }
        }
    }
}

impl Planner for SamplingPlanner {
    fn name(&self) -> &'static str {
        match self.target {
            Target::Upper(_) => "sampling",
            Target::Playback { .. } => "playback",
        }
    }

    fn state_dim(&self) -> usize {
        self.norm.dim()
    }

    fn primitive_count(&self) -> usize {
        self.primitives.len()
    }

    fn update(
        &mut self,
        follower: &[f32],
        out_leader: &mut [f32],
    ) -> Result<Proportions<'_>, PlanError> {
        self.guard.check_input(follower, out_leader)?;
        let d = self.norm.dim();
        let j = d / 3;
        let s_per = self.config.samples_per_primitive;
        let t0 = Instant::now();
        self.norm.normalise(follower, &mut self.lower_in[..d]);
        self.plan();
        let t1 = Instant::now();

        // 1. Each primitive once (the second half on the helper, if there is one).
        let p = self.primitives.len();
        let here = p - self.helper.as_ref().map_or(0, Helper::primitives);
        if let Some(h) = &self.helper {
            h.start_primitives(&self.lower_in);
        }
        for (mlp, out) in self.primitives[..here]
            .iter_mut()
            .zip(self.prim_out.chunks_exact_mut(d))
        {
            mlp.forward(&self.lower_in, 1, out);
        }
        if let Some(h) = &self.helper {
            h.finish_primitives(&mut self.prim_out[here * d..]);
        }
        let (f, plan) = self.lower_in.split_at(d);
        for out in self.prim_out.chunks_exact_mut(d) {
            self.lower_target.to_leader(out, f, &plan[..d]);
        }

        let t2 = Instant::now();

        // 2. Samples = primitive output + noise, and the L-to-F batch `[F(k), sample]`.
        let sigma = self.config.noise_std;
        let f = &self.lower_in[..d];
        for (p, base) in self.prim_out.chunks_exact(d).enumerate() {
            for s in 0..s_per {
                let r = p * s_per + s;
                let sample = &mut self.samples[r * d..(r + 1) * d];
                let noisy = !(s == 0 && self.config.include_noise_free);
                for (x, b) in sample.iter_mut().zip(base) {
                    let e: f32 = if noisy {
                        StandardNormal.sample(&mut self.rng)
                    } else {
                        0.0
                    };
                    *x = b + sigma * e;
                }
                let row = &mut self.ltof_in[r * 2 * d..(r + 1) * 2 * d];
                row[..d].copy_from_slice(f);
                row[d..].copy_from_slice(sample);
            }
        }
        let n = p * s_per;
        let t3 = Instant::now();
        // The helper's rows start on a multiple of `ROW_ALIGN`, so every row sits in the same
        // kernel row block as on one thread.
        // This thread starts at once and takes the larger part.
        let mine = match &self.helper {
            Some(_) => ((n / 2).div_ceil(ROW_ALIGN) * ROW_ALIGN).min(n),
            None => n,
        };
        if let Some(h) = self.helper.as_ref().filter(|_| mine < n) {
            h.start_l_to_f(&self.ltof_in[mine * 2 * d..n * 2 * d]);
        }
        self.l_to_f.forward(
            &self.ltof_in[..mine * 2 * d],
            mine,
            &mut self.ltof_out[..mine * d],
        );
        if let Some(h) = self.helper.as_ref().filter(|_| mine < n) {
            h.finish_l_to_f(&mut self.ltof_out[mine * d..n * d]);
        }
        if self.residual_l_to_f {
            super::add_state(&mut self.ltof_out[..n * d], &self.lower_in[..d]);
        }
        let t4 = Instant::now();

        // 3. Costs against the target F(k+1) (the plan's first state).
        let target = &self.lower_in[d..2 * d];
        let (a, b, g) = (self.config.alpha, self.config.beta, self.config.gamma);
        let inv_j = 1.0 / j.max(1) as f32;
        for (cost, pred) in self.costs.iter_mut().zip(self.ltof_out.chunks_exact(d)) {
            let mut sq = [0.0f32; 3];
            for (c, (x, t)) in pred.iter().zip(target).enumerate() {
                let e = x - t;
                sq[(c / j.max(1)).min(2)] += e * e;
            }
            *cost = (a * sq[0] + b * sq[1] + g * sq[2]) * inv_j;
        }

        // 4. Weights and the command.
        let outcome = weigh_samples(
            &self.costs,
            self.config.top_m,
            self.config.temperature,
            &mut self.order,
            &mut self.weights,
        );
        self.last_outcome = outcome;
        self.out_norm.fill(0.0);
        match outcome {
            WeightOutcome::NoFiniteCost => {
                // No sample could be judged: use the primitives' plain average.
                self.guard.stats.no_finite_cost += 1;
                let u = 1.0 / self.primitives.len() as f32;
                self.proportions.fill(u);
                for base in self.prim_out.chunks_exact(d) {
                    for (o, v) in self.out_norm.iter_mut().zip(base) {
                        *o += u * v;
                    }
                }
            }
            _ => {
                self.proportions.fill(0.0);
                for (r, (&w, sample)) in self
                    .weights
                    .iter()
                    .zip(self.samples.chunks_exact(d))
                    .enumerate()
                {
                    if w > 0.0 {
                        self.proportions[r / s_per] += w;
                        for (o, v) in self.out_norm.iter_mut().zip(sample) {
                            *o += w * v;
                        }
                    }
                }
            }
        }
        self.guard
            .finish(&self.out_norm, &self.norm, follower, out_leader);
        let t5 = Instant::now();
        self.phases = PhaseTimes {
            plan: (t1 - t0).as_secs_f64(),
            primitives: (t2 - t1).as_secs_f64(),
            noise: (t3 - t2).as_secs_f64(),
            l_to_f: (t4 - t3).as_secs_f64(),
            weighting: (t5 - t4).as_secs_f64(),
        };
        Ok(Proportions {
            primitives: &self.proportions,
        })
    }

    fn reset(&mut self) {
        match &mut self.target {
            Target::Upper(lstm) => lstm.reset(),
            Target::Playback { next, .. } => *next = 0,
        }
        self.guard.reset();
    }

    fn stats(&self) -> PlannerStats {
        self.guard.stats
    }
}
