//! `hpm demo --smoke` end to end (what CI runs): the whole pipeline — record the primitive and
//! validation demonstrations on the rig, train every model, evaluate the four planners on both
//! validation tasks, write the report — is wired; then `hpm eval` with the same seed
//! reproduces the demo's trials exactly.

use std::path::Path;
use std::process::Command;

const PLANNERS: [&str; 4] = ["baseline", "learning", "sampling", "playback"];
const TASKS: [&str; 2] = ["validation-right-to-left", "validation-two-object"];
const OUTCOMES: [&str; 8] = [
    "success",
    "missed_grasp",
    "dropped",
    "wrong_place",
    "stopped_after_first_object",
    "not_finished",
    "fault",
    "timeout",
];

fn hpm(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_hpm"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run hpm");
    if !out.status.success() {
        panic!(
            "hpm {args:?} failed: {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    out
}

/// Copies the folder tree `from` into `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

/// Asserts that two eval reports hold the same trials (every field but the planner's timing).
fn same_trials(a: &serde_json::Value, b: &serde_json::Value, what: &str) {
    let (a, b) = (
        a["results"].as_array().unwrap(),
        b["results"].as_array().unwrap(),
    );
    assert_eq!(a.len(), b.len(), "{what}");
    for (a, b) in a.iter().zip(b) {
        for (field, value) in b.as_object().unwrap() {
            if !field.starts_with("plan_") {
                assert_eq!(&a[field], value, "{what}: {field}");
            }
        }
    }
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_slice(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn demo_smoke_runs_the_whole_pipeline_and_trials_reproduce() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let out_s = out.to_str().unwrap();
    let start = std::time::Instant::now();
    hpm(&["demo", "--smoke", "--out", out_s, "--seed", "3"]);
    println!("hpm demo --smoke: {:.1} s", start.elapsed().as_secs_f64());

    // Demonstrations: 5 primitives + 2 validation tasks, one each.
    let ds = dataset::Dataset::open(out.join("dataset")).unwrap();
    assert_eq!(ds.episodes().len(), 7, "{:?}", ds.episodes());
    // One primitive library, shared by both tasks' models.
    let library = json(&out.join("models").join("primitives").join("library.json"));
    assert_eq!(library["primitives"].as_array().map(Vec::len), Some(50));
    let mut hashes = Vec::new();
    for task in TASKS {
        let model = out.join("models").join(task);
        let manifest = json(&model.join("manifest.json"));
        assert_eq!(manifest["target_task"], task);
        assert_eq!(manifest["primitives"].as_array().map(Vec::len), Some(50));
        assert_eq!(manifest["primitive_library"]["path"], "../primitives");
        hashes.push(manifest["primitive_library"]["hash"].clone());
        for planner in PLANNERS {
            let report = json(&out.join("eval").join(format!("{task}-{planner}.json")));
            let results = report["results"].as_array().unwrap();
            assert_eq!(results.len(), 2, "{task} {planner}");
            for r in results {
                let outcome = r["outcome"].as_str().unwrap();
                assert!(OUTCOMES.contains(&outcome), "{task} {planner}: {r}");
                // The trial ran (its networks are trained for two batches: one may well
                // fault within the first second).
                assert!(
                    r["duration_s"].as_f64().unwrap() > 0.1,
                    "{task} {planner}: {r}"
                );
            }
            let trials = dataset::Dataset::open(out.join("eval").join(task).join(planner)).unwrap();
            assert_eq!(
                trials.episodes().len(),
                2,
                "{task} {planner} trials recorded"
            );
        }
    }
    assert_eq!(hashes[0], hashes[1], "both models on the same library");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("## Primitive library") && md.contains("pick-place-left-to-right"),
        "{md}"
    );
    for planner in PLANNERS {
        assert!(
            md.lines()
                .any(|l| l.starts_with(&format!("| {planner} |")) && l.matches("/2)").count() == 2),
            "{planner} row with two measured cells:\n{md}"
        );
    }
    for f in [
        "success-rates.png",
        "episode-000-theta.png",
        "proportions-validation-two-object-sampling.png",
    ] {
        let meta = std::fs::metadata(out.join("figures").join(f)).unwrap();
        assert!(meta.len() > 1000, "{f}: {} bytes", meta.len());
    }

    // Same seed, same trials: re-run sampling on two-object with `hpm eval` (ideal current
    // loop, as the smoke run) and compare every measured field but the planner's wall time.
    let demo = json(&out.join("eval").join("validation-two-object-sampling.json"));
    let again = dir.path().join("again.json");
    hpm(&[
        "eval",
        "--task",
        "tasks/validation-two-object.toml",
        "--model",
        out.join("models")
            .join("validation-two-object")
            .to_str()
            .unwrap(),
        "--planner",
        "sampling",
        "--trials",
        "2",
        "--seed",
        &demo["seed"].to_string(),
        "--ideal-current-loop",
        "--out",
        again.to_str().unwrap(),
    ]);
    same_trials(&json(&again), &demo, "same seed, same trials");

    // Two training seeds, two jobs at once, on the same recording: the first seed's models
    // and trials are the single run's, whatever ran beside them; the report pools both.
    let multi = dir.path().join("multi");
    copy_dir(&out.join("dataset"), &multi.join("dataset"));
    let multi_s = multi.to_str().unwrap();
    hpm(&[
        "demo",
        "--smoke",
        "--out",
        multi_s,
        "--seed",
        "3",
        "--training-seeds",
        "2",
        "--jobs",
        "2",
    ]);
    for task in TASKS {
        let weights = |dir: &Path| std::fs::read(dir.join("weights.safetensors")).unwrap();
        let models = multi.join("models").join(task);
        assert_eq!(
            weights(&models.join("seed-3")),
            weights(&out.join("models").join(task)),
            "{task}: training seed 3 trains the same weights"
        );
        assert_ne!(
            weights(&models.join("seed-4")),
            weights(&models.join("seed-3"))
        );
        for planner in PLANNERS {
            let eval = multi.join("eval");
            let single = json(&out.join("eval").join(format!("{task}-{planner}.json")));
            let first = json(&eval.join(format!("{task}-{planner}-seed-3.json")));
            same_trials(&first, &single, &format!("{task} {planner}, seed 3"));
            assert!(eval.join(format!("{task}-{planner}-seed-4.json")).exists());
        }
    }
    let md = std::fs::read_to_string(multi.join("report.md")).unwrap();
    assert!(md.contains("--training-seeds 2"), "{md}");
    for planner in PLANNERS {
        assert!(
            md.lines()
                .any(|l| l.starts_with(&format!("| {planner} |")) && l.matches("/4)").count() == 2),
            "{planner} row pooling two models' trials:\n{md}"
        );
    }
}
