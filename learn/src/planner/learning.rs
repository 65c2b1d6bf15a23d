//! Learning-based planner: the upper LSTM also outputs one logit per primitive; their softmax
//! gives the proportions of a weighted average of the frozen primitives' outputs.

use super::baseline::{expect, upper_horizon};
use super::guard::{OutputGuard, OutputLimits, PlannerStats};
use super::{Planner, Proportions};
use crate::error::{LearnError, PlanError};
use crate::kernels::{LstmStack, Mlp};
use crate::lower_target::LowerTarget;
use crate::normalise::Normaliser;

/// Upper LSTM with a softmax proportion head over `P` lower MLPs.
#[derive(Debug, Clone)]
pub struct LearningPlanner {
    upper: LstmStack,
    primitives: Vec<Mlp>,
    norm: Normaliser,
    guard: OutputGuard,
    horizon: usize,
    lower_in: Vec<f32>,
    prim_out: Vec<f32>,
    proportions: Vec<f32>,
    out_norm: Vec<f32>,
    residual: bool,
    lower_target: LowerTarget,
}

impl LearningPlanner {
    /// Checks shapes: `upper: D → n·D + P` (prediction, then `P` logits), each primitive
    /// `D + n·D → D`.
    pub fn new(
        upper: LstmStack,
        primitives: Vec<Mlp>,
        norm: Normaliser,
        limits: OutputLimits,
    ) -> Result<Self, LearnError> {
        let d = norm.dim();
        let p = primitives.len();
        if p == 0 {
            return Err(LearnError::Shape {
                what: "primitive count".into(),
                expected: 1,
                found: 0,
            });
        }
        let horizon = upper_horizon(&upper, d, p)?;
        for (k, m) in primitives.iter().enumerate() {
            expect(
                &format!("primitive {k} inputs"),
                d + horizon * d,
                m.inputs(),
            )?;
            expect(&format!("primitive {k} outputs"), d, m.outputs())?;
        }
        expect("output limits", d, limits.dim())?;
        Ok(Self {
            upper,
            norm,
            guard: OutputGuard::new(limits),
            horizon,
            lower_in: vec![0.0; d + horizon * d],
            prim_out: vec![0.0; d],
            proportions: vec![0.0; p],
            out_norm: vec![0.0; d],
            primitives,
            residual: false,
            lower_target: LowerTarget::Leader,
        })
    }

    /// Residual networks (see [`crate::model::Manifest::residual`] and
    /// [`crate::model::Manifest::lower_target`]): the upper LSTM's plan is a change from the
    /// present follower state, every primitive outputs what `lower_target` says.
    pub fn with_residual(mut self, residual: bool, lower_target: LowerTarget) -> Self {
        self.residual = residual;
        self.lower_target = lower_target;
        self
    }
}

/// Numerically stable softmax in place; non-finite logits get probability 0, and if none is
/// finite the result is uniform.
pub(crate) fn softmax(v: &mut [f32]) {
    let max = v
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    if !max.is_finite() {
        let u = 1.0 / v.len().max(1) as f32;
        v.fill(u);
        return;
    }
    let mut sum = 0.0;
    for x in v.iter_mut() {
        *x = if x.is_finite() { (*x - max).exp() } else { 0.0 };
        sum += *x;
    }
    for x in v.iter_mut() {
        *x /= sum;
    }
}

impl Planner for LearningPlanner {
    fn name(&self) -> &'static str {
        "learning"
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
        let nd = self.horizon * d;
        let (f, plan) = self.lower_in.split_at_mut(d);
        self.norm.normalise(follower, f);
        let up = self.upper.step(f);
        plan.copy_from_slice(&up[..nd]);
        self.proportions.copy_from_slice(&up[nd..]);
        if self.residual {
            super::add_state(plan, self.upper.input());
        }
        softmax(&mut self.proportions);
        self.out_norm.fill(0.0);
        for (mlp, &w) in self.primitives.iter_mut().zip(&self.proportions) {
            mlp.forward(&self.lower_in, 1, &mut self.prim_out);
            for (o, v) in self.out_norm.iter_mut().zip(&self.prim_out) {
                *o += w * v;
            }
        }
        // The proportions sum to 1: the mixture of leads plus their common base.
        let (f, plan) = self.lower_in.split_at(d);
        self.lower_target
            .to_leader(&mut self.out_norm, f, &plan[..d]);
        self.guard
            .finish(&self.out_norm, &self.norm, follower, out_leader);
        Ok(Proportions {
            primitives: &self.proportions,
        })
    }

    fn reset(&mut self) {
        self.upper.reset();
        self.guard.reset();
    }

    fn stats(&self) -> PlannerStats {
        self.guard.stats
    }
}

#[cfg(test)]
mod tests {
    use super::softmax;

    #[test]
    fn softmax_handles_large_and_non_finite_logits() {
        let mut v = [1000.0, 1000.0, f32::NAN];
        softmax(&mut v);
        assert_eq!(v, [0.5, 0.5, 0.0]);
        let mut u = [f32::NAN, f32::INFINITY];
        softmax(&mut u);
        assert_eq!(u, [0.5, 0.5]);
    }
}
