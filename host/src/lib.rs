//! The HPM host library: what the `hpm` binary is made of.
//!
//! - [`link`]: links to the boards (transports, framing, handshake, one task per board,
//!   reconnection, link statistics);
//! - [`pair`]: the links of a whole rig and the host's servo cycle with deadline tracking;
//! - [`state`]: telemetry assembled into one state per arm per tick;
//! - [`coupling`]: the bilateral relay with gravity compensation and the safe start;
//! - [`bilateral`]: teleoperation on live links (arm, align, relay, hold, stop);
//! - [`bench_moves`]: one joint moved at the bench (a jog, a torque test), the rest holding;
//! - [`record`]: recording episodes into a LeRobotDataset v3 folder; [`recording`]: a
//!   recording session (episode after episode, the operator's keys, holds between them);
//!   [`terminal`]: the operator's keys and answers, and holding the arms until Enter;
//! - `live` (feature `foxglove`): a live view of the pair in Foxglove over its WebSocket;
//! - [`execute`]: a trained planner in place of the leader arm (autonomous execution), in
//!   the host cycle or on its own thread ([`planner_thread`], on a core of its own:
//!   [`cores`]), its prediction reached over
//!   the model period ([`command_ramp`]) within the joints' limits ([`reference_limit`]);
//! - `eval` (feature `rig`): closed-loop trials of a model on the rig, success rates;
//! - [`plot`]: PNG plots of a recorded episode;
//! - [`report`]: the success-rate table (paper form, Wilson intervals) and its plots;
//! - [`status`]: what `hpm status` prints;
//! - [`setup`]: robot description → ports → connectors; [`task`]: task files;
//! - [`wiring`]: how one command reaches its boards (`--rig`/ports flags, the links, the
//!   in-process rig, the live view, Ctrl-C): what every `hpm` command opens;
//! - [`timing`]: latency / lateness percentiles; [`wire`]: the protocol's frame budget;
//! - [`error`]: what stops a job;
//! - `rig` (feature `rig`, default): the in-process emulated rig as board connectors.
#![deny(missing_docs)]

pub mod bench_moves;
pub mod bilateral;
pub mod calibration;
pub mod command_ramp;
pub mod cores;
pub mod coupling;
pub mod error;
#[cfg(feature = "rig")]
pub mod eval;
pub mod execute;
pub mod link;
#[cfg(feature = "foxglove")]
pub mod live;
pub mod pair;
pub mod planner_thread;
pub mod plot;
pub mod record;
pub mod recording;
pub mod reference_limit;
pub mod report;
#[cfg(feature = "rig")]
pub mod rig;
pub mod setup;
pub mod state;
pub mod status;
pub mod task;
pub mod terminal;
pub mod timing;
pub mod wire;
pub mod wiring;
