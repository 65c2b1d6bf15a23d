//! `hpm record` on the emulated rig with the operator's keys piped into stdin: `d⏎` discards
//! the first episode (recorded again), `q⏎` ends the session after the episode it ends,
//! which is kept with the rig's label; nothing else is recorded.
#![cfg(feature = "rig")]

use std::io::Write;
use std::process::{Command, Stdio};

/// `hpm record --rig` of 3 episodes of up to `duration` s of the right-to-left task into
/// `out`, with `extra` flags, its stdin, stdout and stderr piped.
fn record_on_the_rig(extra: &[&str], duration: &str, out: &std::path::Path) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_hpm"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args(["record", "--rig"])
        .args(extra)
        .args(["--task", "tasks/pick-place-right-to-left.toml"])
        .args(["--episodes", "3", "--duration", duration, "--out"])
        .arg(out)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run hpm record")
}

#[test]
fn piped_keys_discard_redo_and_quit() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("demos");
    let mut child = record_on_the_rig(&[], "2", &out);
    // Both keys are read before the first frame (the rig takes longer to start): the first
    // ends the first episode at its first frame, the second the episode recorded again.
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(b"d\nq\n")
        .expect("keys");
    let output = child.wait_with_output().expect("hpm record");
    let text = String::from_utf8_lossy(&output.stdout);
    println!("{text}{}", String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success());
    assert!(
        text.contains("episode 1/3 discarded (1 frames); recording it again"),
        "{text}"
    );
    assert!(
        text.contains("episode 0 committed: 1 frames at 1000 fps"),
        "{text}"
    );
    assert!(
        text.contains("1 episodes, 1 frames (1 recorded now, 1 discarded)"),
        "{text}"
    );
    let ds = dataset::Dataset::open(&out).expect("open the dataset");
    assert_eq!(ds.episodes().len(), 1);
    assert_eq!(ds.episodes()[0].length, 1);
    assert_ne!(
        ds.episodes()[0].outcome,
        "unlabelled",
        "the rig's detector labels it"
    );
}

/// Ctrl-C (SIGINT) in the middle of the second episode: the first stays as it was, the
/// second ends there and is kept with the rig's label, nothing after it is recorded, and
/// `hpm record` exits cleanly.
#[test]
fn ctrl_c_mid_episode_keeps_what_was_recorded() {
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("demos");
    let mut child = record_on_the_rig(&["--ideal-current-loop"], "30", &out);
    // Keep stdin open and silent (a script that types nothing).
    let _stdin = child.stdin.take();
    let stdout = child.stdout.take().expect("stdout");
    let mut lines = BufReader::new(stdout).lines();
    let mut text = String::new();
    for line in lines.by_ref() {
        let line = line.expect("stdout line");
        text.push_str(&line);
        text.push('\n');
        if line.starts_with("episode 0 committed") {
            break;
        }
    }
    // Well inside the second episode's 30 s (the rig runs it in a few s of wall time).
    std::thread::sleep(std::time::Duration::from_millis(300));
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill -INT");
    assert!(status.success());
    for line in lines {
        text.push_str(&line.expect("stdout line"));
        text.push('\n');
    }
    let output = child.wait_with_output().expect("hpm record");
    println!("{text}{}", String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "exit {:?}", output.status);
    let ds = dataset::Dataset::open(&out).expect("open the dataset");
    let eps = ds.episodes();
    assert_eq!(eps.len(), 2, "{eps:?}");
    assert_eq!(eps[0].length, 30_000);
    assert!(eps[1].length > 0 && eps[1].length < 30_000, "{eps:?}");
    assert_ne!(eps[1].outcome, "unlabelled", "the rig's detector labels it");
}
