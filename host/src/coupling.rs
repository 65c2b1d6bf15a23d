//! The bilateral relay, per servo tick: each arm's command is the other arm's state, plus
//! the whole-arm gravity compensation torque per joint, with a safe start.
//!
//! Safe start, in three phases:
//! 1. **Align**: the follower's position reference moves from where the follower is towards
//!    the leader's angles at most `align_speed` rad/s; the leader gets no position or force
//!    coupling (α = 0), so it only carries its own weight (gravity compensation).
//! 2. **Ramp**: once every |θl − θf| < `align_tolerance`, the coupling gain α rises from 0
//!    to 1 over `ramp_time`, on the leader's position channel and both force channels.
//! 3. **Coupled**: full 4-channel bilateral control.
//!
//! With α, a side's reference is blended from its own state: θref = θ + α(θother − θ),
//! ωref likewise, τref = −τ + α(τother + τ), so the board's law is exactly α times the full
//! bilateral law (plus its disturbance observer and the compensation torque).

use crate::state::{ArmLayout, ArmState};
use protocol::JointCommand;
use robot::Chain;

/// Tuning of the safe start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CouplingOptions {
    /// Largest speed of the follower's alignment reference, rad/s.
    pub align_speed: f32,
    /// Largest |θl − θf| at which the arms count as aligned, rad.
    pub align_tolerance: f32,
    /// Coupling ramp duration, s.
    pub ramp_time: f32,
    /// Servo period, s.
    pub dt: f32,
    /// Whether to stream gravity compensation.
    pub gravity: bool,
}

impl Default for CouplingOptions {
    fn default() -> Self {
        Self {
            align_speed: 0.5,
            align_tolerance: 0.03,
            ramp_time: 0.5,
            dt: 1e-3,
            gravity: true,
        }
    }
}

/// Where the safe start is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Follower moving to the leader's pose.
    Align,
    /// Coupling gain rising; the value is α.
    Ramp(f32),
    /// Fully coupled.
    Coupled,
}

/// The relay of one bilateral pair.
pub struct Coupling {
    layout: ArmLayout,
    chain: Chain,
    options: CouplingOptions,
    phase: Phase,
    target: Option<Vec<f32>>,
    q: Vec<f64>,
    /// Leader commands of the last step, per active joint.
    pub leader_cmd: Vec<JointCommand>,
    /// Follower commands of the last step, per active joint.
    pub follower_cmd: Vec<JointCommand>,
}

impl Coupling {
    /// The servo period the coupling runs at, s.
    pub fn dt(&self) -> f32 {
        self.options.dt
    }

    /// The relay for two arms of `robot`: its joint layout, its gravity model, its servo
    /// period, default gains.
    pub fn for_robot(robot: &robot::Robot) -> Coupling {
        Coupling::new(
            ArmLayout::of(robot),
            Chain::from_robot(robot),
            CouplingOptions {
                dt: 1.0 / robot.boards.servo_hz as f32,
                ..Default::default()
            },
        )
    }

    /// A relay for arms laid out as `layout`, compensating gravity with `chain`.
    pub fn new(layout: ArmLayout, chain: Chain, options: CouplingOptions) -> Coupling {
        let j = layout.joints();
        Coupling {
            layout,
            chain,
            options,
            phase: Phase::Align,
            target: None,
            q: Vec::new(),
            leader_cmd: vec![JointCommand::default(); j],
            follower_cmd: vec![JointCommand::default(); j],
        }
    }

    /// The present phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The coupling gain α (0 while aligning, 1 when coupled).
    pub fn alpha(&self) -> f32 {
        match self.phase {
            Phase::Align => 0.0,
            Phase::Ramp(a) => a,
            Phase::Coupled => 1.0,
        }
    }

    /// Restarts the safe start from Align (after a Stop).
    pub fn restart(&mut self) {
        self.phase = Phase::Align;
        self.target = None;
    }

    /// Largest |θl − θf| and its active-joint index.
    pub fn largest_gap(&self, leader: &ArmState, follower: &ArmState) -> (f32, usize) {
        leader
            .theta
            .iter()
            .zip(&follower.theta)
            .map(|(l, f)| (l - f).abs())
            .enumerate()
            .fold(
                (0.0, 0),
                |(g, k), (i, d)| if d > g { (d, i) } else { (g, k) },
            )
    }

    /// Per-joint gravity compensation of an arm at `theta` (active joints), N·m.
    pub fn gravity(&mut self, theta: &[f32], out: &mut [f32]) {
        if !self.options.gravity {
            out.iter_mut().for_each(|x| *x = 0.0);
            return;
        }
        self.layout.chain_angles(theta, &mut self.q);
        let g = self.chain.gravity_torques(&self.q);
        for (k, &i) in self.layout.active.iter().enumerate() {
            if let Some(o) = out.get_mut(k) {
                *o = g.get(i).copied().unwrap_or(0.0) as f32;
            }
        }
    }

    /// One servo tick: computes both arms' commands from their latest states.
    pub fn step(&mut self, leader: &ArmState, follower: &ArmState) {
        let j = self.layout.joints();
        let o = self.options;
        // Phase transitions.
        let target = self.target.get_or_insert_with(|| follower.theta.clone());
        let mut reached = true;
        let step = o.align_speed * o.dt;
        for (t, &l) in target.iter_mut().zip(&leader.theta) {
            *t = if self.phase == Phase::Align {
                *t + (l - *t).clamp(-step, step)
            } else {
                l
            };
            reached &= (*t - l).abs() < 1e-6;
        }
        let (gap, _) = self.largest_gap(leader, follower);
        self.phase = match self.phase {
            Phase::Align if reached && gap < o.align_tolerance => Phase::Ramp(0.0),
            Phase::Ramp(a) => {
                let a = a + o.dt / o.ramp_time.max(o.dt);
                if a >= 1.0 {
                    Phase::Coupled
                } else {
                    Phase::Ramp(a)
                }
            }
            p => p,
        };
        let alpha = self.alpha();
        let aligning = self.phase == Phase::Align;
        let target = self.target.clone().unwrap_or_default();
        let mut gl = vec![0.0; j];
        let mut gf = vec![0.0; j];
        self.gravity(&leader.theta, &mut gl);
        self.gravity(&follower.theta, &mut gf);
        for k in 0..j {
            let (lt, lw, lf) = (leader.theta[k], leader.omega[k], leader.tau[k]);
            let (ft, fw, ff) = (follower.theta[k], follower.omega[k], follower.tau[k]);
            self.follower_cmd[k] = JointCommand {
                position: if aligning { target[k] } else { lt },
                velocity: if aligning { 0.0 } else { lw },
                torque: -ff + alpha * (lf + ff),
                compensation_torque: gf[k],
            };
            self.leader_cmd[k] = JointCommand {
                position: lt + alpha * (ft - lt),
                velocity: lw + alpha * (fw - lw),
                torque: -lf + alpha * (ff + lf),
                compensation_torque: gl[k],
            };
        }
    }

    /// The follower command as the dataset stores it: θref × J, ωref × J, τref × J, τcomp × J.
    pub fn write_follower_command(&self, out: &mut Vec<f32>) {
        out.clear();
        out.extend(self.follower_cmd.iter().map(|c| c.position));
        out.extend(self.follower_cmd.iter().map(|c| c.velocity));
        out.extend(self.follower_cmd.iter().map(|c| c.torque));
        out.extend(self.follower_cmd.iter().map(|c| c.compensation_torque));
    }
}
