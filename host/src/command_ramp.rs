//! The virtual leader between model updates ([`Hold`]): the prediction at once (`step`, the
//! default), or a straight line from where the target was when a prediction arrived to the
//! predicted state, reached one model period later — the time the prediction `L̂(k+1)` is
//! for (`ramp`: no jump at each update, no lead of up to a model period).
//!
//! Measured on the demo's right-to-left task (40 ms model period, 20 trials, seeds 7000000…):
//! the learning-based model succeeded in 16 with `step` and 11 with `ramp`; the
//! playback-based model in 9 of 10 with either, its reference slowed by the speed limit in
//! 1,457 ticks per trial with `step` and 115 with `ramp`. The lead of `step` helps the follower
//! keep up; `ramp` commands are smoother (hardware that must not see steps).

use crate::state::ArmState;
use serde::{Deserialize, Serialize};

/// How the virtual leader moves between model updates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Hold {
    /// The prediction from the update on (zero-order hold).
    #[default]
    Step,
    /// A straight line to the prediction over one model period ([`CommandRamp`]).
    Ramp,
}

impl std::str::FromStr for Hold {
    type Err = String;

    fn from_str(s: &str) -> Result<Hold, String> {
        match s {
            "step" => Ok(Hold::Step),
            "ramp" => Ok(Hold::Ramp),
            other => Err(format!("`{other}`: expected `step` or `ramp`")),
        }
    }
}

/// Interpolates the planner's predictions over each model period.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandRamp {
    from: ArmState,
    to: ArmState,
    now: ArmState,
    tick: u64,
    period: u64,
}

impl CommandRamp {
    /// A ramp of `joints` joints over `period_ticks` servo ticks (≥ 1), at rest at zero.
    pub fn new(joints: usize, period_ticks: u64) -> CommandRamp {
        let period = period_ticks.max(1);
        CommandRamp {
            from: ArmState::zeros(joints),
            to: ArmState::zeros(joints),
            now: ArmState::zeros(joints),
            tick: period,
            period,
        }
    }

    /// Holds `state` (no ramp in progress).
    pub fn rest_at(&mut self, state: &ArmState) {
        self.from.clone_from(state);
        self.to.clone_from(state);
        self.now.clone_from(state);
        self.tick = self.period;
    }

    /// A new prediction: the ramp restarts from its present point towards `prediction`.
    pub fn retarget(&mut self, prediction: &ArmState) {
        self.from.clone_from(&self.now);
        self.to.clone_from(prediction);
        self.tick = 0;
    }

    /// Advances one servo tick and returns the target of this tick: `1/period` of the way
    /// further, the prediction itself from the period's last tick on.
    pub fn step(&mut self) -> &ArmState {
        self.tick = (self.tick + 1).min(self.period);
        let a = self.tick as f32 / self.period as f32;
        self.now.set_between(&self.from, &self.to, a);
        &self.now
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(v: f32) -> ArmState {
        ArmState {
            theta: vec![v, -v],
            omega: vec![2.0 * v; 2],
            tau: vec![0.5 * v; 2],
        }
    }

    #[test]
    fn a_prediction_is_reached_one_period_after_it_arrives() {
        let mut ramp = CommandRamp::new(2, 4);
        ramp.rest_at(&state(1.0));
        assert_eq!(*ramp.step(), state(1.0), "at rest the ramp holds");
        ramp.retarget(&state(3.0));
        let mut seen = Vec::new();
        for _ in 0..6 {
            seen.push(ramp.step().theta[0]);
        }
        assert_eq!(seen, vec![1.5, 2.0, 2.5, 3.0, 3.0, 3.0]);
        assert_eq!(*ramp.step(), state(3.0));
    }

    #[test]
    fn a_new_prediction_mid_ramp_starts_from_where_the_target_is() {
        let mut ramp = CommandRamp::new(1, 2);
        ramp.rest_at(&ArmState::zeros(1));
        let to = |v: f32| ArmState {
            theta: vec![v],
            omega: vec![0.0],
            tau: vec![0.0],
        };
        ramp.retarget(&to(1.0));
        assert_eq!(ramp.step().theta, vec![0.5]);
        ramp.retarget(&to(-0.5));
        assert_eq!(ramp.step().theta, vec![0.0]);
        assert_eq!(ramp.step().theta, vec![-0.5]);
    }
}
