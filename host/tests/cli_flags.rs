//! Flags are checked before anything connects or moves: a negative, zero, NaN, infinite or
//! non-numeric duration, window or rate, a baud rate that is not a whole number of at least
//! 1, a count (episodes, trials, demonstrations, seeds, jobs, joints) below 1, and a planner
//! or preset that does not exist, are refused by `hpm` with an error naming the flag and the
//! value, exit status 2 (usage), and no panic; `--baud` defaults to the robot file's
//! `[link] baud`; `--help` lists the planners and presets; without `--rig` (or ports) no
//! command silently runs on the emulated rig.

mod common;

use common::cli::hpm;

#[test]
fn bad_numbers_and_names_are_refused_naming_the_flag() {
    let cases: [(&[&str], &str, &str); 19] = [
        (&["status", "--window=-1"], "--window", "-1"),
        (&["status", "--window", "NaN"], "--window", "NaN"),
        (&["teleop", "--duration=-5"], "--duration", "-5"),
        (
            &[
                "record",
                "--task",
                "tasks/pick-place-right-to-left.toml",
                "--duration",
                "0",
            ],
            "--duration",
            "0",
        ),
        (&["bench-link", "--seconds", "inf"], "--seconds", "inf"),
        (
            &["run", "--model", "none", "--duration", "soon"],
            "--duration",
            "soon",
        ),
        (&["protocol", "--rate-hz=-1000"], "--rate-hz", "-1000"),
        (&["protocol", "--baud", "0"], "--baud", "0"),
        (&["teleop", "--baud=-9600"], "--baud", "-9600"),
        (
            &["run", "--model", "none", "--planner", "greedy"],
            "--planner",
            "greedy",
        ),
        (
            &["train", "--out", "none", "--preset", "huge"],
            "--preset",
            "huge",
        ),
        (
            &[
                "record",
                "--task",
                "tasks/pick-place-right-to-left.toml",
                "--episodes",
                "0",
            ],
            "--episodes",
            "0",
        ),
        (
            &["eval", "--task", "none", "--model", "none", "--trials", "0"],
            "--trials",
            "0",
        ),
        (&["demo", "--trials=-3"], "--trials", "-3"),
        (&["demo", "--target-demos", "0"], "--target-demos", "0"),
        (
            &["demo", "--primitive-demos", "1.5"],
            "--primitive-demos",
            "1.5",
        ),
        (&["demo", "--training-seeds", "0"], "--training-seeds", "0"),
        (&["demo", "--jobs", "0"], "--jobs", "0"),
        (&["protocol", "--joints", "0"], "--joints", "0"),
    ];
    for (args, flag, value) in cases {
        let out = hpm(args);
        let err = String::from_utf8_lossy(&out.stderr);
        println!("hpm {args:?}: {}", err.lines().next().unwrap_or(""));
        assert_eq!(out.status.code(), Some(2), "hpm {args:?}: {err}");
        assert!(
            err.contains(flag) && err.contains(value),
            "hpm {args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "hpm {args:?}: {err}");
    }
}

#[test]
fn baud_defaults_to_the_robot_file_and_the_flag_overrides_it() {
    let robot = robot::Robot::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../robots/crane-x7.toml"
    ))
    .expect("robot file");
    for (args, baud) in [
        (&["protocol"][..], robot.link.baud),
        (&["protocol", "--baud", "1000000"][..], 1_000_000),
    ] {
        let out = hpm(args);
        let text = String::from_utf8_lossy(&out.stdout);
        println!("hpm {args:?}:\n{text}");
        assert!(out.status.success(), "hpm {args:?}: {text}");
        assert!(
            text.contains(&format!("of {baud} baud")),
            "hpm {args:?}: {text}"
        );
    }
}

#[test]
fn help_lists_the_planners_and_presets() {
    for (args, choices) in [
        (
            &["run", "--help"][..],
            "baseline, learning, sampling, playback, replay",
        ),
        (&["train", "--help"][..], "paper, quick"),
    ] {
        let out = hpm(args);
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "hpm {args:?}");
        assert!(
            help.contains(&format!("[possible values: {choices}]")),
            "hpm {args:?}:\n{help}"
        );
    }
}

#[test]
fn teleop_refuses_a_task_file_it_cannot_read() {
    let out = hpm(&["teleop", "--rig", "--task", "tasks/no-such-task.toml"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--task") && err.contains("tasks/no-such-task.toml"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// The emulated rig is an explicit choice: the shipped robot file names no port, so a command
/// that reaches boards without `--rig` (or ports) is refused naming the file's field, before
/// anything connects; `--rig` with ports is a usage error; an option of the in-process rig on
/// a run with no board on it is refused by name.
#[test]
fn no_silent_emulator() {
    for cmd in ["teleop", "status", "bench-link"] {
        let out = hpm(&[cmd]);
        let err = String::from_utf8_lossy(&out.stderr);
        println!("hpm {cmd}: {}", err.lines().last().unwrap_or(""));
        assert_eq!(out.status.code(), Some(1), "hpm {cmd}: {err}");
        assert!(
            err.contains("robots/crane-x7.toml: joints[0].port is not set")
                && err.contains("--leader-ports")
                && err.contains("--rig"),
            "hpm {cmd}: {err}"
        );
        assert!(!err.contains("panicked"), "hpm {cmd}: {err}");
    }
    let out = hpm(&["teleop", "--rig", "--leader-ports", "rig"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--rig") && err.contains("--leader-ports"),
        "{err}"
    );
    let ports = ["/dev/hpm-no-such-board"; 7].join(",");
    for flag in ["--realtime", "--ideal-current-loop"] {
        let out = hpm(&[
            "teleop",
            "--leader-ports",
            &ports,
            "--follower-ports",
            &ports,
            flag,
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        println!("hpm teleop … {flag}: {}", err.lines().last().unwrap_or(""));
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!(
                "{flag} is an option of the in-process emulated rig"
            )),
            "{err}"
        );
    }
}
