//! Recording demonstrations: one episode = safe start (not recorded), then every telemetry
//! frame of the coupled pair pushed to the dataset, then Stop; committed atomically by the
//! dataset crate, or discarded if anything went wrong.
//!
//! The operator ends an episode (its length is an upper bound) with a key
//! ([`OperatorKey`]): success, failure, discard (record it again), end now, or end the
//! session. An episode that ends without a label — at its length, or by "end now" — is
//! labelled by the scene's own judge (the rig's success detector) or else by the operator,
//! asked while both arms hold their pose ([`Bilateral::hold_while`]).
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
use std::future::Future;
use std::time::Duration;

/// Why an episode could not be recorded.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The pair stopped (fault, link loss, refused arm); the episode was discarded.
    #[error("episode discarded: {0}")]
    Host(#[from] HostError),
    /// The dataset refused a tick or the commit.
    #[error("dataset: {0}")]
    Dataset(#[from] DatasetError),
}

/// What the operator asks for while an episode records (a key at the bench).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatorKey {
    /// End the episode now: it succeeded.
    Success,
    /// End the episode now: it failed.
    Failure,
    /// End the episode now and throw it away (to record it again).
    Discard,
    /// End the episode now; then label it.
    End,
    /// End the episode now, label it, and end the session (Ctrl-C).
    Quit,
}

impl OperatorKey {
    /// The key a line typed at the terminal stands for: `s` success, `f` failure, `d`
    /// discard, an empty line or `e` end now, `q` quit (case and surrounding blanks
    /// ignored); `None` for anything else.
    pub fn parse(line: &str) -> Option<OperatorKey> {
        match line.trim().to_ascii_lowercase().as_str() {
            "s" | "success" => Some(OperatorKey::Success),
            "f" | "failure" => Some(OperatorKey::Failure),
            "d" | "discard" => Some(OperatorKey::Discard),
            "" | "e" | "end" => Some(OperatorKey::End),
            "q" | "quit" => Some(OperatorKey::Quit),
            _ => None,
        }
    }
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// It reached its length.
    Length,
    /// The operator ended it.
    Key(OperatorKey),
}

impl Ending {
    /// Whether the operator asked to end the session.
    pub fn quits(self) -> bool {
        self == Ending::Key(OperatorKey::Quit)
    }
}

/// What to do with an episode that ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Commit it with this outcome label (e.g. `success`).
    Keep(String),
    /// Throw it away.
    Discard,
}

/// An operator who is never asked anything: every episode the judge left unlabelled is
/// kept as `unlabelled` (scripted sessions, stdin closed).
pub fn unlabelled(_: Ending) -> std::future::Ready<Verdict> {
    std::future::ready(Verdict::Keep("unlabelled".into()))
}

/// What an episode was.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeReport {
    /// Episode index in the dataset; `None` if it was discarded.
    pub index: Option<usize>,
    /// Frames recorded.
    pub ticks: usize,
    /// Outcome label it was committed with (`None`: discarded).
    pub outcome: Option<String>,
    /// How it ended.
    pub ending: Ending,
    /// Safe-start duration, s.
    pub engage_s: f64,
    /// Frames whose telemetry never arrived, recorded with the values last received.
    pub held_frames: usize,
    /// The arms' hold while the operator was asked (`None`: nobody was asked).
    pub hold: Option<crate::bilateral::HoldReport>,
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

/// Records one episode of at most `ticks` frames (telemetry frames, see the module docs) of
/// `task`. `on_tick` sees the frame count and every frame just pushed, held ones included
/// (progress bars, checks), and returns a key the operator pressed, if any. An episode that
/// ended without a label is given one by `judge`, right after the last frame and before
/// the arms let go of the scene (the rig's success detector; `None` on hardware), else by
/// `ask`, awaited while both arms hold their pose. Then both arms are stopped and the
/// episode committed or discarded.
// The last three are the operator's three parts (keys, the scene's judge, the question).
#[allow(clippy::too_many_arguments)]
pub async fn record_episode<A: Future<Output = Verdict>>(
    pair: &mut Bilateral,
    writer: &mut DatasetWriter,
    task: &str,
    ticks: usize,
    engage: EngageOptions,
    mut on_tick: impl FnMut(usize, &Tick) -> Option<OperatorKey>,
    judge: impl FnOnce() -> Option<String>,
    ask: impl FnOnce(Ending) -> A,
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
    let result: Result<Ending, RecordError> = async {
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
                if let Some(key) = on_tick(episode.len(), &tick) {
                    return Ok(Ending::Key(key));
                }
            }
        }
        Ok(Ending::Length)
    }
    .await;
    let ending = match result {
        Ok(e) => e,
        Err(e) => {
            pair.disengage(Duration::from_secs(1)).await;
            episode.discard();
            return Err(e);
        }
    };
    // Judge the scene before the arms let go of it.
    let mut hold = None;
    let verdict = match ending {
        Ending::Key(OperatorKey::Success) => Verdict::Keep("success".into()),
        Ending::Key(OperatorKey::Failure) => Verdict::Keep("failure".into()),
        Ending::Key(OperatorKey::Discard) => Verdict::Discard,
        _ => match judge() {
            Some(label) => Verdict::Keep(label),
            None => match pair.hold_while(ask(ending)).await {
                Ok((v, h)) => {
                    hold = Some(h);
                    v
                }
                Err(e) => {
                    // Nothing recorded is lost to a hold that failed: the frames are kept,
                    // unlabelled.
                    tracing::warn!("holding the arms while asking failed: {e}");
                    Verdict::Keep("unlabelled".into())
                }
            },
        },
    };
    let stopped = pair.disengage(Duration::from_secs(1)).await;
    if !stopped {
        tracing::warn!("not every board reported Stopped after the episode");
    }
    if held_frames > 0 {
        tracing::warn!(
            "{held_frames} of {} frames had no telemetry and hold the values last received",
            episode.len()
        );
    }
    let n = episode.len();
    let (index, outcome) = match verdict {
        Verdict::Keep(outcome) => (Some(episode.commit(&outcome)?), Some(outcome)),
        Verdict::Discard => {
            episode.discard();
            (None, None)
        }
    };
    Ok(EpisodeReport {
        index,
        ticks: n,
        outcome,
        ending,
        engage_s,
        held_frames,
        hold,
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
