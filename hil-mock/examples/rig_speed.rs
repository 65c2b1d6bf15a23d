//! Lockstep speed of the whole rig: 2 arms × 7 emulated boards (the real firmware: 20 kHz FOC
//! current loops on sim-board's PMSM + inverter model, 1 kHz servo), the world physics, the
//! operator, driven through the protocol by the relay stand-in. Simulated seconds per wall
//! second, for the full electrical emulation and for the ideal current loop.
//!
//! `cargo run --release -p hpm-hil-mock --example rig_speed [-- SECONDS [TASK [MODE]]]
//! [--flush-subnormals]]`
//!
//! MODE (default all) is one of `full`, `full-1` (one electrical sub-step per PWM period;
//! sim-board solves driven and braked periods exactly in one step in both, so the two differ
//! only while a power stage is off or a phase open),
//! `ideal`, to time or profile one mode alone.
//!
//! Two measurements per mode:
//! - *one thread*: the rig core and the relay ([`hil_mock::relay::Teleop`]) stepped in
//!   lockstep on one core, bytes passed directly (no transport);
//! - *in-process rig*: [`Rig::spawn_in_process`] (rig thread) + [`teleoperate`] (this
//!   thread) over duplex streams, the lockstep clock doing the pacing.
//!
//! The one-thread run also prints a fingerprint of every byte the boards sent. With
//! `--flush-subnormals` (x86-64) that thread runs with flush-to-zero and denormals-are-zero
//! set: a fingerprint equal to the plain run's shows that no subnormal number arose in the rig's
//! arithmetic (any flushed one would change a result), so subnormals cannot be what slows
//! the rig on a CPU that takes microcode assists on them; the speed is printed beside it.
use std::time::Instant;

use hil_mock::relay::{teleoperate, Teleop};
use hil_mock::rig::{Clock, Rig, RigOptions};
use hil_mock::task::Task;
use robot::Robot;

/// CPU time this thread has run, s (Linux `/proc/thread-self/schedstat`), so the figure does
/// not depend on what else the machine runs; `None` elsewhere.
fn thread_cpu_time() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// The three ways of emulating the current loop that are measured.
#[derive(Debug, Clone, Copy)]
enum Mode {
    /// Full electrical, sim-board's default sub-steps (4 per PWM period when freewheeling).
    Full,
    /// Full electrical, one electrical sub-step per PWM period when freewheeling.
    FullOneSubstep,
    /// Ideal current loop.
    Ideal,
}

fn options(mode: Mode) -> RigOptions {
    RigOptions {
        clock: Clock::Lockstep,
        ideal_current_loop: matches!(mode, Mode::Ideal),
        electrical_substep: matches!(mode, Mode::FullOneSubstep).then_some(50e-6),
        seed: 7,
        ..RigOptions::default()
    }
}

/// Steps the core and the relay on this thread until `seconds` of episode time.
fn one_thread(
    robot: &Robot,
    task: &Task,
    ideal: Mode,
    seconds: f64,
    flush: bool,
) -> anyhow::Result<()> {
    if flush {
        return learn::bench::with_subnormals_flushed(|| {
            one_thread(robot, task, ideal, seconds, false)
        })
        .unwrap_or_else(|| anyhow::bail!("--flush-subnormals: no SSE control register here"));
    }
    let mut fingerprint = learn::bench::FNV_START;
    let mut rig = Rig::new(robot.clone(), task.clone(), options(ideal))?;
    let core = rig.core_mut();
    let specs: Vec<_> = core
        .slots()
        .iter()
        .map(|s| (s.arm, s.info.id, s.info.joints.clone()))
        .collect();
    let mut teleop = Teleop::new(robot, &specs);
    let mut to_boards: Vec<(usize, Vec<u8>)> = Vec::new();
    teleop.start(&mut |i, b| to_boards.push((i, b.to_vec())));
    let mut buf = vec![0u8; 4096];
    let t0 = Instant::now();
    let mut started = None;
    while core.episode_time() < seconds {
        for (i, b) in to_boards.drain(..) {
            core.receive(i, &b);
        }
        core.step();
        if started.is_none() && core.episode_started() {
            started = Some((Instant::now(), core.timing(), thread_cpu_time()));
        }
        for i in 0..specs.len() {
            loop {
                let n = core.transmit(i, &mut buf);
                if n == 0 {
                    break;
                }
                fingerprint = learn::bench::fnv1a(fingerprint, &buf[..n]);
                teleop.receive(i, &buf[..n], &mut |k, b| to_boards.push((k, b.to_vec())));
            }
        }
        if core.tick().is_multiple_of(200) && !teleop.session_started() {
            teleop.retry(&mut |k, b| to_boards.push((k, b.to_vec())));
        }
        if core.tick() > 1_000_000 {
            anyhow::bail!("the session never started");
        }
    }
    let (t_start, timing0, cpu0) = started.unwrap_or((t0, Default::default(), None));
    let wall = t_start.elapsed().as_secs_f64();
    let cpu = match (cpu0, thread_cpu_time()) {
        (Some(a), Some(b)) => b - a,
        _ => wall,
    };
    let timing = core.timing();
    let boards = timing.boards - timing0.boards;
    let world = timing.world - timing0.world;
    println!(
        "  one thread{}:       {:6.2} simulated s per CPU s on one core ({:6.2} per wall s; {:.2} s episode, {:.2} s CPU; boards {:.0} %, world {:.0} %, relay+bytes {:.0} % of wall); boards' bytes {fingerprint:016x}",
        if learn::bench::flushes_subnormals() { ", FTZ+DAZ" } else { "" },
        core.episode_time() / cpu,
        core.episode_time() / wall,
        core.episode_time(),
        cpu,
        100.0 * boards / wall,
        100.0 * world / wall,
        100.0 * (wall - boards - world) / wall,
    );
    Ok(())
}

/// The threaded in-process rig with the async relay.
fn in_process(robot: &Robot, task: &Task, ideal: Mode, seconds: f64) -> anyhow::Result<()> {
    let rig = Rig::new(robot.clone(), task.clone(), options(ideal))?;
    let mut handle = rig.spawn_in_process()?;
    let ports = handle.ports();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let mut t_start = None;
    runtime.block_on(async {
        let started = async {
            handle.wait_episode_time(0.0).await;
            t_start = Some(Instant::now());
            handle.wait_episode_time(seconds).await;
        };
        teleoperate(robot, ports, started).await
    });
    let wall = t_start.map_or(0.0, |t| t.elapsed().as_secs_f64());
    let status = handle.status();
    let report = handle.stop();
    println!(
        "  in-process rig:   {:6.2} simulated s per wall s ({:.2} s episode in {:.2} s; {} lockstep timeouts)",
        status.episode_time / wall,
        status.episode_time,
        wall,
        report.lockstep_timeouts
    );
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let flag = "--flush-subnormals";
    let flush = std::env::args().any(|a| a == flag);
    let mut args = std::env::args().skip(1).filter(|a| a != flag);
    let seconds: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(3.0);
    let task_path = args
        .next()
        .unwrap_or_else(|| "tasks/pick-place-right-to-left.toml".into());
    let robot = Robot::load("robots/crane-x7.toml")?;
    let task = Task::load(&task_path)?;
    println!(
        "rig_speed: {} boards per arm, servo {} Hz, task {}, {seconds} s of episode",
        robot.boards().len(),
        robot.boards.servo_hz,
        task.name
    );
    let modes: Vec<Mode> = match args.next().as_deref() {
        None | Some("all") => vec![Mode::Full, Mode::FullOneSubstep, Mode::Ideal],
        Some("full") => vec![Mode::Full],
        Some("full-1") => vec![Mode::FullOneSubstep],
        Some("ideal") => vec![Mode::Ideal],
        Some(other) => anyhow::bail!("unknown mode {other:?}: use all, full, full-1 or ideal"),
    };
    for ideal in modes {
        println!("{}", options(ideal).describe());
        one_thread(&robot, &task, ideal, seconds, false)?;
        if flush {
            one_thread(&robot, &task, ideal, seconds, true)?;
        }
        in_process(&robot, &task, ideal, seconds)?;
    }
    Ok(())
}
