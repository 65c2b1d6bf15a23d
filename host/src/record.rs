//! Recording demonstrations: one episode = safe start (not recorded), then every telemetry
//! frame of the coupled pair pushed to the dataset, then Stop; committed atomically by the
//! dataset crate, or discarded if anything went wrong.
//!
//! Time: a dataset's `fps` is the telemetry rate, `servo_hz / telemetry_decimation`, and row
//! k of an episode is the follower's board frame k, at `timestamp = k / fps` exactly
//! ([`FrameClock`]). A frame whose telemetry was lost is recorded with the values last
//! received (what the control loop held meanwhile) and counted in
//! [`EpisodeReport::held_frames`], so `frame_index`, `timestamp` and the board tick agree.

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
    /// Frames whose telemetry never arrived, recorded with the values last received.
    pub held_frames: usize,
}

/// Frames per second of a robot's recordings: the telemetry rate, `servo_hz /
/// telemetry_decimation` (whole: the robot file's validation requires it).
pub fn frame_rate(robot: &robot::Robot) -> u32 {
    robot.boards.servo_hz / u32::from(robot.boards.telemetry_decimation.max(1))
}

/// The dataset spec of a robot's recordings.
pub fn spec_for(robot: &robot::Robot, joint_names: &[String]) -> DatasetSpec {
    DatasetSpec {
        robot: robot.name.clone(),
        joint_names: joint_names.to_vec(),
        fps: f64::from(frame_rate(robot)),
    }
}

/// An episode's clock from a board's tick: frame `k = (tick − first tick) / decimation`.
#[derive(Debug, Clone)]
pub struct FrameClock {
    decimation: u32,
    first: Option<u32>,
    next: u64,
}

impl FrameClock {
    /// A clock for telemetry sent every `decimation` servo ticks.
    pub fn new(decimation: u32) -> Self {
        Self {
            decimation: decimation.max(1),
            first: None,
            next: 0,
        }
    }

    /// The frames a telemetry frame carrying `tick` completes: every frame from the first
    /// not yet recorded up to and including this tick's own (the last of the range). Empty
    /// when the tick belongs to a frame already recorded (no fresh telemetry this cycle).
    /// Frames before the last one were lost.
    pub fn advance(&mut self, tick: u32) -> std::ops::Range<u64> {
        let first = *self.first.get_or_insert(tick);
        let frame = u64::from(tick.wrapping_sub(first) / self.decimation);
        if frame < self.next {
            return self.next..self.next;
        }
        let frames = self.next..frame + 1;
        self.next = frame + 1;
        frames
    }
}

/// Records one episode of `ticks` frames (telemetry frames, see the module docs) of
/// `task`. `outcome` is asked right after the last frame, before the arms are stopped (the
/// rig's success detector, or a person); `on_tick` sees the frame count and every frame
/// just pushed, held ones included (progress bars, checks), and returns false to interrupt.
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
    let fps = writer.spec().fps;
    // Servo ticks per frame, from the rate the follower's board announced in its handshake.
    let servo_hz = follower_board(pair)
        .and_then(|s| s.info)
        .map_or(fps, |h| f64::from(h.servo_hz));
    let mut clock = FrameClock::new((servo_hz / fps).round().max(1.0) as u32);
    let mut held_frames = 0;
    let mut episode = writer.begin_episode(task);
    let (mut f, mut l, mut c) = (Vec::new(), Vec::new(), Vec::new());
    let result: Result<(), RecordError> = async {
        while episode.len() < ticks {
            pair.cycle().await?;
            let frames = clock.advance(follower_tick(pair));
            if frames.is_empty() {
                continue;
            }
            let fresh = frames.end - 1;
            // Frames before `fresh` were lost: rows repeating the values last recorded
            // (still in f, l, c), each at its own time.
            for k in frames {
                if episode.len() >= ticks {
                    break;
                }
                let held = k != fresh;
                if !held {
                    pair.links.follower.write_flat(&mut f);
                    pair.links.leader.write_flat(&mut l);
                    pair.coupling.write_follower_command(&mut c);
                }
                let tick = Tick {
                    timestamp: k as f64 / fps,
                    follower: &f,
                    leader: &l,
                    command: &c,
                };
                episode.push(&tick)?;
                held_frames += usize::from(held);
                if !on_tick(episode.len(), &tick) {
                    return Err(RecordError::Interrupted);
                }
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
    if held_frames > 0 {
        tracing::warn!(
            "{held_frames} of {} frames had no telemetry and hold the values last received",
            episode.len()
        );
    }
    let outcome = outcome.unwrap_or_default();
    let n = episode.len();
    let index = episode.commit(&outcome)?;
    Ok(EpisodeReport {
        index,
        ticks: n,
        outcome,
        engage_s,
        held_frames,
    })
}

/// The follower's first board (its tick is the episode clock).
fn follower_board(pair: &Bilateral) -> Option<&crate::pair::BoardStatus> {
    pair.links
        .boards()
        .iter()
        .find(|s| s.arm == ArmSide::Follower)
}

/// The follower's first board's latest tick.
fn follower_tick(pair: &Bilateral) -> u32 {
    follower_board(pair)
        .and_then(|s| s.telemetry.as_ref().map(|t| t.tick))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::FrameClock;

    #[test]
    fn frames_follow_the_board_tick_and_lost_ones_are_named() {
        let mut clock = FrameClock::new(2);
        assert_eq!(clock.advance(1000), 0..1, "the first tick is frame 0");
        assert_eq!(
            clock.advance(1000),
            1..1,
            "no fresh telemetry: nothing to record"
        );
        assert_eq!(clock.advance(1002), 1..2);
        // Telemetry of ticks 1004 and 1006 lost: frames 2 and 3 are held, 4 is fresh.
        assert_eq!(clock.advance(1008), 2..5);
        assert_eq!(clock.advance(1010), 5..6);
        // A tick between frames (another phase) belongs to the frame it falls in.
        assert_eq!(clock.advance(1011), 6..6);
        assert_eq!(clock.advance(1012), 6..7);
        let mut wrap = FrameClock::new(1);
        assert_eq!(wrap.advance(u32::MAX), 0..1);
        assert_eq!(wrap.advance(1), 1..3, "the tick wraps");
    }
}
