//! The virtual leader between model updates ([`Hold`]): the prediction at once (`step`, the
//! default), or a straight line from where the target was when a prediction arrived to the
//! predicted state, reached one model period later — the time the prediction `L̂(k+1)` is
//! for (`ramp`: no jump at each update, no lead of up to a model period).
//!
//! Measured on the right-to-left model that docs/demo-report held before the rig's
//! balanced-squeeze fix (9508a76; not re-measured since; 40 ms model period, tuning
//! trials 5000–5009, AMD EPYC Zen 4): learning-based 10/10 with either hold, mean placement
//! error 14.4 mm with `step` and 8.8 mm with `ramp`; playback-based 10/10 with either, 13.1
//! and 6.7 mm, its reference slowed by the speed limit in 1,445 ticks per trial with `step`
//! and none with `ramp`. (Before the ramp's speed was its slope, with the speeds interpolated
//! between predictions, an older model placed in 16 of 20 trials with `step` and 11 with
//! `ramp`.) `step` stays the default, as the committed report was measured with it.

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

/// Interpolates the planner's predictions over each model period: the angles along a straight
/// line, the speeds that line's slope (so the servo's position and speed errors agree), the
/// torques linearly; once the prediction is reached, it is held at zero speed.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandRamp {
    from: ArmState,
    to: ArmState,
    now: ArmState,
    /// Ticks into the present ramp; `period + 1` once the prediction is held.
    tick: u64,
    period: u64,
    /// Length of the ramp, s.
    period_s: f32,
}

impl CommandRamp {
    /// A ramp of `joints` joints over `period_ticks` servo ticks (≥ 1) of `tick_s` seconds
    /// each, at rest at zero.
    pub fn new(joints: usize, period_ticks: u64, tick_s: f32) -> CommandRamp {
        let period = period_ticks.max(1);
        CommandRamp {
            from: ArmState::zeros(joints),
            to: ArmState::zeros(joints),
            now: ArmState::zeros(joints),
            tick: period + 1,
            period,
            period_s: period as f32 * tick_s,
        }
    }

    /// Holds `state`'s angles and torques at zero speed (no ramp in progress).
    pub fn rest_at(&mut self, state: &ArmState) {
        self.from.clone_from(state);
        self.to.clone_from(state);
        self.now.clone_from(state);
        self.now.omega.fill(0.0);
        self.tick = self.period + 1;
    }

    /// A new prediction: the ramp restarts from its present point towards `prediction`.
    pub fn retarget(&mut self, prediction: &ArmState) {
        self.from.clone_from(&self.now);
        self.to.clone_from(prediction);
        self.tick = 0;
    }

    /// Advances one servo tick and returns the target of this tick: `1/period` of the way
    /// further at the line's speed, the prediction itself at zero speed after the period.
    pub fn step(&mut self) -> &ArmState {
        self.tick = (self.tick + 1).min(self.period + 1);
        if self.tick > self.period {
            self.now.clone_from(&self.to);
            self.now.omega.fill(0.0);
            return &self.now;
        }
        let a = self.tick as f32 / self.period as f32;
        self.now.set_between(&self.from, &self.to, a);
        let (from, to) = (&self.from.theta, &self.to.theta);
        for ((w, f), t) in self.now.omega.iter_mut().zip(from).zip(to) {
            *w = (t - f) / self.period_s;
        }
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
        let mut ramp = CommandRamp::new(2, 4, 0.01);
        ramp.rest_at(&state(1.0));
        let held = |v: f32| ArmState {
            omega: vec![0.0; 2],
            ..state(v)
        };
        assert_eq!(*ramp.step(), held(1.0), "at rest the ramp holds, still");
        ramp.retarget(&state(3.0));
        let mut seen = Vec::new();
        for _ in 0..6 {
            let now = ramp.step();
            seen.push((now.theta[0], now.omega[0]));
        }
        // 2 rad over 4 ticks of 10 ms: 50 rad/s along the line (the prediction's own speed,
        // 6 rad/s, is not what the line does), then held still.
        let line = 2.0 / 0.04;
        assert_eq!(
            seen,
            vec![
                (1.5, line),
                (2.0, line),
                (2.5, line),
                (3.0, line),
                (3.0, 0.0),
                (3.0, 0.0)
            ]
        );
        assert_eq!(*ramp.step(), held(3.0));
    }

    #[test]
    fn the_speed_is_the_slope_of_the_angles() {
        let mut ramp = CommandRamp::new(2, 5, 1e-3);
        ramp.rest_at(&state(0.2));
        let (mut last, mut retargets) = (ramp.step().theta.clone(), 0);
        for tick in 0..40 {
            if tick % 5 == 0 {
                ramp.retarget(&state((tick as f32 * 0.37).sin()));
                retargets += 1;
            }
            let now = ramp.step();
            for ((theta, before), omega) in now.theta.iter().zip(&last).zip(&now.omega) {
                let slope = (theta - before) / 1e-3;
                assert!(
                    (slope - omega).abs() < 1e-2 * slope.abs().max(1.0),
                    "tick {tick}: slope {slope} rad/s, speed {omega} rad/s"
                );
            }
            last.clone_from(&now.theta);
        }
        assert_eq!(retargets, 8);
    }

    #[test]
    fn a_new_prediction_mid_ramp_starts_from_where_the_target_is() {
        let mut ramp = CommandRamp::new(1, 2, 1e-3);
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
