//! Moving one joint at the bench, the rest of the robot holding (PositionHold): a jog — a
//! small move at a safe speed, tracked by the arm's boards in follower mode — and a torque
//! test — a small torque on one joint for a moment, to see that it turns the way its sign
//! says. Both check every cycle for faults, lost links and boards out of their mode (which
//! stops both arms), and leave both arms energised: the caller holds or stops them.

use crate::bilateral::{arm_and_wait, Bilateral, EngageOptions};
use crate::error::HostError;
use crate::link::ArmSide;
use protocol::{ArmMode, JointCommand, Mode};

/// A jog of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jog {
    /// The arm moved (the other one holds).
    pub arm: ArmSide,
    /// Active-joint index (the state's order, [`crate::state::ArmLayout::names`]).
    pub joint: usize,
    /// How far to move it, rad (signed).
    pub by: f32,
    /// Reference speed, rad/s (> 0).
    pub speed: f32,
}

/// How a jog went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JogReport {
    /// The joint's angle before, rad.
    pub start: f32,
    /// Where it was asked to go, rad.
    pub target: f32,
    /// Where it was at the end (after the reference stopped and half a second to settle),
    /// rad.
    pub reached: f32,
    /// Largest distance between the joint and its moving reference, rad.
    pub max_lag: f32,
    /// Largest move of any other joint of the arm, rad.
    pub others_moved: f32,
    /// Largest move of any joint of the other arm (holding; an operator's hand may push a
    /// leader), rad.
    pub other_arm_moved: f32,
    /// Servo cycles it took.
    pub cycles: u64,
}

/// A torque test of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueTest {
    /// The arm whose joint is tested (the other one holds).
    pub arm: ArmSide,
    /// Active-joint index.
    pub joint: usize,
    /// Torque added to its gravity compensation, N·m (signed).
    pub torque: f32,
    /// For how many servo cycles.
    pub cycles: u64,
    /// Stop the test early once any joint of the arm turns faster than this, rad/s.
    pub speed_limit: f32,
}

/// What a torque test measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueReport {
    /// The joint's move over the test, rad (its sign should be the torque's).
    pub moved: f32,
    /// Its fastest speed, rad/s.
    pub peak_speed: f32,
    /// Largest move of any other joint of the arm, rad (they only float on gravity
    /// compensation meanwhile).
    pub others_moved: f32,
    /// Servo cycles the torque was applied.
    pub cycles: u64,
    /// Ended early at [`TorqueTest::speed_limit`].
    pub stopped_at_speed_limit: bool,
}

impl TorqueReport {
    /// Whether the joint turned the way the torque's sign says.
    pub fn direction_matches(&self, torque: f32) -> bool {
        self.moved * torque > 0.0
    }
}

/// Half a second at `hz`: how long a jog lets the joint settle after its reference stopped.
fn settle_cycles(hz: u32) -> u64 {
    u64::from(hz / 2)
}

/// Moves one joint by [`Jog::by`] at [`Jog::speed`] (the arm's boards in follower mode
/// track a reference that ramps there, every other joint's reference where it was), the
/// other arm in PositionHold. The caller checks `by` and `speed` against the joint's limits.
pub async fn jog(pair: &mut Bilateral, jog: &Jog, servo_hz: u32) -> Result<JogReport, HostError> {
    let other = other(jog.arm);
    arm_and_wait(
        &mut pair.links,
        &[
            (jog.arm, ArmMode::BilateralFollower),
            (other, ArmMode::PositionHold),
        ],
        EngageOptions::default().arm_timeout,
    )
    .await?;
    let start = pair.links.state(jog.arm).theta.clone();
    let start_other = pair.links.state(other).theta.clone();
    let j = jog.joint;
    let dt = 1.0 / servo_hz.max(1) as f32;
    let ramp = ((jog.by.abs() / jog.speed.max(1e-6)) / dt).ceil().max(1.0) as u64;
    let total = ramp + settle_cycles(servo_hz);
    let target = start[j] + jog.by;
    let (mut max_lag, mut others_moved, mut other_arm_moved) = (0.0f32, 0.0f32, 0.0f32);
    let mut reference = start.clone();
    for k in 1..=total {
        let s = (k.min(ramp) as f32) / ramp as f32;
        reference[j] = start[j] + jog.by * s;
        let velocity = if k < ramp {
            jog.by.signum() * jog.speed
        } else {
            0.0
        };
        let mut cmds = pair.hold_commands(jog.arm);
        for (c, &position) in cmds.iter_mut().zip(&reference) {
            c.position = position;
        }
        cmds[j].velocity = velocity;
        step(pair, jog.arm, &cmds, Mode::BilateralFollower).await?;
        let now = &pair.links.state(jog.arm).theta;
        max_lag = max_lag.max((now[j] - reference[j]).abs());
        others_moved = others_moved.max(moved_except(now, &start, Some(j)));
        other_arm_moved = other_arm_moved.max(moved_except(
            &pair.links.state(other).theta,
            &start_other,
            None,
        ));
    }
    Ok(JogReport {
        start: start[j],
        target,
        reached: pair.links.state(jog.arm).theta[j],
        max_lag,
        others_moved,
        other_arm_moved,
        cycles: total,
    })
}

/// Applies [`TorqueTest::torque`] on top of gravity compensation to one joint for
/// [`TorqueTest::cycles`] (the arm's boards in Torque mode, its other joints on gravity
/// compensation alone), the other arm in PositionHold; ends early at the speed limit. The
/// caller checks the torque against the joint's limit and keeps the test short.
pub async fn torque_test(
    pair: &mut Bilateral,
    test: &TorqueTest,
) -> Result<TorqueReport, HostError> {
    let other = other(test.arm);
    arm_and_wait(
        &mut pair.links,
        &[(test.arm, ArmMode::Torque), (other, ArmMode::PositionHold)],
        EngageOptions::default().arm_timeout,
    )
    .await?;
    let start = pair.links.state(test.arm).theta.clone();
    let j = test.joint;
    let mut report = TorqueReport {
        moved: 0.0,
        peak_speed: 0.0,
        others_moved: 0.0,
        cycles: 0,
        stopped_at_speed_limit: false,
    };
    while report.cycles < test.cycles {
        let mut cmds = pair.hold_commands(test.arm);
        cmds[j].torque = test.torque;
        step(pair, test.arm, &cmds, Mode::Torque).await?;
        report.cycles += 1;
        let state = pair.links.state(test.arm);
        report.moved = state.theta[j] - start[j];
        report.peak_speed = report.peak_speed.max(state.omega[j].abs());
        report.others_moved = report
            .others_moved
            .max(moved_except(&state.theta, &start, Some(j)));
        if state.omega.iter().any(|w| w.abs() > test.speed_limit) {
            report.stopped_at_speed_limit = true;
            break;
        }
    }
    Ok(report)
}

/// The arm that is not `arm`.
fn other(arm: ArmSide) -> ArmSide {
    match arm {
        ArmSide::Leader => ArmSide::Follower,
        ArmSide::Follower => ArmSide::Leader,
    }
}

/// Largest move of any joint but `skip` from `from`, rad.
fn moved_except(now: &[f32], from: &[f32], skip: Option<usize>) -> f32 {
    now.iter()
        .zip(from)
        .enumerate()
        .filter(|(i, _)| Some(*i) != skip)
        .fold(0.0, |m, (_, (a, b))| m.max((a - b).abs()))
}

/// One servo cycle: `cmds` to `arm` (expected in `mode`), the other arm held in
/// PositionHold where it is. A fault, a link lost or a board out of its mode stops both arms
/// and is returned.
async fn step(
    pair: &mut Bilateral,
    arm: ArmSide,
    cmds: &[JointCommand],
    mode: Mode,
) -> Result<(), HostError> {
    let other = other(arm);
    pair.links.send(arm, cmds);
    let hold = pair.hold_commands(other);
    pair.links.send(other, &hold);
    let links = &mut pair.links;
    let check = links.control_cycle(true).await.err().or_else(|| {
        links.fault().or_else(|| {
            links
                .off_mode(arm, mode)
                .or_else(|| links.off_mode(other, Mode::PositionHold))
        })
    });
    if let Some(e) = check {
        links.stop_all();
        return Err(e);
    }
    links.finish_cycle();
    Ok(())
}
