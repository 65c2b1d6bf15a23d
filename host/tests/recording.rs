//! `host::recording::record_session`, what `hpm record` runs, reached from a test: on the
//! rig, keys from a script (a discard first, then nothing: the rig's detector labels), and the
//! dataset holds exactly the kept episodes, appended to on a second session.

use host::recording::{record_session, SessionPlan};
use host::terminal::Terminal;
use host::wiring::RigArgs;
use std::path::PathBuf;

fn rig_args() -> RigArgs {
    RigArgs::on_the_rig(PathBuf::from("robots/crane-x7.toml"), 11, true)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_discarded_episode_is_recorded_again_and_a_second_session_appends() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("dataset");
    let plan = |episodes| SessionPlan {
        task: PathBuf::from("tasks/pick-place-right-to-left.toml"),
        episodes,
        out: out.clone(),
        duration: Some(1.0),
        live: None,
    };
    // A script (not attended): `d` discards the first attempt at once; then the input ends.
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    tx.send(Some("d".into())).unwrap();
    tx.send(None).unwrap();
    record_session(
        &rig_args(),
        plan(2),
        Some(Terminal::from_channel(rx, false)),
    )
    .await
    .expect("session");
    let data = dataset::Dataset::open(&out).expect("dataset opens");
    let eps = data.episodes();
    println!("{eps:?}");
    assert_eq!(eps.len(), 2, "two kept, the discarded one not");
    for e in eps {
        assert_eq!(e.length, 1000, "1 s at 1 kHz");
        assert_ne!(e.outcome, "", "labelled");
    }

    // No keys at all (as `hpm demo` records): one more, appended.
    record_session(&rig_args(), plan(1), None)
        .await
        .expect("second session");
    let data = dataset::Dataset::open(&out).expect("dataset opens");
    assert_eq!(data.episodes().len(), 3);
    assert_eq!(data.episodes()[2].index, 2);
}
