//! `hpm record`: the recording session of `host::recording`, with the operator's keys on
//! stdin (or, for `hpm demo`, none: the rig's scripted operator and detector do it all).

use anyhow::Result;
use host::recording::{record_session, SessionPlan};
use host::terminal::Terminal;
use host::wiring::RigArgs;
use std::net::SocketAddr;
use std::path::PathBuf;

/// `hpm record` without a live view and without keys (`hpm demo`).
#[cfg_attr(not(feature = "rig"), allow(dead_code))]
pub(crate) async fn record(
    args: RigArgs,
    task: PathBuf,
    episodes: usize,
    out: PathBuf,
    duration: Option<f64>,
) -> Result<()> {
    let plan = SessionPlan {
        task,
        episodes,
        out,
        duration,
        live: None,
    };
    record_session(&args, plan, None).await
}

/// `hpm record`, with the live view at `live` if given and the operator's keys on stdin.
pub(crate) async fn record_live(
    args: RigArgs,
    task: PathBuf,
    episodes: usize,
    out: PathBuf,
    duration: Option<f64>,
    live: Option<SocketAddr>,
) -> Result<()> {
    let plan = SessionPlan {
        task,
        episodes,
        out,
        duration,
        live,
    };
    record_session(&args, plan, Some(Terminal::start())).await
}
