//! The labelled recording flow on the emulated rig (lockstep, in process), driven by
//! scripted key presses: success and failure end an episode with that label, discard throws
//! it away, "end now" and Ctrl-C (quit) leave the label to the operator, asked while both
//! arms hold their pose; the labels land in the dataset where `hpm train --outcomes` reads
//! them, and a quit keeps every earlier episode.
#![cfg(feature = "rig")]

mod common;

use common::rig_pair::{rig_pair, TASK};
use dataset::{Dataset, DatasetWriter};
use host::bilateral::EngageOptions;
use host::record::{record_episode, spec_for, Ending, EpisodeReport, OperatorKey, Verdict};
use host::task::TaskInfo;
use std::path::PathBuf;
use std::time::Duration;

/// Frames per episode at most (the task is longer: every episode here ends by a key).
const LENGTH: usize = 1500;

/// Records one episode on a fresh rig (`seed`); the operator presses `key` after frame
/// `at`. The rig's success detector is not consulted, so an unlabelled ending asks the
/// operator, who answers `answer` after 0.2 s of wall time (the arms hold meanwhile).
async fn episode(
    writer: &mut DatasetWriter,
    seed: u64,
    key: OperatorKey,
    at: usize,
    answer: Verdict,
) -> EpisodeReport {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let task = TaskInfo::load(root.join(TASK)).expect("task");
    let (_rig, mut pair, _robot) = rig_pair(seed).await;
    let mut asked = None;
    let report = record_episode(
        &mut pair,
        writer,
        &task.name,
        LENGTH,
        EngageOptions::default(),
        |n, _| (n == at).then_some(key),
        || None,
        |ending| {
            asked = Some(ending);
            async move {
                tokio::time::sleep(Duration::from_millis(200)).await;
                answer
            }
        },
    )
    .await
    .expect("episode");
    pair.links.shutdown().await;
    let labelled_by_key = matches!(
        key,
        OperatorKey::Success | OperatorKey::Failure | OperatorKey::Discard
    );
    assert_eq!(
        asked.is_some(),
        !labelled_by_key,
        "the operator is asked only when the key gave no label ({key:?})"
    );
    assert_eq!(report.ending, Ending::Key(key));
    assert_eq!(report.ticks, at, "the episode ends at the key ({key:?})");
    println!(
        "{key:?} after frame {at}: index {:?}, outcome {:?}, hold {:?}",
        report.index, report.outcome, report.hold
    );
    report
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_label_discard_and_end_episodes_and_the_arms_hold_while_asked() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let robot = robot::Robot::load(root.join("robots/crane-x7.toml")).expect("robot");
    let layout = host::state::ArmLayout::of(&robot);
    let mut writer =
        DatasetWriter::create_or_open(dir.path(), &spec_for(&robot, &layout.names)).expect("new");
    let keep = |s: &str| Verdict::Keep(s.into());

    let r = episode(&mut writer, 31, OperatorKey::Success, 400, keep("x")).await;
    assert_eq!((r.index, r.outcome.as_deref()), (Some(0), Some("success")));
    assert!(r.hold.is_none(), "nobody asked, nothing held");
    let r = episode(&mut writer, 32, OperatorKey::Failure, 300, keep("x")).await;
    assert_eq!((r.index, r.outcome.as_deref()), (Some(1), Some("failure")));
    let r = episode(&mut writer, 33, OperatorKey::Discard, 250, keep("x")).await;
    assert_eq!((r.index, r.outcome), (None, None));
    assert_eq!(
        writer.episode_count(),
        2,
        "a discarded episode is not in the dataset"
    );

    // "End now": the operator is asked while both arms hold; the follower, which holds a
    // 0.6 m arm against gravity, stays where it was.
    let r = episode(&mut writer, 34, OperatorKey::End, 350, keep("success")).await;
    assert_eq!((r.index, r.outcome.as_deref()), (Some(2), Some("success")));
    let hold = r.hold.expect("held while asked");
    assert!(hold.cycles > 20, "held for {} cycles", hold.cycles);
    assert!(
        hold.follower_drift < 0.01,
        "no follower joint moved more than 0.01 rad while held: {hold:?}"
    );
    // An answer of "discard" after "end now" throws the episode away too.
    let r = episode(&mut writer, 35, OperatorKey::End, 200, Verdict::Discard).await;
    assert_eq!((r.index, r.outcome), (None, None));

    // Ctrl-C mid-episode: the current episode is asked about (kept here), the session ends.
    let r = episode(&mut writer, 36, OperatorKey::Quit, 300, keep("failure")).await;
    assert!(r.ending.quits());
    assert_eq!((r.index, r.outcome.as_deref()), (Some(3), Some("failure")));
    drop(writer);

    let ds = Dataset::open(dir.path()).expect("open");
    let kept: Vec<(usize, &str)> = ds
        .episodes()
        .iter()
        .map(|e| (e.length, e.outcome.as_str()))
        .collect();
    assert_eq!(
        kept,
        [
            (400, "success"),
            (300, "failure"),
            (350, "success"),
            (300, "failure")
        ],
        "every kept episode, in order, with its length and label"
    );
}

#[test]
fn typed_lines_are_keys() {
    for (line, key) in [
        ("s", Some(OperatorKey::Success)),
        (" F \n", Some(OperatorKey::Failure)),
        ("d", Some(OperatorKey::Discard)),
        ("", Some(OperatorKey::End)),
        ("q", Some(OperatorKey::Quit)),
        ("x", None),
    ] {
        assert_eq!(OperatorKey::parse(line), key, "{line:?}");
    }
}
