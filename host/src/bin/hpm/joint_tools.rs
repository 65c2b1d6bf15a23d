//! `hpm jog` and `hpm torque-test`: one joint moved at the bench, the rest of the robot
//! holding; checked against the robot file's limits before anything is energised. Both end
//! holding both arms until Enter when a person is at the terminal, then Stop.

use anyhow::{bail, Context, Result};
use host::bench_moves::{self, Jog, TorqueTest};
use host::bilateral::Bilateral;
use host::link::ArmSide;
use host::state::ArmLayout;
use host::terminal::hold_until_released;
use host::wiring::RigArgs;
use host::wiring::Setup;
use robot::description::Limits;
use robot::Robot;
use std::path::PathBuf;
use std::time::Duration;

/// Which joint of which arm, on which boards.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct JointArgs {
    #[command(flatten)]
    pub(crate) rig: RigArgs,
    /// Task file (rig only: the scene).
    #[arg(long, default_value = "tasks/pick-place-right-to-left.toml")]
    pub(crate) task: PathBuf,
    /// Which arm.
    #[arg(long, default_value = "follower", value_parser = ["leader", "follower"])]
    pub(crate) arm: String,
    /// Joint name (an active joint of the robot file).
    #[arg(long)]
    pub(crate) joint: String,
}

/// The fastest jog, rad/s, whatever the robot file allows.
pub(crate) const JOG_SPEED_MAX: f64 = 0.5;
/// The longest jog, rad.
pub(crate) const JOG_MAX: f64 = 0.5;
/// The longest torque test, s.
pub(crate) const TORQUE_TEST_MAX_S: f64 = 1.0;

/// The robot file, and which joint of which arm the flags name, with its limits: the joint
/// must be active.
fn joint(j: &JointArgs) -> Result<(Robot, ArmSide, usize, Limits)> {
    let robot = host::wiring::load_robot(&j.rig.robot)?;
    let arm = match j.arm.as_str() {
        "leader" => ArmSide::Leader,
        _ => ArmSide::Follower,
    };
    let layout = ArmLayout::of(&robot);
    let Some(k) = layout.names.iter().position(|n| *n == j.joint) else {
        bail!(
            "--joint {}: not an active joint of {} (active: {})",
            j.joint,
            robot.name,
            layout.names.join(", ")
        );
    };
    let limits = robot.joints[layout.active[k]].limits;
    Ok((robot, arm, k, limits))
}

/// Opens the rig or the boards, runs `f` on the pair, then holds until Enter (a person at
/// the terminal) and stops.
async fn with_pair<T>(
    args: &RigArgs,
    task: &std::path::Path,
    f: impl AsyncFnOnce(&mut Bilateral, u32) -> Result<T>,
) -> Result<T> {
    let mut setup = Setup::open(args, task, args.seed).await?;
    setup.wait_ready().await?;
    let (robot, mut pair, _rig) = setup.bilateral();
    let result = f(&mut pair, robot.boards.servo_hz).await;
    if result.is_ok() {
        hold_until_released(&mut pair.links, &mut pair.coupling).await;
    }
    pair.disengage(Duration::from_secs(1)).await;
    pair.links.shutdown().await;
    result
}

/// `hpm jog`.
pub(crate) async fn jog(j: JointArgs, by: f64, speed: f64) -> Result<()> {
    let (_, side, k, limits) = joint(&j)?;
    let JointArgs {
        rig: args,
        task,
        arm,
        joint: name,
    } = j;
    if !(by.is_finite() && by != 0.0 && by.abs() <= JOG_MAX) {
        bail!("--by {by}: must be non-zero and at most {JOG_MAX} rad either way");
    }
    let top = JOG_SPEED_MAX.min(limits.velocity_max);
    if !(speed > 0.0 && speed <= top) {
        bail!("--speed {speed}: must be in (0, {top}] rad/s ({name}'s velocity_max and the jog limit)");
    }
    let spec = Jog {
        arm: side,
        joint: k,
        by: by as f32,
        speed: speed as f32,
    };
    let report = with_pair(&args, &task, async |pair: &mut Bilateral, hz| {
        let start = f64::from(pair.links.state(side).theta[k]);
        if !(limits.position_min..=limits.position_max).contains(&(start + by)) {
            bail!(
                "--by {by}: {name} is at {start:.3} rad, and {:.3} is outside its limits [{}, {}]",
                start + by,
                limits.position_min,
                limits.position_max
            );
        }
        bench_moves::jog(pair, &spec, hz)
            .await
            .context("jog stopped")
    })
    .await?;
    println!(
        "{arm} {name}: {:.4} → {:.4} rad asked, reached {:.4} rad (off by {:.4}); largest lag \
         behind the reference {:.4} rad; the arm's other joints moved at most {:.4} rad, the \
         other arm's {:.4} rad; {} cycles",
        report.start,
        report.target,
        report.reached,
        (report.reached - report.target).abs(),
        report.max_lag,
        report.others_moved,
        report.other_arm_moved,
        report.cycles
    );
    Ok(())
}

/// `hpm torque-test`.
pub(crate) async fn torque_test(j: JointArgs, torque: f64, duration: f64) -> Result<()> {
    let (robot, side, k, limits) = joint(&j)?;
    let JointArgs {
        rig: args,
        task,
        arm,
        joint: name,
    } = j;
    if !(torque.is_finite() && torque != 0.0 && torque.abs() <= limits.torque_max) {
        bail!(
            "--torque {torque}: must be non-zero and at most {name}'s torque_max ({} N·m) either way",
            limits.torque_max
        );
    }
    if !(duration > 0.0 && duration <= TORQUE_TEST_MAX_S) {
        bail!("--duration {duration}: must be in (0, {TORQUE_TEST_MAX_S}] s");
    }
    let cycles = (duration * f64::from(robot.boards.servo_hz))
        .round()
        .max(1.0) as u64;
    let spec = TorqueTest {
        arm: side,
        joint: k,
        torque: torque as f32,
        cycles,
        speed_limit: (JOG_SPEED_MAX * 4.0).min(limits.velocity_max) as f32,
    };
    let report = with_pair(&args, &task, async |pair: &mut Bilateral, _| {
        bench_moves::torque_test(pair, &spec)
            .await
            .context("torque test stopped")
    })
    .await?;
    println!(
        "{arm} {name}: {torque:+} N·m for {} cycles{}: moved {:+.4} rad ({}), peak speed {:.3} \
         rad/s; other joints moved at most {:.4} rad",
        report.cycles,
        if report.stopped_at_speed_limit {
            format!(" (ended early at {} rad/s)", spec.speed_limit)
        } else {
            String::new()
        },
        report.moved,
        if report.direction_matches(spec.torque) {
            "the torque's direction"
        } else {
            "AGAINST the torque's direction: check the motor's phase order and the encoder direction"
        },
        report.peak_speed,
        report.others_moved
    );
    Ok(())
}
