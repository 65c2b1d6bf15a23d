//! `hpm teleop`: bilateral teleoperation until Ctrl-C or `--duration` (then, with a person at
//! the terminal, both arms hold until Enter), and the end-of-run summaries every command that
//! moves the arms prints.

use anyhow::{Context, Result};
use host::pair::PairLinks;
use host::task::TaskInfo;
use host::terminal::hold_until_released;
use host::wiring::RigArgs;
use host::wiring::{ctrl_c_flag, locate, LiveSlot, RigSlot, Setup};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tracing::info;

pub(crate) async fn teleop(
    args: RigArgs,
    task: PathBuf,
    duration: Option<f64>,
    live: Option<SocketAddr>,
) -> Result<()> {
    let stop = ctrl_c_flag();
    // A bad task file is an error before anything connects, on hardware too.
    let task_info = TaskInfo::load(locate(&task)).context("--task")?;
    let mut setup = Setup::open(&args, &task, args.seed).await?;
    setup.wait_ready().await?;
    let (robot, mut pair, rig) = setup.bilateral();
    let mut live = match LiveSlot::start(live, &robot).await {
        Ok(l) => l,
        Err(e) => {
            pair.links.shutdown().await;
            return Err(e);
        }
    };
    live.status(&pair, 0.0);
    let limit = duration.or_else(|| rig.present().then_some(task_info.duration));
    info!(
        "{}: {} boards per arm; engaging",
        robot.name,
        robot.boards().len()
    );
    let servo_period = 1.0 / f64::from(robot.boards.servo_hz);
    if let Err(e) = live.engage(&mut pair, servo_period).await {
        // The pair already sent Stop to every board; let the link tasks write it.
        pair.links.shutdown().await;
        return Err(e).context("safe start");
    }
    pair.links.reset_timing();
    let start = Instant::now();
    let period = 1.0 / f64::from(robot.boards.servo_hz);
    let mut ticks = 0u64;
    let result = loop {
        if stop.load(Ordering::SeqCst) {
            break Ok(());
        }
        if let Some(l) = limit {
            if ticks as f64 * period >= l {
                break Ok(());
            }
        }
        if let Err(e) = pair.cycle().await {
            break Err(e);
        }
        ticks += 1;
        live.pair(&pair, ticks as f64 * period);
    };
    if result.is_ok() {
        hold_until_released(&mut pair.links, &mut pair.coupling).await;
    }
    let stopped = pair.disengage(Duration::from_secs(1)).await;
    live.status(&pair, ticks as f64 * period);
    live.close().await;
    print_timing(&pair.links);
    print_run_end(
        "teleoperation",
        "both arms",
        ticks,
        period,
        start,
        stopped,
        &rig,
    );
    pair.links.shutdown().await;
    result.context("teleoperation stopped")?;
    Ok(())
}

/// The closing lines of a run: ticks, servo and wall time, whether every board confirmed
/// Stopped, and the rig's task outcome (if on the rig).
pub(crate) fn print_run_end(
    what: &str,
    who: &str,
    ticks: u64,
    period: f64,
    start: Instant,
    stopped: bool,
    rig: &RigSlot,
) {
    println!(
        "{what}: {ticks} ticks ({:.2} s servo time, {:.2} s wall), {who} {}",
        ticks as f64 * period,
        start.elapsed().as_secs_f64(),
        if stopped {
            "stopped"
        } else {
            "NOT confirmed stopped"
        }
    );
    if let Some(o) = rig.outcome() {
        println!("rig task outcome: {o}");
    }
}

pub(crate) fn print_timing(links: &PairLinks) {
    let c = links.cycle_summary();
    println!(
        "host cycle: {} cycles; command lateness {}; {} late (> period), {} incomplete",
        c.cycles, c.lateness, c.late, c.incomplete
    );
    println!(
        "  of which gathering (first → last telemetry of the tick): {}",
        c.gather
    );
    println!(
        "  of which host compute (last telemetry → commands queued): {}",
        c.compute
    );
    for (arm, board, s) in links.link_summaries() {
        println!(
            "  {arm:<8} board {board}: rtt {}, commands unechoed {:.3} %, telemetry lost {:.3} %, crc rejects {} host / {} board, reconnects {}",
            s.round_trip,
            100.0 * s.command_loss,
            100.0 * s.telemetry_loss,
            s.host_crc_rejects,
            s.board_crc_rejects,
            s.reconnects
        );
    }
}
