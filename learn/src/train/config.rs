//! Training configuration: every size and setting is a field; `paper()` and `quick()` presets.

use crate::kernels::Activation;
use serde::{Deserialize, Serialize};

/// Size of a stacked LSTM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LstmSize {
    /// Stacked layers.
    pub layers: usize,
    /// Hidden units per layer.
    pub hidden: usize,
}

/// Size of an MLP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MlpSize {
    /// Dense layers in total (input and output layers included).
    pub layers: usize,
    /// Width of the hidden layers.
    pub width: usize,
}

/// How the kept epoch of an upper LSTM is chosen (and when its training stops early).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UpperSelection {
    /// Lowest validation loss: the training objective on the held-out windows.
    ValidationLoss,
    /// Lowest joint-angle error on the held-out episodes run the way the model runs in closed
    /// loop: from the episode's first state on the LSTM's own predictions, reading the
    /// recorded state only at the run anchors ([`TrainConfig::run_anchor_steps`]).
    AsRun,
    /// Lowest arm-pose error of that as-run plan where the held-out episodes' gripper starts
    /// to close or open (see [`crate::gripper`] and
    /// [`super::held_out::grasp_pose_error`]): the moments a plan a few centimetres off misses
    /// the object. Falls back to [`UpperSelection::AsRun`] when the robot has no joint named
    /// [`crate::gripper::GRIPPER_JOINT`] or no held-out episode has a gripper event.
    GraspPose,
}

/// Everything `train` needs to know besides the data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    /// Name of the preset this started from (informational).
    pub preset: String,
    /// Model period in seconds; the decimation is `round(servo rate × period)`.
    pub model_period_s: f64,
    /// Upper-layer prediction horizon n (model steps).
    pub horizon: usize,
    /// LSTM training window, model steps; 0: whole episodes from their first tick (the LSTM
    /// is trained from its zero state through the whole task, exactly as it runs).
    pub sequence_length: usize,
    /// The upper LSTM predicts changes from the present follower state (see
    /// [`crate::model::Manifest::residual`]).
    pub residual: bool,
    /// The L-to-F MLP predicts `F(k+1) − F(k)` instead of `F(k+1)`.
    pub residual_l_to_f: bool,
    /// What the lower MLPs (baseline, primitives) predict: `leader` (`L(k+1)`),
    /// `from_follower` (`L(k+1) − F(k)`) or `from_plan` (`L(k+1) − F̂(k+1)`).
    pub lower_target: crate::lower_target::LowerTarget,
    /// Normalisation std floor, physical units: a channel whose std is below it is scaled by
    /// it instead, so channels that barely move are not blown up into noise (public lab code
    /// uses 1, which leaves joint angles unscaled). A task model takes its library's.
    pub std_floor: f32,
    /// Std of Gaussian noise added to normalised network inputs during training.
    pub input_noise: f32,
    /// Std, rad, of an offset added to the gripper angle of the plan in the baseline lower
    /// MLP's training inputs (the follower state and the target leader command stay as
    /// recorded). A grasped object, not the plan, sets where the fingers stop, and an execution
    /// object of another size stops them elsewhere than the plan says: with it the network
    /// learns the demonstrated leader command from the follower's own gripper angle and
    /// torque rather than from the plan's angle. 0: off; no effect without a joint named
    /// [`crate::gripper::GRIPPER_JOINT`].
    pub plan_gripper_noise: f32,
    /// Upper LSTMs train on their own predictions, as they run in closed loop: the recorded
    /// state is read every `rollout_steps` model steps and in between the LSTM is fed the
    /// state it predicted; the loss also scores the drift. 0 or 1: teacher forcing (every
    /// input recorded).
    pub rollout_steps: usize,
    /// Between those anchors, the fraction of the way from its own predicted state to the
    /// recorded (in closed loop: the follower's) state the LSTM's input moves at every step.
    pub rollout_pull: f32,
    /// How a model trained with `rollout_steps` runs: its upper LSTMs read the follower state
    /// at the first step and every this many model steps after, in between they run on their
    /// own plan (manifest `upper_run_anchor`). 0: at the first step only.
    pub run_anchor_steps: usize,
    /// How the kept epoch of each upper LSTM is chosen (by [`UpperSelection::AsRun`],
    /// training also goes on while the validation loss still falls).
    pub upper_selection: UpperSelection,
    /// Upper-LSTM training runs, each from its own initial weights: the model keeps the run
    /// whose kept epoch scored best (by [`UpperSelection`]); 1: one run.
    pub upper_restarts: usize,
    /// Every network is scored, kept and exported with its weights averaged (exponential
    /// moving average) over about this many of its last training batches; 0: the raw weights
    /// of the epoch's last batch.
    pub weight_average_batches: usize,
    /// Fraction of each task's episodes held out for validation (whole episodes, see
    /// [`crate::prepare`]).
    pub validation_fraction: f64,
    /// Motion primitives cut from each demonstration.
    pub primitives_per_demo: usize,
    /// Segment length jitter (0.1 → 0.9–1.1 × 1/K of the demonstration, before the overlap).
    pub segment_jitter: f64,
    /// Segments are lengthened by this fraction so that neighbours overlap and every tick is
    /// in some segment (needs `> jitter / (1 − jitter)`).
    pub segment_overlap: f64,
    /// Command limits extend the leader data's range by this fraction on each side.
    pub limit_margin: f32,
    /// Hidden-layer activation of every MLP.
    pub activation: Activation,
    /// Upper LSTM size.
    pub upper: LstmSize,
    /// Lower MLP size (baseline and every primitive).
    pub lower: MlpSize,
    /// L-to-F MLP size.
    pub l_to_f: MlpSize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Samples (or LSTM windows) per batch.
    pub batch_size: usize,
    /// Batches per epoch (drawn without replacement from a seeded shuffle).
    pub batches_per_epoch: usize,
    /// Upper bound on epochs per network.
    pub max_epochs: usize,
    /// Upper bound on epochs of a network with no held-out data (e.g. a primitive whose task
    /// has one demonstration): nothing can stop it early, and its training loss keeps falling
    /// long after it stops generalising.
    pub max_epochs_unvalidated: usize,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    /// Validation batches per evaluation (a fixed seeded subset).
    pub validation_batches: usize,
    /// Also train the learning-based model (upper LSTM with proportion head).
    pub train_learning_based: bool,
    /// Train only on episodes whose recorded outcome is one of these (empty: every episode).
    pub outcomes: Vec<String>,
    /// Task the model is for (a dataset task name, e.g. `validation-two-object`). Its episodes
    /// train the upper LSTM, the baseline's lower MLP and the learning-based upper LSTM, and
    /// the first one is the stored playback reference. Empty: every episode serves every role.
    pub target_task: String,
    /// Tasks whose episodes are cut into motion primitives. Empty: every task but
    /// `target_task` (every task when `target_task` is empty too).
    pub primitive_tasks: Vec<String>,
    /// Primitives the learning-based model's proportion head weighs, evenly spread over the
    /// primitive table (the paper used 30 of 50). 0: all of them.
    pub learning_primitives: usize,
    /// The learning-based model's proportion loss (the weighted primitives against the
    /// leader) scores every this many model steps of a window, from an offset drawn per
    /// batch (validation: from step 0); its plan loss scores every step. 1: every step.
    pub proportion_stride: usize,
    /// An upper-LSTM batch's windows are split into this many chunks, each run on its own
    /// thread, their losses and gradients averaged ([`super::bptt::chunked_loss`]): the same
    /// result on any number of cores, not the same as another number of chunks. 1: the whole
    /// batch on one thread.
    pub batch_chunks: usize,
    /// Seed of every random choice (initialisation, shuffles, noise, segments).
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl TrainConfig {
    /// The paper's sizes: upper LSTM 10×80, lower MLP 8×200, L-to-F 10×80, Adam 5e-4, batch 16.
    pub fn paper() -> Self {
        Self {
            preset: "paper".into(),
            // The lab's network period (every 20 ticks of its 2 ms control). At 10 ms the
            // follower moves a few per cent of a reference gap within one period, so the
            // MC-MPC's one-period cost hardly depends on the command: on the demo's
            // right-to-left task the playback planner placed the object in 1 of 10 trials at
            // 10 ms and 9 of 10 at 40 ms, the learning-based one in 0 and 5 of 10.
            model_period_s: 0.04,
            // F̂(k+1..k+4), 0.16 s, about the follower's lag behind the leader: with it the
            // playback planner placed the sponge in 10 of 10 tuning trials on each of two
            // datasets (seeds 2, recorded before and after the operator waited for the safe
            // start), against 7 and 8 of 10 with n = 1; the upper-LSTM planners failed either
            // way (trials 5000–5009).
            horizon: 4,
            sequence_length: 0,
            // Residual upper LSTM: on the right-to-left held-out episodes (dataset of seed 2)
            // its θ error is 0.0002 against persistence's 0.0023; predicting the states it
            // was 0.0058, worse than no change. Residual L-to-F: θ 0.0006 against 0.0049 (the
            // absolute one, 0.0091, does not beat no change). Lower MLPs predict the leader's
            // lead over the bilateral mirror of the plan's next state: baseline θ 0.0010
            // against 0.0065, and the playback planner placed the sponge in 9 of 10 tuning
            // trials (seeds 5000–5009), against 0 of 10 with absolute lower MLPs (which held
            // joint 2 0.03 rad off at the grasp) and 0 of 10 with the lead over the plain
            // plan (half the demonstrated grip torque: dropped). Leads over F(k) integrated
            // their own bias in closed loop (the gripper closed from the start).
            residual: true,
            residual_l_to_f: true,
            lower_target: crate::lower_target::LowerTarget::FromPlan,
            // Scale joint angles (std ≈ 0.05–0.3 rad) up to unit variance: with the floor of 1
            // of public lab code they stay unscaled and the loss barely sees a 1 cm reach
            // error. Quick preset on the demo's dataset: the closed-loop baseline followed the
            // demonstration through the reach only with this floor. Paper sizes, two-object
            // upper LSTMs on the tuning dataset (seed 2): their plans passed the grasps
            // 0.69–1.4 rad off with a floor of 1, 0.25–0.63 rad with 0.05 (three training runs
            // of 143–519 s, against 707 s); neither placed an object (0 of 10 baseline and
            // sampling-based trials 5000–5009).
            std_floor: 0.05,
            input_noise: 0.1,
            // A grip held by the plan's gripper angle fails with an object of another size:
            // the demo's seed-1 two-object baseline planned the held angle 0.55–0.60 rad
            // (demonstrated 0.51) while the smaller execution cylinder stopped the fingers at
            // 0.43–0.45, so its position channel pulled the grip open against the commanded
            // squeeze and 14 of 20 trials dropped block A. Trained with this offset the lower
            // MLP commands the follower's angle in a hold whatever the plan's (plan 0.12 rad
            // open: 0.49–0.52 against the demonstrated 0.51–0.52; without it 0.62–0.64).
            // Tuning models (trials 5000–5009, baseline of 10; training seeds 4–6 on the demo
            // recording of seed 1, 4–6 on that of seed 2): two-object 29/30 → 30/30 and
            // 23/30 → 23/30, right-to-left (seeds 4, 5 on seed 1's) 20/20 → 20/20.
            plan_gripper_noise: 0.05,
            // The upper LSTMs run on their own plan, re-anchored to the follower every 32 model
            // steps (1.28 s), and train that way. Teacher-forced, their one-step error beat
            // persistence 10-fold, but fed their own predictions they drifted up to 1.2 rad
            // within an episode, and in closed loop the arm kept moving past the grasp pose:
            // 0 of 10 tuning trials (dataset of seed 2, trials 5000–5009) for baseline,
            // sampling and learning-based. Anchored every 8 / 16 / 32 / 64 / 1000 steps they
            // placed the sponge in 1/0/0, 1/1/0, 10/0/10, 2/3/0 and 8/5/8 of 10 (training seed
            // 0); at 32 with training seeds 3 and 7 (80 epochs) baseline 10 and 7, learning 5
            // and 9 of 10. Pulled 5 % of the way to the follower at every step instead
            // (`rollout_pull` 0.05, no anchors): 0/0/5.
            rollout_steps: 32,
            rollout_pull: 0.0,
            // Trained anchored every 32 steps, they run best anchored only at the start: each
            // re-anchor adopts the follower's lag and the primitives' gripper lead (+0.15 to
            // +0.35 N·m, which closes the gripper on the approach) as a new plan. Same models,
            // tuning trials 5000–5009 (baseline / sampling / learning-based of 10): seed-2
            // tuning model 10/0/5 anchored every 32, 10/8/10 at the start only; the seed-1
            // demo model 8/1/10 and 10/10/10.
            run_anchor_steps: 0,
            // The kept epoch of each upper LSTM is the one whose held-out episodes, run as in
            // closed loop (from the first state on its own plan), stay nearest the recorded
            // joint angles. That error swings 0.1–1 from one epoch to the next while the
            // validation loss (32-step anchored windows) hardly moves, so the loss keeps an
            // epoch whose plan may end centimetres off. Tuning (dataset of seed 2, two-object,
            // trials 5000–5009, of 10; baseline / sampling / learning-based): training seed 0
            // by the loss 7/0/0, as run 7/8/1; seed 3 as run 7/9/0; right-to-left seed 0 as
            // run 10/10/10. Started from the trained upper LSTM instead (a proportion head
            // added at zero), the learning-based one lost its plan within an epoch: 0 and 0.
            // Training stops only once neither that score nor the validation loss improved for
            // `patience` epochs: an early epoch can score well by luck, and stopping on the
            // score alone ended training seed 5 at epoch 15 with epoch 2 kept (as-run θ 1.51,
            // worse than standing still: 0/0/0); run on, it kept epoch 47 (0.097): 10/10/0.
            //
            // Scored at the gripper events instead (`grasp_pose`: the worst, over a held-out
            // episode's grasps and releases, of how close its plan passes the demonstrated arm
            // pose within 0.5 s, rad), trained models rank by outcome where the as-run MSE
            // does not. Two-object models on the tuning dataset (trials 5000–5009, baseline /
            // sampling of 10; the score over all eight demonstrations): 0.074 and 0.076 rad:
            // 8/8 and 10/10; 0.096: 6/4; 0.123–0.133: 0/1, 0/0, 5/6; 0.21–0.26: 0/0 and 0/0.
            // The mean as-run MSE of the same models (0.08–0.24) does not order them. Within
            // one training it keeps about as good an epoch as the as-run MSE (seed 4: 6/4
            // against 5/6; seed 5: 8/8 against 10/10); what it adds is a score that compares
            // training runs (`upper_restarts`).
            upper_selection: UpperSelection::GraspPose,
            // Averaged over the last 50 batches, the upper LSTM's as-run score stops swinging
            // but its best is worse than the raw weights' best, and the plan no longer reaches
            // the second object: two-object baseline/sampling 0/0 and 0/1 (training seeds 4,
            // 5; raw weights 5/6 and 10/10). The learning-based model gained on seed 4 (7 and
            // 9 of 10 against 0) but not on 5 (0). Same dataset and trials as above.
            weight_average_batches: 0,
            upper_restarts: 1,
            validation_fraction: 0.2,
            primitives_per_demo: 10,
            segment_jitter: 0.1,
            segment_overlap: 0.25,
            limit_margin: 0.1,
            activation: Activation::Relu,
            upper: LstmSize {
                layers: 10,
                hidden: 80,
            },
            lower: MlpSize {
                layers: 8,
                width: 200,
            },
            l_to_f: MlpSize {
                layers: 10,
                width: 80,
            },
            learning_rate: 5e-4,
            batch_size: 16,
            batches_per_epoch: 200,
            max_epochs: 200,
            max_epochs_unvalidated: 40,
            // Long enough for the paper-size upper LSTM, whose as-run score swings 0.1–3 rad from
            // one epoch to the next for its first ~50 epochs while its validation loss keeps
            // falling. Two-object, tuning dataset (seed 2), all 200 epochs: training seed 4 kept
            // epoch 160 (grasp-pose score 0.073 rad), baseline and sampling-based 9/10 and 9/10
            // (trials 5000–5009); seed 5 kept epoch 178 (0.069 rad), 10/10 and 10/10. The same
            // score curves cut by this rule: patience 15 stops them at epochs 36 and 48 keeping
            // 0.58 and 0.65 rad (0/10 and 0/10 as trained with 15); 25 at 199 and 162
            // (0.073, 0.098); 40 or more runs both to epoch 199.
            // It does not rescue a run that never finds the grasps: in docs/demo-report-paper
            // (another recording, training seed 1) the two-object upper LSTM ran 167 epochs and
            // kept epoch 17 (0.65 rad), as with 15; right-to-left's learning-based model placed
            // the sponge in 20 of 20 there, against 0 of 20 with 15.
            patience: 50,
            validation_batches: 20,
            train_learning_based: true,
            outcomes: Vec::new(),
            target_task: String::new(),
            primitive_tasks: Vec::new(),
            // The paper weighs 30 of its 50 primitives in the learning-based model: 50 were
            // more than its upper layer could learn.
            learning_primitives: 30,
            // The proportion loss on every 4th step, as in the quick preset (see there): at
            // the paper's sizes the 30 frozen 8×200 primitives are 84 % of a learning-based
            // batch scored every step (train-bench: 3.3 s of which the upper LSTM 0.54 s), and
            // 1 in 4 takes it to 1.3 s.
            proportion_stride: 4,
            // Two chunks of 8 windows: the upper LSTMs' batches on two cores.
            batch_chunks: 2,
            seed: 0,
        }
    }

    /// Small networks and ~1,000 batches per network, for the demo (about a minute per model on
    /// two cores, not hours).
    pub fn quick() -> Self {
        Self {
            preset: "quick".into(),
            // No hidden layer narrower than the 21-value state (7 joints × θ, ω, τ).
            upper: LstmSize {
                layers: 2,
                hidden: 32,
            },
            lower: MlpSize {
                layers: 3,
                width: 64,
            },
            l_to_f: MlpSize {
                layers: 3,
                width: 64,
            },
            learning_rate: 3e-3,
            batches_per_epoch: 50,
            // Trained on its own predictions, the right-to-left upper LSTM still improved at
            // epoch 39 of 40; with 80 epochs and patience 12 the learning-based model placed
            // the sponge in 5 and 9 of 10 tuning trials (training seeds 3, 7) against 1 of 10
            // (seed 7) with 40 and 6.
            max_epochs: 80,
            // About where the quick preset's primitives had their best epoch when they were
            // validated on their segments' tails (median 13.5 of 50 in the session-5 demo).
            max_epochs_unvalidated: 12,
            patience: 12,
            // The upper LSTM's plan at a grasp differs by training seed by more than a grasp
            // tolerates: the demo's two-object models of training seeds 1, 2, 3 planned the
            // first grasp 0.09, 0.05 and 0.004 rad off on joint 1 and placed both objects in
            // 2, 20 and 20 of 20 baseline trials. Five runs, the best-scored kept (a run
            // takes 30–50 s for two-object on two cores). Two-object tuning models (training
            // seeds 4–10 on the demo recording of seed 1, trials 5000–5009, of 10), three runs
            // against five: baseline 65/70 → 70/70, sampling-based 61/70 → 69/70. Four of the
            // seven kept a fourth or fifth run; three of those had placed block A 3–4 cm off
            // its zone centre on every trial (seeds 6, 7: short, 10: past), with five runs
            // within 2.4 cm (seed 6: sampling-based 4 → 9, seed 10: baseline 7 → 10).
            // Right-to-left seeds 4, 5 keep their first run: the same model. Seeds 11–16,
            // trained after this choice: baseline 49/60, sampling-based 55/60.
            upper_restarts: 5,
            // Kept by the arm pose alone (`grasp_pose`, as in the paper preset). Scoring the
            // gripper angle too where it opens (the held grip) was tried on the tuning dataset
            // (seed 2, trials 5000–5009; two-object training seeds 4–9, right-to-left 4–6):
            // two-object seed 5 baseline / sampling 8/7 → 10/10, right-to-left seed 6
            // learning-based 9 → 3 of 10, every other model the same weights; not adopted.
            // The proportion loss on every 4th step (offset drawn per batch): the 30 frozen
            // primitives are most of a learning-based batch. Learning-based planner on the
            // tuning dataset (seed 2, trials 5000–5009, of 10), every step against 1 in 4:
            // two-object training seed 4: 3 and 1, seed 5: 0 and 4; right-to-left seed 4: 10
            // and 10. Its training time: two-object 417–533 s against 118–138 s, right-to-left
            // 151 s against 65 s (two trainings at once on 2 Zen 4 cores).
            proportion_stride: 4,
            // The demo trains its two task models at once on two cores, and its committed
            // reports were trained on whole batches.
            batch_chunks: 1,
            validation_batches: 4,
            ..Self::paper()
        }
    }

    /// The anchor period the upper LSTMs run with (see
    /// [`crate::model::manifest::upper_anchor_period`]).
    pub fn run_anchor(&self) -> usize {
        crate::model::manifest::upper_anchor_period(self.rollout_steps, Some(self.run_anchor_steps))
    }

    /// The presets' names, as [`TrainConfig::preset`] takes them.
    pub const PRESETS: [&'static str; 2] = ["paper", "quick"];

    /// A preset by name (`paper` or `quick`).
    pub fn preset(name: &str) -> Result<Self, crate::LearnError> {
        match name {
            "paper" => Ok(Self::paper()),
            "quick" => Ok(Self::quick()),
            other => Err(crate::LearnError::Config {
                field: "preset",
                value: other.into(),
                reason: "expected `paper` or `quick`",
            }),
        }
    }

    /// Rejects values training cannot run with, naming the field.
    pub fn validate(&self) -> Result<(), crate::LearnError> {
        use crate::LearnError::Config;
        let positive = [
            ("horizon", self.horizon),
            ("primitives_per_demo", self.primitives_per_demo),
            ("upper.layers", self.upper.layers),
            ("upper.hidden", self.upper.hidden),
            ("lower.width", self.lower.width),
            ("l_to_f.width", self.l_to_f.width),
            ("batch_size", self.batch_size),
            ("batches_per_epoch", self.batches_per_epoch),
            ("max_epochs", self.max_epochs),
            ("proportion_stride", self.proportion_stride),
            ("batch_chunks", self.batch_chunks),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(Config {
                    field,
                    value: "0".into(),
                    reason: "must be ≥ 1",
                });
            }
        }
        for (field, v) in [
            ("lower.layers", self.lower.layers),
            ("l_to_f.layers", self.l_to_f.layers),
        ] {
            if v < 2 {
                return Err(Config {
                    field,
                    value: v.to_string(),
                    reason: "an MLP needs ≥ 2 dense layers",
                });
            }
        }
        if !(self.model_period_s > 0.0 && self.model_period_s.is_finite()) {
            return Err(Config {
                field: "model_period_s",
                value: self.model_period_s.to_string(),
                reason: "must be finite and > 0",
            });
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(Config {
                field: "learning_rate",
                value: self.learning_rate.to_string(),
                reason: "must be finite and > 0",
            });
        }
        if !(0.0..=0.9).contains(&self.validation_fraction) {
            return Err(Config {
                field: "validation_fraction",
                value: self.validation_fraction.to_string(),
                reason: "must be in [0, 0.9]",
            });
        }
        for (field, v) in [
            ("input_noise", self.input_noise),
            ("plan_gripper_noise", self.plan_gripper_noise),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(Config {
                    field,
                    value: v.to_string(),
                    reason: "must be finite and ≥ 0",
                });
            }
        }
        if !(self.segment_overlap >= 0.0 && self.segment_overlap.is_finite()) {
            return Err(Config {
                field: "segment_overlap",
                value: self.segment_overlap.to_string(),
                reason: "must be finite and ≥ 0",
            });
        }
        if !(0.0..1.0).contains(&self.segment_jitter) {
            return Err(Config {
                field: "segment_jitter",
                value: self.segment_jitter.to_string(),
                reason: "must be in [0, 1)",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_negative_or_non_finite_noise_is_refused_by_name() {
        for bad in [-0.01, f32::NAN, f32::INFINITY] {
            let cfg = TrainConfig {
                plan_gripper_noise: bad,
                ..TrainConfig::quick()
            };
            let err = cfg.validate().expect_err("refused").to_string();
            assert!(err.contains("plan_gripper_noise"), "{err}");
        }
        assert!(TrainConfig::quick().validate().is_ok());
        assert!(TrainConfig::paper().validate().is_ok());
    }
}
