//! Replay: no model at all — the recorded demonstration's leader trajectory, step by step, as
//! the follower's reference (motion copying). Run in closed loop it is the ceiling of what a
//! planner can reach on the rig with that demonstration: what the follower does when its
//! reference is exactly what the operator did.

use super::guard::{OutputGuard, OutputLimits, PlannerStats};
use super::{Planner, Proportions};
use crate::error::{LearnError, PlanError};
use crate::normalise::Normaliser;

/// Replays recorded leader states `L(k+1)` at the model period, ignoring the follower.
#[derive(Debug, Clone)]
pub struct ReplayPlanner {
    rows: Vec<f32>,
    len: usize,
    next: usize,
    norm: Normaliser,
    guard: OutputGuard,
}

impl ReplayPlanner {
    /// `leader`: the recorded leader trajectory at the model period (`[len × D]`, physical
    /// units; `D = norm.dim()`), step `k` of the run answered with row `k + 1` (held at the
    /// last row once the recording ends). Outputs are clamped to `limits` as any planner's.
    pub fn new(leader: &[f32], norm: Normaliser, limits: OutputLimits) -> Result<Self, LearnError> {
        let d = norm.dim();
        let rows = super::normalised_trajectory(leader, &norm, "replayed leader trajectory")?;
        super::baseline::expect("output limits", d, limits.dim())?;
        Ok(Self {
            len: rows.len() / d,
            rows,
            next: 0,
            norm,
            guard: OutputGuard::new(limits),
        })
    }
}

impl Planner for ReplayPlanner {
    fn name(&self) -> &'static str {
        "replay"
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
        let row = (self.next + 1).min(self.len - 1);
        self.next += 1;
        self.guard.finish(
            &self.rows[row * d..(row + 1) * d],
            &self.norm,
            follower,
            out_leader,
        );
        Ok(Proportions { primitives: &[] })
    }

    fn reset(&mut self) {
        self.next = 0;
        self.guard.reset();
    }

    fn stats(&self) -> PlannerStats {
        self.guard.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replays_the_next_row_and_holds_the_last() {
        let norm = Normaliser {
            mean: vec![0.0; 3],
            std: vec![1.0; 3],
        };
        let limits = OutputLimits {
            lower: vec![-10.0; 3],
            upper: vec![10.0; 3],
        };
        let leader = [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut p = ReplayPlanner::new(&leader, norm, limits).expect("planner");
        let mut out = [0.0; 3];
        let f = [9.0, 9.0, 9.0];
        p.update(&f, &mut out).expect("update");
        assert_eq!(out, [1.0, 2.0, 3.0]);
        p.update(&f, &mut out).expect("update");
        assert_eq!(out, [4.0, 5.0, 6.0]);
        p.update(&f, &mut out).expect("update");
        assert_eq!(out, [4.0, 5.0, 6.0], "held at the end");
        p.reset();
        p.update(&f, &mut out).expect("update");
        assert_eq!(out, [1.0, 2.0, 3.0]);
    }
}
