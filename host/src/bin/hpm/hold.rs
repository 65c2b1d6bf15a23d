//! `hpm hold`: both arms hold their pose (PositionHold, gravity compensation streamed) until
//! Enter or Ctrl-C, or for `--duration` seconds of the boards' clock; then Stop, and how far
//! each arm drifted.

use crate::teleop::print_timing;
use anyhow::{Context, Result};
use host::pair::Deadline;
use host::terminal::Terminal;
use host::wiring::RigArgs;
use host::wiring::Setup;
use std::path::PathBuf;
use std::time::{Duration, Instant};

pub(crate) async fn hold(args: RigArgs, task: PathBuf, duration: Option<f64>) -> Result<()> {
    let mut setup = Setup::open(&args, &task, args.seed).await?;
    setup.wait_ready().await?;
    let (_, mut pair, _rig) = setup.bilateral();
    let mut term = Terminal::start();
    let limit = duration.map(|s| Deadline::start(&pair.links, Duration::from_secs_f64(s)));
    match &limit {
        Some(_) => println!("both arms holding for {} s", duration.unwrap_or_default()),
        None => println!("both arms holding; press Enter (or Ctrl-C) to power them off"),
    }
    let start = Instant::now();
    // Enter or Ctrl-C; with stdin closed (nobody to press Enter), Ctrl-C only.
    let until = async {
        if term.line().await.is_none() && term.closed {
            let _ = tokio::signal::ctrl_c().await;
        }
    };
    let held = pair
        .hold_until(until, |l| limit.as_ref().is_some_and(|d| d.expired(l)))
        .await;
    let stopped = pair.disengage(Duration::from_secs(1)).await;
    print_timing(&pair.links);
    pair.links.shutdown().await;
    let (_, report) = held.context("holding both arms")?;
    println!(
        "held {} servo cycles ({:.2} s wall); largest joint drift: leader {:.4} rad, follower {:.4} rad; both arms {}",
        report.cycles,
        start.elapsed().as_secs_f64(),
        report.leader_drift,
        report.follower_drift,
        if stopped { "stopped" } else { "NOT confirmed stopped" }
    );
    Ok(())
}
