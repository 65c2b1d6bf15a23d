//! What a recording pushed, tick by tick, and the checks that a dataset reads back to it.

use super::lerobot::Columns;
use dataset::{Episode, Tick};

/// The values pushed into one episode, as the recorder's `on_tick` saw them.
#[derive(Debug, Default, Clone)]
pub struct Recorded {
    /// Timestamps, s.
    pub timestamps: Vec<f64>,
    /// Follower θ, ω, τ per tick (flattened).
    pub follower: Vec<f32>,
    /// Leader θ, ω, τ per tick (flattened).
    pub leader: Vec<f32>,
    /// Follower commands per tick (flattened).
    pub command: Vec<f32>,
}

impl Recorded {
    /// Appends one pushed tick.
    pub fn push(&mut self, t: &Tick) {
        self.timestamps.push(t.timestamp);
        self.follower.extend_from_slice(t.follower);
        self.leader.extend_from_slice(t.leader);
        self.command.extend_from_slice(t.command);
    }
}

/// Asserts that a loaded episode holds exactly the pushed values (timestamps to 1 µs: they
/// are stored as float32).
pub fn assert_episode_is(ep: &Episode, pushed: &Recorded, what: &str) {
    assert_eq!(ep.meta.length, pushed.timestamps.len(), "{what}: length");
    assert_eq!(ep.follower, pushed.follower, "{what}: follower");
    assert_eq!(ep.leader, pushed.leader, "{what}: leader");
    assert_eq!(ep.command, pushed.command, "{what}: command");
    for (a, b) in ep.timestamps.iter().zip(&pushed.timestamps) {
        assert!((a - b).abs() < 1e-6, "{what}: timestamp {a} vs {b}");
    }
}

/// Asserts that a data file's raw Parquet columns hold exactly the episode's values.
pub fn assert_columns_are(c: &Columns, ep: &Episode, what: &str) {
    assert_eq!(c.state, ep.follower, "{what}: observation.state");
    assert_eq!(c.action, ep.leader, "{what}: action");
    assert_eq!(c.command, ep.command, "{what}: observation.command");
    assert_eq!(c.timestamp.len(), ep.timestamps.len(), "{what}: rows");
    for (a, b) in c.timestamp.iter().zip(&ep.timestamps) {
        assert!(
            (f64::from(*a) - b).abs() < 1e-6,
            "{what}: timestamp {a} vs {b}"
        );
    }
}

/// The largest range (max − min) of any leader joint angle over the episode, rad.
pub fn leader_range(ep: &Episode, joints: usize) -> f32 {
    let ticks = ep.meta.length;
    (0..joints)
        .map(|k| {
            let col = (0..ticks).map(|r| ep.leader[r * 3 * joints + k]);
            let (lo, hi) = col.fold((f32::MAX, f32::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
            hi - lo
        })
        .fold(0.0, f32::max)
}
