//! Baseline hierarchical planner: upper LSTM predicts `F̂(k+1..k+n)`, one lower MLP maps
//! `[F(k), F̂(k+1..k+n)]` to `L̂(k+1)`.

use super::guard::{OutputGuard, OutputLimits, PlannerStats};
use super::{Planner, Proportions};
use crate::error::{LearnError, PlanError};
use crate::kernels::{LstmStack, Mlp};
use crate::lower_target::LowerTarget;
use crate::normalise::Normaliser;

/// Upper LSTM + one lower MLP, no proportions.
#[derive(Debug, Clone)]
pub struct BaselinePlanner {
    upper: LstmStack,
    lower: Mlp,
    norm: Normaliser,
    guard: OutputGuard,
    lower_in: Vec<f32>,
    out_norm: Vec<f32>,
    residual: bool,
    lower_target: LowerTarget,
}

impl BaselinePlanner {
    /// Checks shapes: `upper: D → n·D`, `lower: D + n·D → D` with `D = norm.dim()`.
    pub fn new(
        upper: LstmStack,
        lower: Mlp,
        norm: Normaliser,
        limits: OutputLimits,
    ) -> Result<Self, LearnError> {
        let d = norm.dim();
        let horizon = upper_horizon(&upper, d, 0)?;
        expect("lower MLP inputs", d + horizon * d, lower.inputs())?;
        expect("lower MLP outputs", d, lower.outputs())?;
        expect("output limits", d, limits.dim())?;
        Ok(Self {
            upper,
            lower,
            norm,
            guard: OutputGuard::new(limits),
            lower_in: vec![0.0; d + horizon * d],
            out_norm: vec![0.0; d],
            residual: false,
            lower_target: LowerTarget::Leader,
        })
    }

    /// Residual networks (see [`crate::model::Manifest::residual`] and
    /// [`crate::model::Manifest::lower_target`]): the upper LSTM predicts the changes
    /// `F(k+s) − F(k)`, the lower MLP what `lower_target` says, in normalised units.
    pub fn with_residual(mut self, residual: bool, lower_target: LowerTarget) -> Self {
        self.residual = residual;
        self.lower_target = lower_target;
        self
    }
}

/// Horizon `n` of an upper LSTM with `extra` outputs beyond `n·D`; checks its input size.
pub(crate) fn upper_horizon(
    upper: &LstmStack,
    d: usize,
    extra: usize,
) -> Result<usize, LearnError> {
    expect("upper LSTM inputs", d, upper.inputs())?;
    let pred = upper.outputs().saturating_sub(extra);
    if d == 0 || pred == 0 || !pred.is_multiple_of(d) {
        return Err(LearnError::Shape {
            what: "upper LSTM outputs (a multiple of 3·J)".into(),
            expected: d,
            found: pred,
        });
    }
    Ok(pred / d)
}

pub(crate) fn expect(what: &str, expected: usize, found: usize) -> Result<(), LearnError> {
    if expected == found {
        Ok(())
    } else {
        Err(LearnError::Shape {
            what: what.into(),
            expected,
            found,
        })
    }
}

impl Planner for BaselinePlanner {
    fn name(&self) -> &'static str {
        "baseline"
    }

    fn state_dim(&self) -> usize {
        self.norm.dim()
    }

    fn primitive_count(&self) -> usize {
        0
    }

    fn update(
        &mut self,
        follower: &[f32],
        out_leader: &mut [f32],
    ) -> Result<Proportions<'_>, PlanError> {
        self.guard.check_input(follower, out_leader)?;
        let d = self.norm.dim();
        let (f, plan) = self.lower_in.split_at_mut(d);
        self.norm.normalise(follower, f);
        plan.copy_from_slice(self.upper.step(f));
        if self.residual {
            super::add_state(plan, self.upper.input());
        }
        self.lower.forward(&self.lower_in, 1, &mut self.out_norm);
        let (f, plan) = self.lower_in.split_at(d);
        self.lower_target
            .to_leader(&mut self.out_norm, f, &plan[..d]);
        self.guard
            .finish(&self.out_norm, &self.norm, follower, out_leader);
        Ok(Proportions { primitives: &[] })
    }

    fn reset(&mut self) {
        self.upper.reset();
        self.guard.reset();
    }

    fn stats(&self) -> PlannerStats {
        self.guard.stats
    }
}
