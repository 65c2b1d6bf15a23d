//! A primitive library edited under a trained model, on the rig: one more demonstration's
//! primitives are added to the committed demo's library (`hpm primitives add`), and the
//! sampling-based right-to-left model runs on it with no retraining — finite, in-limit
//! commands, and the new primitives among the weighted samples while the arm does what they
//! were cut from; the learning-based model refuses the edited library, naming both hashes;
//! `hpm primitives remove` takes them out again.
#![cfg(feature = "rig")]

mod common;

use common::cli::{hpm, text};
use learn::model::{Expectation, Library, Model, PlannerKind};
use std::path::{Path, PathBuf};

const MODEL: &str = "docs/demo-report/models/validation-right-to-left";
const LIBRARY: &str = "docs/demo-report/models/primitives";
const TASK: &str = "tasks/validation-right-to-left.toml";

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Copies the files of folder `from` into a new folder `to`.
fn copy_files(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

fn library_at(dir: &Path) -> Library {
    Library::load(dir, &Expectation::default()).expect("library loads")
}

/// One seeded sampling trial of the committed model on `library` (ideal current loop):
/// the trial, its recording folder and the proportions trace.
fn trial(
    library: &Path,
    record: &Path,
) -> (host::eval::EvalReport, host::eval::ProportionTrace, Model) {
    let robot = robot::Robot::load(root().join("robots/crane-x7.toml")).expect("robot");
    let model = Model::load(
        &root().join(MODEL),
        &Expectation {
            library: Some(library.to_path_buf()),
            ..Expectation::default()
        },
    )
    .expect("the model loads on the edited library");
    let config = host::eval::EvalConfig {
        robot,
        task: hil_mock::task::Task::load(root().join(TASK)).expect("task"),
        variant: Some("execution".into()),
        planner: PlannerKind::Sampling,
        sampling: learn::planner::SamplingConfig::default(),
        hold: host::command_ramp::Hold::Step,
        trials: 1,
        seed: 11,
        ideal_current_loop: true,
        record: Some(record.to_path_buf()),
        jobs: 1,
    };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (report, trace) = rt
        .block_on(host::eval::evaluate(&config, &model, |_| {}))
        .expect("the trial runs");
    (report, trace, model)
}

/// Asserts that every recorded leader reference of trial 0 in `record` is finite and within
/// the model's command limits.
fn commands_in_limits(record: &Path, model: &Model) {
    let ep = dataset::Dataset::open(record).unwrap().load(0).unwrap();
    let m = model.manifest();
    let d = m.state_dim();
    assert!(!ep.leader.is_empty());
    for row in ep.leader.chunks_exact(d) {
        for (c, &v) in row.iter().enumerate() {
            assert!(
                v.is_finite() && v >= m.limits_lower[c] - 1e-4 && v <= m.limits_upper[c] + 1e-4,
                "channel {c}: {v} outside [{}, {}]",
                m.limits_lower[c],
                m.limits_upper[c]
            );
        }
    }
}

#[test]
fn added_primitives_run_under_a_trained_model_and_removed_ones_go() {
    let tmp = tempfile::tempdir().unwrap();
    let lib = tmp.path().join("primitives");
    copy_files(&root().join(LIBRARY), &lib);
    let original = library_at(&lib);
    let n = original.manifest().primitives.len();

    // One more demonstration of the right-to-left task, recorded on the rig.
    let data = tmp.path().join("more");
    let out = hpm(&[
        "record",
        "--rig",
        "--ideal-current-loop",
        "--seed",
        "77",
        "--task",
        TASK,
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let out = hpm(&[
        "primitives",
        "add",
        lib.to_str().unwrap(),
        "--dataset",
        data.to_str().unwrap(),
        "--task",
        "validation-right-to-left",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let added = library_at(&lib);
    let k = added.manifest().primitives.len() - n;
    assert_eq!(k, 10, "one demonstration × 10 segments");
    assert_ne!(added.hash(), original.hash());
    let listed = text(&hpm(&["primitives", "list", lib.to_str().unwrap()]));
    assert!(
        listed.contains(&format!("\n{n:<5} validation-right-to-left")),
        "{listed}"
    );

    let record = tmp.path().join("trial-added");
    let (report, trace, model) = trial(&lib, &record);
    assert_eq!(report.results.len(), 1);
    assert!(
        report.results[0].duration_s > 1.0,
        "{:?}",
        report.results[0]
    );
    commands_in_limits(&record, &model);
    assert!(trace.iter().all(|(_, w)| w.len() == n + k));
    // The new primitives (table positions n..n+k) are weighted at some updates.
    let new_weight = |w: &[f32]| w[n..].iter().sum::<f32>();
    let weighted = trace.iter().filter(|(_, w)| new_weight(w) > 0.0).count();
    assert!(
        weighted > 0,
        "the {k} new primitives never got weight in {} updates",
        trace.len()
    );
    println!(
        "new primitives weighted at {weighted} of {} updates, mean share {:.3}",
        trace.len(),
        trace.iter().map(|(_, w)| new_weight(w)).sum::<f32>() / trace.len() as f32
    );

    // The learning-based model's head is sized to the library it was trained with.
    let err = model
        .planner(
            PlannerKind::Learning,
            &learn::planner::SamplingConfig::default(),
            None,
        )
        .err()
        .expect("the learning-based planner refuses an edited library")
        .to_string();
    assert!(
        err.contains(original.hash()) && err.contains(added.hash()),
        "{err}"
    );

    // Remove the new ones again: the model runs on the original primitives.
    let ids: Vec<String> = (n..n + k).map(|i| i.to_string()).collect();
    let out = hpm(&[
        "primitives",
        "remove",
        lib.to_str().unwrap(),
        &ids.join(","),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(library_at(&lib).manifest().primitives.len(), n);
    let record = tmp.path().join("trial-removed");
    let (_, trace, model) = trial(&lib, &record);
    commands_in_limits(&record, &model);
    assert!(trace.iter().all(|(_, w)| w.len() == n));
    let out = hpm(&["primitives", "remove", lib.to_str().unwrap(), "999"]);
    assert!(
        !out.status.success() && text(&out).contains("id 999"),
        "{}",
        text(&out)
    );
}
