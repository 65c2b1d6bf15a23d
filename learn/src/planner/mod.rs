//! Planners: one model update per control period, `F(k)` in, `L̂(k+1)` out, allocation-free.
//!
//! All four planners of the paper implement [`Planner`]:
//! [`BaselinePlanner`] (upper LSTM + one lower MLP), [`LearningPlanner`] (upper LSTM with a
//! softmax proportion head over frozen primitives), and [`SamplingPlanner`] in its two forms,
//! sampling-based (MC-MPC against the upper LSTM's prediction) and playback-based (MC-MPC against
//! a recorded follower trajectory).

pub mod baseline;
pub mod config;
pub mod guard;
mod helper;
pub mod learning;
pub mod replay;
pub mod sampling;
pub mod weighting;

pub use baseline::BaselinePlanner;
pub use config::SamplingConfig;
pub use guard::{OutputGuard, OutputLimits, PlannerStats};
pub use learning::LearningPlanner;
pub use replay::ReplayPlanner;
pub use sampling::{PhaseTimes, SamplingPlanner};
pub use weighting::{weigh_samples, Temperature, WeightOutcome};

/// Thread name of the MC-MPC planners' helper thread ([`SamplingPlanner::with_helper`]).
pub const HELPER_THREAD: &str = "mc-mpc helper";

use crate::error::PlanError;

/// Adds the state `f` (`D` values) to every `D`-chunk of `dst`: a residual network's output
/// (a change from the present follower state) made absolute.
pub(crate) fn add_state(dst: &mut [f32], f: &[f32]) {
    for chunk in dst.chunks_exact_mut(f.len().max(1)) {
        for (x, v) in chunk.iter_mut().zip(f) {
            *x += v;
        }
    }
}

/// A recorded trajectory (`[len × D]`, physical units) checked — a whole number of ≥ 1
/// finite states — and normalised; `what` names it in the error.
pub(crate) fn normalised_trajectory(
    rows: &[f32],
    norm: &crate::normalise::Normaliser,
    what: &str,
) -> Result<Vec<f32>, crate::error::LearnError> {
    let d = norm.dim();
    if d == 0 || rows.len() < d || !rows.len().is_multiple_of(d) {
        return Err(crate::error::LearnError::Shape {
            what: format!("{what} (a whole number of ≥ 1 states)"),
            expected: d,
            found: rows.len(),
        });
    }
    if rows.iter().any(|v| !v.is_finite()) {
        return Err(crate::error::LearnError::Data(format!(
            "{what} contains non-finite values"
        )));
    }
    let mut out = rows.to_vec();
    norm.normalise_rows(&mut out);
    Ok(out)
}

/// The primitives' proportions used for one update (empty for the baseline), summing to 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proportions<'a> {
    /// One weight per motion primitive, in primitive-table order.
    pub primitives: &'a [f32],
}

/// A planner run once per model period on the planner thread.
///
/// States are `3·J` values in physical units laid out `[θ… (rad), ω… (rad/s), τ… (N·m)]`.
pub trait Planner: Send {
    /// Short name: `baseline`, `learning`, `sampling`, `playback` or `replay`.
    fn name(&self) -> &'static str;

    /// Elements of a state vector (3·J).
    fn state_dim(&self) -> usize;

    /// Number of motion primitives whose proportions [`update`](Self::update) reports.
    fn primitive_count(&self) -> usize;

    /// Takes the follower state `F(k)` and writes the predicted leader state `L̂(k+1)`, which is
    /// always finite and within the model's output limits. On error the output holds the last
    /// command (or is left untouched before the first one).
    fn update(
        &mut self,
        follower: &[f32],
        out_leader: &mut [f32],
    ) -> Result<Proportions<'_>, PlanError>;

    /// Forgets all internal state (LSTM state, playback position, last command) before a new
    /// episode. The random stream is not rewound (build a new planner to replay a seed).
    fn reset(&mut self);

    /// Counters since construction.
    fn stats(&self) -> PlannerStats;
}
