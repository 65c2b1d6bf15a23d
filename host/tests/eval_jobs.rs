//! `hpm eval --jobs`: trials run several at once give the same trials as one at a time, field
//! for field (but the planner's timing), and recording is refused with them.

mod common;

use common::cli::{hpm, text};
use serde_json::Value;

const MODEL: &str = "docs/demo-report/models/validation-right-to-left";

/// `hpm eval` of the committed right-to-left model with `extra` flags.
fn eval(extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "eval",
        "--task",
        "tasks/validation-right-to-left.toml",
        "--model",
        MODEL,
    ];
    args.extend_from_slice(extra);
    hpm(&args)
}

/// The report's trials without the fields that time the planner.
fn trials(report: &std::path::Path) -> Vec<Value> {
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(report).expect("a report")).expect("JSON");
    v["results"]
        .as_array()
        .expect("results")
        .iter()
        .map(|r| {
            let mut r = r.clone();
            let o = r.as_object_mut().expect("a trial object");
            o.remove("plan_mean_us");
            o.remove("plan_max_us");
            r
        })
        .collect()
}

#[test]
fn trials_at_once_are_the_trials_one_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let mut got = Vec::new();
    for jobs in ["1", "3"] {
        let report = dir.path().join(format!("jobs-{jobs}.json"));
        let out = eval(&[
            "--planner",
            "baseline",
            "--trials",
            "3",
            "--seed",
            "7",
            "--ideal-current-loop",
            "--jobs",
            jobs,
            "--out",
            report.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "jobs {jobs}: {}", text(&out));
        got.push(trials(&report));
    }
    assert_eq!(got[0].len(), 3);
    assert_eq!(got[0], got[1], "--jobs 3 changed a trial");
    // Every trial says where the task's one object ended against its zone, and the placement
    // error is that offset's length.
    for t in &got[0] {
        let z = t["zone_offsets"].as_array().expect("zone offsets");
        assert_eq!(z.len(), 1, "{t}");
        assert_eq!(z[0]["object"], "sponge", "{t}");
        let (dx, dy) = (
            z[0]["dx_m"].as_f64().unwrap(),
            z[0]["dy_m"].as_f64().unwrap(),
        );
        let err = t["placement_error_m"].as_f64().unwrap();
        assert!((dx.hypot(dy) - err).abs() < 1e-12, "{t}");
        // And how closely each of the six arm joints (not the gripper) followed its command:
        // a moving follower never exactly, and never past the rig's 0.5 rad tracking trip.
        let tracking = t["tracking"].as_array().expect("tracking");
        let joints: Vec<&str> = tracking
            .iter()
            .map(|j| j["joint"].as_str().unwrap())
            .collect();
        assert_eq!(
            joints,
            ["joint1", "joint2", "joint4", "joint5", "joint6", "joint7"],
            "{t}"
        );
        for j in tracking {
            let (rms, max) = (
                j["rms_rad"].as_f64().unwrap(),
                j["max_rad"].as_f64().unwrap(),
            );
            assert!(rms > 0.0 && rms <= max && max < 0.5, "{j}");
        }
    }
}

#[test]
fn trials_at_once_are_not_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let out = eval(&[
        "--trials",
        "2",
        "--jobs",
        "2",
        "--record",
        dir.path().join("trials").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(text(&out).contains("--record"), "{}", text(&out));
}
