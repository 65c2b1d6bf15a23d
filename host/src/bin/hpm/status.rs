//! `hpm status` (each board as found, and its loop timing) and `hpm bench-link`.

use crate::teleop::print_timing;
use anyhow::{bail, Context, Result};
use host::bilateral::EngageOptions;
use host::wiring::RigArgs;
use host::wiring::Setup;
use indicatif::ProgressBar;
use std::path::PathBuf;
use std::time::{Duration, Instant};

pub(crate) async fn status(args: RigArgs, task: PathBuf, window: f64) -> Result<()> {
    let mut setup = Setup::open_observer(&args, &task, args.seed).await?;
    setup.wait_ready().await?;
    let report = host::status::collect(&mut setup.links, Duration::from_secs_f64(window)).await?;
    print!("{}", report.to_table());
    setup.links.shutdown().await;
    Ok(())
}

pub(crate) async fn bench(args: RigArgs, task: PathBuf, seconds: f64) -> Result<()> {
    let mut setup = Setup::open(&args, &task, args.seed).await?;
    setup.wait_ready().await?;
    let (robot, mut pair, _rig) = setup.bilateral();
    if let Err(e) = pair.engage(EngageOptions::default()).await {
        // The pair already sent Stop to every board; let the link tasks write it.
        pair.links.shutdown().await;
        return Err(e).context("safe start");
    }
    pair.links.reset_timing();
    let ticks = (seconds * f64::from(robot.boards.servo_hz)).round() as u64;
    let bar = ProgressBar::new(ticks);
    let start = Instant::now();
    for _ in 0..ticks {
        pair.cycle().await.context("benchmark run")?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    pair.disengage(Duration::from_secs(1)).await;
    println!(
        "bench-link: {ticks} coupled ticks of {} ({} boards per arm) in {wall:.2} s wall ({:.0} ticks/s), transport {}",
        robot.name,
        robot.boards().len(),
        ticks as f64 / wall,
        if args.ptys {
            "rig ptys"
        } else if args.leader_ports.is_some() || args.follower_ports.is_some() {
            "serial/pty/tcp"
        } else {
            "in-process rig streams"
        }
    );
    print_timing(&pair.links);
    if ticks > 0 && pair.links.cycle_summary().cycles == 0 {
        bail!("no cycle completed");
    }
    pair.links.shutdown().await;
    Ok(())
}
