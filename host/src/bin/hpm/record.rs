//! `hpm record`: demonstrations recorded by teleoperation into a LeRobotDataset v3 folder.

use crate::wiring::{ctrl_c_flag, load_robot, locate, LiveSlot, RigSlot, Setup};
use crate::RigArgs;
use anyhow::{Context, Result};
use host::bilateral::{Bilateral, EngageOptions};
use host::state::ArmLayout;
use host::task::TaskInfo;
use indicatif::{ProgressBar, ProgressStyle};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;

/// `hpm record` without a live view.
#[cfg_attr(not(feature = "rig"), allow(dead_code))]
pub(crate) async fn record(
    args: RigArgs,
    task: PathBuf,
    episodes: usize,
    out: PathBuf,
    duration: Option<f64>,
) -> Result<()> {
    record_live(args, task, episodes, out, duration, None).await
}

/// `hpm record`, with the live view at `live` if given.
pub(crate) async fn record_live(
    args: RigArgs,
    task: PathBuf,
    episodes: usize,
    out: PathBuf,
    duration: Option<f64>,
    live: Option<SocketAddr>,
) -> Result<()> {
    let stop = ctrl_c_flag();
    let task_path = locate(&task);
    let info = TaskInfo::load(&task_path)
        .with_context(|| format!("reading task file {}", task_path.display()))?;
    let seconds = duration.unwrap_or(info.duration);
    let robot = load_robot(&args.robot)?;
    let layout = ArmLayout::of(&robot);
    let spec = host::record::spec_for(&robot, &layout.names);
    let mut writer = dataset::DatasetWriter::create_or_open(&out, &spec)
        .with_context(|| format!("opening dataset {}", out.display()))?;
    let first = writer.episode_count();
    let ticks = (seconds * spec.fps).round() as usize;
    let mut live = LiveSlot::start(live, &robot).await?;
    println!(
        "recording {episodes} episode(s) of {:?} ({seconds} s, {ticks} ticks) into {} (has {first} episodes)",
        info.name,
        out.display()
    );
    let all = ProgressBar::new((episodes * ticks) as u64);
    all.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} ticks  episode {msg}  {elapsed_precise} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut hardware_links: Option<Bilateral> = None;
    for e in 0..episodes {
        all.set_message(format!("{}/{episodes}", e + 1));
        // On the rig, a fresh rig per episode is the task reset (seeded per episode); on
        // hardware the links persist and the operator resets the scene.
        let (mut pair, rig) = match hardware_links.take() {
            Some(p) => {
                all.suspend(|| {
                    println!("reset the scene for episode {}, then press Enter", e + 1);
                    let mut line = String::new();
                    let _ = std::io::stdin().read_line(&mut line);
                });
                (p, RigSlot::none())
            }
            None => {
                let seed = args.seed.wrapping_add((first + e) as u64);
                let mut setup = Setup::open(&args, &task_path, seed).await?;
                setup.wait_ready().await?;
                let (_, pair, rig) = setup.bilateral();
                (pair, rig)
            }
        };
        let base = all.position();
        live.status(&pair, 0.0);
        let report = host::record::record_episode(
            &mut pair,
            &mut writer,
            &info.name,
            ticks,
            EngageOptions::default(),
            |n, tick| {
                live.tick(tick);
                all.set_position(base + n as u64);
                !stop.load(Ordering::SeqCst)
            },
            || rig.outcome().unwrap_or_else(|| "unlabelled".into()),
        )
        .await;
        live.status(&pair, seconds);
        match report {
            Ok(r) => all.suspend(|| {
                println!(
                    "episode {} committed: {} frames at {} fps, outcome {}, safe start {:.2} s{}",
                    r.index,
                    r.ticks,
                    spec.fps,
                    r.outcome,
                    r.engage_s,
                    if r.held_frames > 0 {
                        format!(
                            " ({} frames without telemetry hold the last values)",
                            r.held_frames
                        )
                    } else {
                        String::new()
                    }
                )
            }),
            Err(err) => {
                pair.links.shutdown().await;
                all.abandon();
                live.close().await;
                return Err(err).with_context(|| format!("episode {} of {}", e + 1, episodes));
            }
        }
        if rig.present() {
            pair.links.shutdown().await;
        } else {
            hardware_links = Some(pair);
        }
        if stop.load(Ordering::SeqCst) {
            break;
        }
    }
    all.finish();
    if let Some(p) = hardware_links {
        p.links.shutdown().await;
    }
    live.close().await;
    println!(
        "{}: {} episodes, {} ticks",
        out.display(),
        writer.episode_count(),
        writer.total_frames()
    );
    Ok(())
}
