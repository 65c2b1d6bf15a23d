//! `hil-mock`: the emulated two-arm rig behind one pty per board.
//!
//! ```text
//! hil-mock [--robot robots/crane-x7.toml] [--task tasks/pick-place-right-to-left.toml]
//!          [--variant NAME] [--lockstep] [--faults FILE|SPEC] [--seed N]
//!          [--ideal-current-loop] [--duration SECONDS]
//! ```
//!
//! Prints the pty path of every board (one line each: arm, board id, joints, path), then runs
//! until stopped (Ctrl-C), or until the episode has run `--duration` seconds, and prints the
//! task outcome and what the link faults did.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use hil_mock::link_faults::LinkFaults;
use hil_mock::rig::{Clock, Rig, RigOptions};
use hil_mock::task::Task;
use robot::Robot;

/// The emulated two-arm rig (leader + follower, one emulated board per robot board) behind
/// ptys that speak the board protocol.
#[derive(Debug, Parser)]
#[command(name = "hil-mock", version)]
struct Args {
    /// Robot description file (one arm; the rig has two of it).
    #[arg(long, default_value = "robots/crane-x7.toml")]
    robot: String,
    /// Task file.
    #[arg(long, default_value = "tasks/pick-place-right-to-left.toml")]
    task: String,
    /// Task variant (e.g. `execution`).
    #[arg(long)]
    variant: Option<String>,
    /// Lockstep virtual time (deterministic) instead of real time.
    #[arg(long)]
    lockstep: bool,
    /// Link faults: a TOML fault file, or an inline spec such as
    /// `corrupt=1e-5,drop=0.001,latency=2ms,jitter=1ms,loss=follower:3@2s+0.5s,reset=leader:1@3s`.
    #[arg(long)]
    faults: Option<String>,
    /// Seed of everything random.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Skip the 20 kHz FOC emulation (torque = iq·kt·gear).
    #[arg(long)]
    ideal_current_loop: bool,
    /// Lockstep: after this many seconds (wall) without a command from the host, stop
    /// waiting for it and run on (a host that died behind a pty is not seen otherwise: the
    /// rig holds the pty open). Default 30 s, far beyond any stall of a live host.
    #[arg(long)]
    host_timeout: Option<f64>,
    /// Stop after this much episode time, s (default: run until Ctrl-C). The episode starts
    /// when a host has armed every board; until then the arms are held at the start pose.
    #[arg(long)]
    duration: Option<f64>,
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hil-mock: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let robot = Robot::load(&args.robot)?;
    let mut task = Task::load(&args.task)?;
    if let Some(v) = &args.variant {
        task = task.with_variant(v)?;
    }
    let link_faults = match &args.faults {
        Some(f) => LinkFaults::from_arg(f)?,
        None => LinkFaults::default(),
    };
    if let Some(d) = args.duration {
        anyhow::ensure!(d.is_finite() && d > 0.0, "--duration = {d}: must be > 0");
    }
    if let Some(t) = args.host_timeout {
        anyhow::ensure!(
            t.is_finite() && t > 0.0,
            "--host-timeout = {t}: must be > 0"
        );
    }
    let options = RigOptions {
        seed: args.seed,
        clock: if args.lockstep {
            Clock::Lockstep
        } else {
            Clock::RealTime
        },
        link_faults,
        ideal_current_loop: args.ideal_current_loop,
        lockstep_timeout: args.host_timeout.map_or(
            hil_mock::rig::LOCKSTEP_HOST_BACKSTOP,
            std::time::Duration::from_secs_f64,
        ),
        ..RigOptions::default()
    };
    println!(
        "hil-mock: robot {} ({}), task {}",
        robot.name, args.robot, task.name
    );
    println!("hil-mock: {}", options.describe());
    let handle = Rig::new(robot, task, options)?
        .spawn_ptys()
        .context("starting the rig")?;
    for p in handle.ptys() {
        println!(
            "{} board {} joints {:?}: {}",
            p.arm.name(),
            p.board_id,
            p.joints,
            p.path
        );
    }
    println!("hil-mock: running; Ctrl-C stops");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        match args.duration {
            Some(d) => tokio::select! {
                _ = handle.wait_episode_time(d) => {}
                _ = tokio::signal::ctrl_c() => {}
            },
            None => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    });
    let outcome = handle.outcome();
    let status = handle.status();
    let report = handle.stop();
    println!(
        "hil-mock: {} ticks ({:.2} s simulated in {:.2} s, {:.2}× real time), episode {:.2} s: {:?}",
        report.ticks,
        report.simulated,
        report.wall,
        report.speed(),
        status.episode_time,
        outcome
    );
    if report.lockstep_timeouts > 0 || report.late_ticks > 0 || report.overflowed_to_host > 0 {
        println!(
            "hil-mock: {} lockstep timeouts, {} late ticks, {} bytes to the host dropped unread",
            report.lockstep_timeouts, report.late_ticks, report.overflowed_to_host
        );
    }
    for (arm, id, c) in &report.faults {
        if *c != Default::default() {
            println!("hil-mock: {} board {id} faults: {c:?}", arm.name());
        }
    }
    if let Some(e) = report.error {
        anyhow::bail!(e);
    }
    Ok(())
}
