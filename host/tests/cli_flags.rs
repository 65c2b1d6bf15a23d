//! Numeric flags are checked before anything connects or moves: a negative, zero, NaN or
//! infinite duration or window is refused by `hpm` with an error naming the flag and the
//! value, exit status 2 (usage), and no panic.

use std::process::Command;

#[test]
fn bad_durations_and_windows_are_refused_naming_the_flag() {
    let cases: [(&[&str], &str, &str); 6] = [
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
        (&["bench", "--seconds", "inf"], "--seconds", "inf"),
        (
            &["run", "--model", "none", "--duration", "soon"],
            "--duration",
            "soon",
        ),
    ];
    for (args, flag, value) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_hpm"))
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .args(args)
            .output()
            .expect("run hpm");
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
