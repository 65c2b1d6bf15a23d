//! `hpm config get|set`, `hpm calibrate` and `hpm home` against the emulated rig (`--rig`): each run
//! starts an in-process rig (full electrical boards, real time, arms free) and talks to one
//! board over its link, as it would to a real board.

mod common;

use common::cli::{hpm, text};

#[test]
fn config_get_and_set_on_the_rig() {
    let out = hpm(&["config", "get", "--rig", "--board", "1"]);
    let t = text(&out);
    println!("{t}");
    assert!(out.status.success(), "{t}");
    assert!(t.contains("never configured"), "{t}");
    assert!(t.contains("board id 1  baud 2000000"), "{t}");

    let out = hpm(&[
        "config",
        "set",
        "--rig",
        "--board",
        "1",
        "--encoder-counts",
        "2048",
        "--new-baud",
        "3000000",
    ]);
    let t = text(&out);
    println!("{t}");
    assert!(out.status.success(), "{t}");
    assert!(t.contains("written"), "{t}");
    assert!(t.contains("board id 1  baud 3000000"), "{t}");
    assert!(t.contains("2048"), "{t}");

    // The board validates and names the field; hpm exits non-zero.
    let out = hpm(&[
        "config",
        "set",
        "--rig",
        "--board",
        "1",
        "--encoder-direction",
        "0",
    ]);
    let t = text(&out);
    println!("{t}");
    assert!(!out.status.success(), "{t}");
    assert!(
        t.contains("REJECTED") && t.contains("EncoderDirection"),
        "{t}"
    );

    let out = hpm(&["config", "get", "--rig", "--board", "99"]);
    let t = text(&out);
    assert!(!out.status.success() && t.contains("--board 99"), "{t}");
}

#[test]
fn calibrate_on_the_rig_prints_the_steps_and_the_result() {
    let out = hpm(&["calibrate", "--rig", "--board", "1", "--current", "1.5"]);
    let t = text(&out);
    println!("{t}");
    assert!(out.status.success(), "{t}");
    for step in [
        "current-sense offsets",
        "phase resistance",
        "encoder direction",
        "phase inductance",
    ] {
        assert!(t.contains(step), "step {step:?} not reported:\n{t}");
    }
    assert!(t.contains("stored on board 1"), "{t}");
    // The result row: joint 0, offsets, R (robots/crane-x7.toml joint1: 1.2 Ω), L (0.6 mH).
    let row = t
        .lines()
        .skip_while(|l| !l.starts_with("board 1  joint"))
        .nth(1)
        .expect("a result row");
    let cols: Vec<f64> = row
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    println!("result row {row:?} → {cols:?}");
    // joint, 3 offsets, R, L (mH), offset, direction
    assert_eq!(cols.len(), 8, "{row}");
    assert!((cols[4] - 1.2).abs() < 0.15, "R {}", cols[4]);
    assert!((cols[5] - 0.6).abs() < 0.15, "L {} mH", cols[5]);
    assert_eq!(cols[7].abs(), 1.0);
}

/// `hpm hold --rig --duration 0.5`: both arms held for half a second of the boards' clock,
/// then Stopped; the follower (no hand on it) stays within 0.01 rad of where it was. An
/// unheld (Stopped) follower sags about 1 rad in 1.5 s on the rig.
#[test]
fn hold_keeps_the_follower_where_it_was() {
    let out = hpm(&["hold", "--rig", "--duration", "0.5"]);
    let t = text(&out);
    println!("{t}");
    assert!(out.status.success(), "{t}");
    let line = t
        .lines()
        .find(|l| l.starts_with("held "))
        .unwrap_or_else(|| panic!("a summary line:\n{t}"));
    let follower: f64 = line
        .split("follower ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("the follower's drift in: {line}"));
    assert!(follower < 0.01, "{line}");
    assert!(line.contains("both arms stopped"), "{line}");
    let cycles: u64 = line
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .expect("cycles");
    assert!((450..=550).contains(&cycles), "0.5 s at 1 kHz: {line}");
}

/// The first number after `key` in `line`.
fn number_after(line: &str, key: &str) -> f64 {
    line.split(key)
        .nth(1)
        .and_then(|r| {
            r.trim_start()
                .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+'))
                .next()
        })
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("a number after {key:?} in: {line}"))
}

/// `hpm jog` on the rig: the follower's joint2 moves 0.1 rad and back, each time ending
/// within 0.01 rad of where it was asked to go, the arm's other joints still.
#[test]
fn jog_moves_one_joint_by_what_was_asked() {
    for by in ["0.1", "-0.1"] {
        let out = hpm(&["jog", "--rig", "--joint", "joint2", "--by", by]);
        let t = text(&out);
        assert!(out.status.success(), "{t}");
        let line = t
            .lines()
            .find(|l| l.starts_with("follower joint2: "))
            .unwrap_or_else(|| panic!("a summary line:\n{t}"));
        println!("{line}");
        let start = number_after(line, "joint2: ");
        let target = number_after(line, "→ ");
        let reached = number_after(line, "reached ");
        let by: f64 = by.parse().unwrap();
        assert!((target - start - by).abs() < 1e-3, "{line}");
        assert!((reached - target).abs() < 0.01, "{line}");
        assert!(
            number_after(line, "other joints moved at most ") < 0.02,
            "{line}"
        );
    }
}

/// `hpm torque-test` on the rig: joint1 turns the way the torque's sign says, both ways.
#[test]
fn torque_test_turns_the_joint_the_torques_way() {
    for torque in ["0.5", "-0.5"] {
        let out = hpm(&[
            "torque-test",
            "--rig",
            "--joint",
            "joint1",
            "--torque",
            torque,
        ]);
        let t = text(&out);
        assert!(out.status.success(), "{t}");
        let line = t
            .lines()
            .find(|l| l.starts_with("follower joint1: "))
            .unwrap_or_else(|| panic!("a summary line:\n{t}"));
        println!("{line}");
        let moved = number_after(line, "moved ");
        assert!(moved * torque.parse::<f64>().unwrap() > 0.01, "{line}");
        assert!(line.contains("(the torque's direction)"), "{line}");
    }
}

/// Jog and torque-test flags outside the robot file's limits are refused, named, before
/// anything connects.
#[test]
fn jog_and_torque_test_refuse_what_the_limits_forbid() {
    for (args, expect) in [
        (
            &["jog", "--rig", "--joint", "joint3", "--by", "0.1"][..],
            "--joint joint3: not an active joint",
        ),
        (
            &["jog", "--rig", "--joint", "joint2", "--by", "0.9"][..],
            "--by 0.9: must be non-zero and at most 0.5 rad",
        ),
        (
            &[
                "jog", "--rig", "--joint", "joint2", "--by", "0.1", "--speed", "0",
            ][..],
            "--speed 0: must be in (0, 0.5] rad/s",
        ),
        (
            &[
                "torque-test",
                "--rig",
                "--joint",
                "joint1",
                "--torque",
                "50",
            ][..],
            "--torque 50: must be non-zero and at most joint1's torque_max (10 N·m)",
        ),
        (
            &[
                "torque-test",
                "--rig",
                "--joint",
                "joint1",
                "--torque",
                "0.5",
                "--duration",
                "3",
            ][..],
            "--duration 3: must be in (0, 1] s",
        ),
    ] {
        let out = hpm(args);
        let t = text(&out);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {t}");
        assert!(t.contains(expect), "{args:?}: {t}");
        assert!(!t.contains("panicked"), "{args:?}: {t}");
    }
}

/// robots/crane-x7.toml with a `homing` section on joint1 (the base yaw) searching towards
/// its lower limit (where the rig's world has its stop) with `stop_position`.
fn robot_with_homing(dir: &std::path::Path, stop_position: f64) -> std::path::PathBuf {
    let file = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../robots/crane-x7.toml"
    ))
    .expect("robot file");
    let mut out = String::new();
    let mut in_joint1 = false;
    let mut added = false;
    for line in file.lines() {
        out.push_str(line);
        out.push('\n');
        in_joint1 |= line == "name = \"joint1\"";
        if in_joint1 && !added && line.starts_with("plant =") {
            out.push_str(&format!(
                "homing = {{ direction = -1, velocity = 0.3, torque = 2.0, stop_position = {stop_position} }}\n"
            ));
            added = true;
        }
    }
    assert!(added);
    let path = dir.join("robot.toml");
    std::fs::write(&path, out).expect("write robot file");
    path
}

/// The commissioning flow of docs/flashing.md: a first search with a guessed stop angle
/// reports where the joint stalled; with that as `stop_position` the search finds the stop,
/// corrects nothing (the rig powers up with the count right) and the joint reads there.
#[test]
fn home_on_the_rig_reports_the_stall_then_finds_the_stop() {
    let dir = tempfile::tempdir().expect("tempdir");
    // A joint with no homing section: refused, naming the file and what to add.
    let out = hpm(&["home", "--rig", "--board", "1"]);
    let t = text(&out);
    println!("{t}");
    assert!(!out.status.success(), "{t}");
    assert!(
        t.contains("no joint of board 1 has a `homing` section"),
        "{t}"
    );
    assert!(t.contains("joints[0] (joint1)"), "{t}");

    // The limit is 0.43 motor turns from where the arm stalls on the rig: ambiguous.
    let home = |file: std::path::PathBuf| {
        let out = hpm(&[
            "home",
            "--rig",
            "--board",
            "1",
            "--robot",
            file.to_str().unwrap(),
        ]);
        let t = text(&out);
        println!("{t}");
        (out.status.success(), t)
    };
    let line_number =
        |t: &str, key: &str| number_after(t.lines().find(|l| l.contains(key)).expect(key), key);
    let (ok, t) = home(robot_with_homing(dir.path(), -2.74));
    assert!(!ok, "{t}");
    let reading = line_number(&t, "stall read");
    assert!((-2.745..-2.70).contains(&reading), "{reading}");

    let (ok, t) = home(robot_with_homing(dir.path(), reading));
    assert!(ok, "{t}");
    assert!(t.contains("corrected by +0 motor turns"), "{t}");
    let now = line_number(&t, "now reads");
    assert!((now - reading).abs() < 0.005, "{now} vs {reading}");
}
