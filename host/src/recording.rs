//! A recording session (`hpm record`): demonstrations recorded by teleoperation into a
//! LeRobotDataset v3 folder, episode after episode.
//!
//! At the bench the operator types a key and Enter while an episode records: `s` success,
//! `f` failure, `d` discard and record it again, Enter alone ends it now, `q` ends the
//! session. An episode that reaches its length (an upper bound) or is ended by Enter is
//! labelled by the rig's success detector, or else asked for while both arms hold. Ctrl-C
//! ends the session the same way as `q`: every finished episode is kept, the current one is
//! asked about. On hardware, both arms hold while the operator resets the scene and at the
//! end of the session, until Enter.

use crate::bilateral::{Bilateral, EngageOptions};
use crate::record::{Ending, OperatorKey, Verdict};
use crate::state::ArmLayout;
use crate::task::TaskInfo;
use crate::terminal::{hold_for_enter, Terminal};
use crate::wiring::{ctrl_c_flag, load_robot, locate, LiveSlot, RigArgs, RigSlot, Setup};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;

/// What one recording session records.
#[derive(Debug, Clone)]
pub struct SessionPlan {
    /// Task file (on the rig: the scene and what the scripted operator does).
    pub task: PathBuf,
    /// Episodes to keep (a discarded one is recorded again).
    pub episodes: usize,
    /// The dataset folder (created, or appended to).
    pub out: PathBuf,
    /// Longest episode, s (default: the task's duration).
    pub duration: Option<f64>,
    /// A Foxglove live view on this address (feature `foxglove`).
    pub live: Option<SocketAddr>,
}

/// Asks how an episode went until the answer is one (`s`, `f` or `d`); at the end of input
/// or on Ctrl-C it is kept unlabelled (nothing recorded is lost to a closed terminal).
async fn ask_verdict(term: &mut Terminal, ending: Ending, bar: &ProgressBar) -> Verdict {
    let why = match ending {
        Ending::Length => "reached its length",
        _ => "ended",
    };
    bar.suspend(|| {
        println!("episode {why}; both arms holding. s⏎ success, f⏎ failure, d⏎ discard it")
    });
    loop {
        let Some(line) = term.line().await else {
            return Verdict::Keep("unlabelled".into());
        };
        match OperatorKey::parse(&line) {
            Some(OperatorKey::Success) => return Verdict::Keep("success".into()),
            Some(OperatorKey::Failure) => return Verdict::Keep("failure".into()),
            Some(OperatorKey::Discard) => return Verdict::Discard,
            _ => bar.suspend(|| println!("type s, f or d, then Enter")),
        }
    }
}

/// Records `plan.episodes` kept episodes on the boards of `args`, the operator's keys read
/// from `keys` (none: the rig's detector labels every episode, nobody is asked). See the
/// module documentation.
pub async fn record_session(
    args: &RigArgs,
    plan: SessionPlan,
    keys: Option<Terminal>,
) -> Result<()> {
    let SessionPlan {
        task,
        episodes,
        out,
        duration,
        live,
    } = plan;
    let stop = ctrl_c_flag();
    let task_path = locate(&task);
    let info = TaskInfo::load(&task_path)
        .with_context(|| format!("reading task file {}", task_path.display()))?;
    let seconds = duration.unwrap_or(info.duration);
    let robot = load_robot(&args.robot)?;
    let layout = ArmLayout::of(&robot);
    let spec = crate::record::spec_for(&robot, &layout.names);
    let mut writer = dataset::DatasetWriter::create_or_open(&out, &spec)
        .with_context(|| format!("opening dataset {}", out.display()))?;
    let first = writer.episode_count();
    let ticks = (seconds * spec.fps).round() as usize;
    let mut live = LiveSlot::start(live, &robot).await?;
    println!(
        "recording {episodes} episode(s) of {:?} (up to {seconds} s, {ticks} frames) into {} (has {first} episodes)",
        info.name,
        out.display()
    );
    let attended = keys.as_ref().is_some_and(|k| k.attended);
    if attended {
        println!("while recording: s⏎ success, f⏎ failure, d⏎ discard and redo, ⏎ end now, q⏎ end the session");
    }
    // One owner at a time: the keys while frames record, the question after (never both).
    let term = keys.map(tokio::sync::Mutex::new);
    let all = ProgressBar::new((episodes * ticks) as u64);
    all.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames  episode {msg}  {elapsed_precise} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut hardware_links: Option<Bilateral> = None;
    let (mut committed, mut attempts, mut discarded) = (0usize, 0usize, 0usize);
    let mut quit = false;
    while committed < episodes && !quit {
        let e = committed;
        all.set_message(format!("{}/{episodes}", e + 1));
        // On the rig, a fresh rig per episode is the task reset (seeded per attempt); on
        // hardware the links persist and the operator resets the scene while the arms hold.
        let (mut pair, rig) = match hardware_links.take() {
            Some(mut p) => {
                let go = match &term {
                    Some(t) => {
                        let prompt = format!(
                            "reset the scene for episode {}, then press Enter (q⏎ ends the session); both arms holding",
                            e + 1
                        );
                        hold_for_enter(
                            &mut p.links,
                            &mut p.coupling,
                            &mut *t.lock().await,
                            &prompt,
                            &all,
                        )
                        .await?
                    }
                    None => true,
                };
                if !go || stop.load(Ordering::SeqCst) {
                    hardware_links = Some(p);
                    break;
                }
                (p, RigSlot::none())
            }
            None => {
                let seed = args.seed.wrapping_add((first + attempts) as u64);
                let mut setup = Setup::open(args, &task_path, seed).await?;
                setup.wait_ready().await?;
                let (_, pair, rig) = setup.bilateral();
                (pair, rig)
            }
        };
        attempts += 1;
        if let Some(t) = &term {
            t.lock().await.drain();
        }
        // Progress counts committed episodes' frames: a discarded one starts over.
        let base = (e * ticks) as u64;
        live.status(&pair, 0.0);
        let report = crate::record::record_episode(
            &mut pair,
            &mut writer,
            &info.name,
            ticks,
            EngageOptions::default(),
            |n, tick| {
                live.tick(tick);
                all.set_position(base + n as u64);
                if stop.load(Ordering::SeqCst) {
                    return Some(OperatorKey::Quit);
                }
                term.as_ref()
                    .and_then(|t| t.try_lock().ok().and_then(|mut t| t.key()))
            },
            || {
                // Nobody to ask once the input is closed: unlabelled.
                let closed = term
                    .as_ref()
                    .is_none_or(|t| t.try_lock().is_ok_and(|t| t.closed));
                rig.outcome()
                    .or_else(|| closed.then(|| "unlabelled".to_string()))
            },
            |ending| {
                let (term, all) = (&term, &all);
                async move {
                    match term {
                        Some(t) => ask_verdict(&mut *t.lock().await, ending, all).await,
                        None => Verdict::Keep("unlabelled".into()),
                    }
                }
            },
        )
        .await;
        live.status(&pair, seconds);
        match report {
            Ok(r) => {
                quit = r.ending.quits() || stop.load(Ordering::SeqCst);
                all.suspend(|| match (&r.index, &r.outcome) {
                    (Some(index), Some(outcome)) => println!(
                        "episode {index} committed: {} frames at {} fps, outcome {outcome}, safe start {:.2} s{}",
                        r.ticks,
                        spec.fps,
                        r.engage_s,
                        if r.held_frames > 0 {
                            format!(
                                " ({} frames without telemetry hold the last values)",
                                r.held_frames
                            )
                        } else {
                            String::new()
                        }
                    ),
                    _ => println!(
                        "episode {}/{episodes} discarded ({} frames){}",
                        e + 1,
                        r.ticks,
                        if quit { "" } else { "; recording it again" }
                    ),
                });
                if r.index.is_some() {
                    committed += 1;
                } else {
                    discarded += 1;
                }
            }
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
    }
    all.finish();
    if let Some(mut p) = hardware_links {
        // The session's last word: the arms hold until the operator lets them go.
        if let Some(t) = term.as_ref() {
            let prompt = "both arms holding; press Enter to power them off";
            if let Err(e) = hold_for_enter(
                &mut p.links,
                &mut p.coupling,
                &mut *t.lock().await,
                prompt,
                &all,
            )
            .await
            {
                tracing::warn!("{e:#}");
            }
        }
        p.links.shutdown().await;
    }
    live.close().await;
    println!(
        "{}: {} episodes, {} frames ({} recorded now, {} discarded)",
        out.display(),
        writer.episode_count(),
        writer.total_frames(),
        committed,
        discarded
    );
    Ok(())
}
