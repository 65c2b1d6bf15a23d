//! Recording demonstrations: one episode = safe start (not recorded), then every servo tick
//! of the coupled pair pushed to the dataset, then Stop; committed atomically by the
//! dataset crate, or discarded if anything went wrong.

use crate::bilateral::{Bilateral, EngageOptions};
use crate::error::HostError;
use crate::link::ArmSide;
use dataset::{DatasetError, DatasetSpec, DatasetWriter, Tick};
use std::time::Duration;

/// Why an episode was not committed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The pair stopped (fault, link loss, refused arm); the episode was discarded.
    #[error("episode discarded: {0}")]
    Host(#[from] HostError),
    /// The dataset refused a tick or the commit.
    #[error("dataset: {0}")]
    Dataset(#[from] DatasetError),
    /// Interrupted (Ctrl-C); the episode was discarded.
    #[error("interrupted; episode discarded")]
    Interrupted,
}

/// What a committed episode was.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeReport {
    /// Episode index in the dataset.
    pub index: usize,
    /// Ticks recorded.
    pub ticks: usize,
    /// Outcome label given.
    pub outcome: String,
    /// Safe-start duration, s.
    pub engage_s: f64,
}

/// The dataset spec of a robot's recordings.
pub fn spec_for(robot: &robot::Robot, joint_names: &[String]) -> DatasetSpec {
    DatasetSpec {
        robot: robot.name.clone(),
        joint_names: joint_names.to_vec(),
        fps: f64::from(robot.boards.servo_hz),
    }
}

/// Records one episode of `ticks` servo ticks of `task`. `outcome` is asked right after the
/// last tick, before the arms are stopped (the rig's success detector, or a person); `on_tick` sees the tick count
/// and the tick just pushed (progress bars, checks) and returns false to interrupt.
pub async fn record_episode(
    pair: &mut Bilateral,
    writer: &mut DatasetWriter,
    task: &str,
    ticks: usize,
    engage: EngageOptions,
    mut on_tick: impl FnMut(usize, &Tick) -> bool,
    outcome: impl FnOnce() -> String,
) -> Result<EpisodeReport, RecordError> {
    let engage_s = pair.engage(engage).await?.as_secs_f64();
    let servo_hz = writer.spec().fps;
    let mut episode = writer.begin_episode(task);
    let (mut f, mut l, mut c) = (Vec::new(), Vec::new(), Vec::new());
    let mut first_tick: Option<u32> = None;
    let mut last_ts = -1.0;
    let result: Result<(), RecordError> = async {
        while episode.len() < ticks {
            pair.cycle().await?;
            let tick = follower_tick(pair);
            let t0 = *first_tick.get_or_insert(tick);
            let ts = f64::from(tick.wrapping_sub(t0)) / servo_hz;
            if ts <= last_ts {
                continue;
            }
            last_ts = ts;
            pair.links.follower.write_flat(&mut f);
            pair.links.leader.write_flat(&mut l);
            pair.coupling.write_follower_command(&mut c);
            let tick = Tick {
                timestamp: ts,
                follower: &f,
                leader: &l,
                command: &c,
            };
            episode.push(&tick)?;
            if !on_tick(episode.len(), &tick) {
                return Err(RecordError::Interrupted);
            }
        }
        Ok(())
    }
    .await;
    // Judge the scene before the arms let go of it.
    let outcome = result.is_ok().then(outcome);
    let stopped = pair.disengage(Duration::from_secs(1)).await;
    if let Err(e) = result {
        episode.discard();
        return Err(e);
    }
    if !stopped {
        tracing::warn!("not every board reported Stopped after the episode");
    }
    let outcome = outcome.unwrap_or_default();
    let n = episode.len();
    let index = episode.commit(&outcome)?;
    Ok(EpisodeReport {
        index,
        ticks: n,
        outcome,
        engage_s,
    })
}

/// The follower's first board's latest tick (the episode clock).
fn follower_tick(pair: &Bilateral) -> u32 {
    pair.links
        .boards()
        .iter()
        .find(|s| s.arm == ArmSide::Follower)
        .and_then(|s| s.telemetry.as_ref().map(|t| t.tick))
        .unwrap_or(0)
}
