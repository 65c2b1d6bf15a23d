//! Primitive libraries: trained once and shared by two task models; primitives added and
//! removed without retraining them (sampling- and playback-based models run on the edited
//! library, the learning-based one refuses it); and every refusal names its file and field.
#![cfg(feature = "train")]

use learn::model::{Expectation, Library, Model, PlannerKind, LIBRARY_FILE, WEIGHTS_FILE};
use learn::planner::SamplingConfig;
use learn::prepare::Demonstrations;
use learn::synthetic::demonstrations_of_tasks;
use learn::train::library::{add_primitives, train_library};
use learn::train::{train_demonstrations_on, Progress, TrainConfig};
use learn::LearnError;
use std::path::{Path, PathBuf};

/// Episode tasks: two primitive tasks (0, 1), two target tasks with two episodes each.
const TASKS: [&str; 6] = ["prim-a", "prim-b", "task-x", "task-y", "task-x", "task-y"];

fn temp_dir(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("hpm-library-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn small(target: &str) -> TrainConfig {
    TrainConfig {
        max_epochs: 1,
        batches_per_epoch: 2,
        validation_batches: 1,
        primitives_per_demo: 3,
        target_task: target.into(),
        primitive_tasks: vec!["prim-a".into(), "prim-b".into()],
        learning_primitives: 0,
        ..TrainConfig::quick()
    }
}

fn data() -> Demonstrations {
    demonstrations_of_tasks(&TASKS, 1200)
}

/// Trains the library of `data()` (primitives from `prim-a`, `prim-b`) into `dir`.
fn library(dir: &Path) -> Library {
    let d = data();
    let prims: Vec<usize> = (0..d.demos.len())
        .filter(|&p| d.demos[p].task.starts_with("prim-"))
        .collect();
    train_library(&small(""), &d, &prims, dir, Progress::Hidden)
        .expect("library trains")
        .library
}

/// One update of `kind` on `model` from the first target episode's first state: its finite
/// output and, for planners that weigh primitives, the number of proportions.
fn one_update(model: &Model, kind: PlannerKind) -> Result<(Vec<f32>, usize), LearnError> {
    let mut planner = model.planner(kind, &SamplingConfig::default(), None)?;
    let d = model.manifest().state_dim();
    let f = &data().demos[2].follower[..d];
    let mut out = vec![0.0; d];
    let mut count = 0;
    for _ in 0..3 {
        let p = planner.update(f, &mut out).expect("update");
        count = p.primitives.len();
    }
    assert!(out.iter().all(|v| v.is_finite()), "{kind:?}: {out:?}");
    Ok((out, count))
}

fn expect_library(dir: &Path) -> Expectation {
    Expectation {
        library: Some(dir.to_path_buf()),
        ..Expectation::default()
    }
}

#[test]
fn one_library_serves_two_task_models_and_edits_need_no_retraining() {
    let root = temp_dir("serve");
    let lib_dir = root.join("primitives");
    let lib = library(&lib_dir);
    assert_eq!(lib.manifest().primitives.len(), 6, "2 demos × 3 segments");
    let d = data();
    for task in ["task-x", "task-y"] {
        let dir = root.join(task);
        let report = train_demonstrations_on(&small(task), &d, &lib, &dir, Progress::Hidden)
            .expect("task model trains on the library");
        // Only the task's networks were trained, and the model has no primitive of its own.
        assert!(
            report
                .networks
                .iter()
                .all(|n| !n.name.starts_with("primitive.") && n.name != "l_to_f"),
            "{:?}",
            report.networks
        );
        let own = learn::model::TensorStore::load(&dir.join(WEIGHTS_FILE)).expect("weights");
        assert!(own.names().all(|n| !n.starts_with("primitive.")));
        let model = Model::load(&dir, &Expectation::default()).expect("loads with its library");
        let r = model.manifest().primitive_library.as_ref().expect("a ref");
        assert_eq!(
            (r.path.as_str(), r.hash.as_str()),
            ("../primitives", lib.hash())
        );
        assert_eq!(model.manifest().normaliser, lib.manifest().normaliser);
        for kind in [PlannerKind::Sampling, PlannerKind::Playback] {
            assert_eq!(one_update(&model, kind).expect("runs").1, 6);
        }
        one_update(&model, PlannerKind::Learning).expect("learning runs on its own library");
        one_update(&model, PlannerKind::Baseline).expect("baseline runs");
    }

    // Add the primitives of a task-x demonstration to a copy: the sampling- and
    // playback-based models run on it with no retraining, the learning-based one refuses it.
    let edited = root.join("edited");
    let mut copy = lib.clone();
    copy.save(&edited).expect("copy");
    let report = add_primitives(&edited, &d, "task-x", Progress::Hidden).expect("add");
    assert_eq!(
        report.trained_ids,
        vec![6, 7, 8],
        "one held-in task-x episode × 3"
    );
    assert!(report.largest_z.is_some_and(|z| z.is_finite()));
    let added = Library::load(&edited, &Expectation::default()).expect("edited loads");
    assert_ne!(added.hash(), lib.hash());
    assert_eq!(added.manifest().next_id, 9);
    let model_dir = root.join("task-x");
    let model = Model::load(&model_dir, &expect_library(&edited)).expect("runs on the edit");
    for kind in [PlannerKind::Sampling, PlannerKind::Playback] {
        assert_eq!(one_update(&model, kind).expect("runs").1, 9, "{kind:?}");
    }
    let err = one_update(&model, PlannerKind::Learning).expect_err("learning refuses");
    let text = err.to_string();
    assert!(
        matches!(err, LearnError::LibraryChanged { .. })
            && text.contains(lib.hash())
            && text.contains(added.hash()),
        "{text}"
    );

    // The model refers to its library by a relative path: moved together, they still load.
    let moved = root.with_extension("moved");
    let _ = std::fs::remove_dir_all(&moved);
    std::fs::rename(&root, &moved).expect("move");
    Model::load(&moved.join("task-y"), &Expectation::default()).expect("loads after a move");
    std::fs::rename(&moved, &root).expect("move back");

    // Remove two of the original primitives: ids stay, the models run on the rest.
    let mut removed = added.clone();
    removed.remove(&[0, 4]).expect("remove");
    removed.save(&edited).expect("save");
    let ids: Vec<usize> = Library::load(&edited, &Expectation::default())
        .expect("loads")
        .manifest()
        .primitives
        .iter()
        .map(|p| p.id)
        .collect();
    assert_eq!(ids, vec![1, 2, 3, 5, 6, 7, 8]);
    let model = Model::load(&model_dir, &expect_library(&edited)).expect("loads");
    assert_eq!(
        one_update(&model, PlannerKind::Sampling).expect("runs").1,
        7
    );

    // Removing an unknown id or every primitive is refused and leaves the library as it was.
    let err = removed.remove(&[0]).expect_err("id 0 is gone").to_string();
    assert!(err.contains("primitives") && err.contains("id 0"), "{err}");
    let err = removed.remove(&ids).expect_err("all").to_string();
    assert!(err.contains("at least one primitive left"), "{err}");
    assert_eq!(removed.manifest().primitives.len(), 7);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn bad_libraries_are_refused_naming_file_and_field() {
    let root = temp_dir("refuse");
    let lib_dir = root.join("primitives");
    let lib = library(&lib_dir);
    let model_dir = root.join("model");
    train_demonstrations_on(
        &small("task-x"),
        &data(),
        &lib,
        &model_dir,
        Progress::Hidden,
    )
    .expect("trains");

    // Another robot or joint count.
    let err = Library::load(
        &lib_dir,
        &Expectation {
            robot: Some("crane-x7".into()),
            ..Expectation::default()
        },
    )
    .expect_err("robot")
    .to_string();
    assert!(
        err.contains(LIBRARY_FILE) && err.contains("`robot`"),
        "{err}"
    );
    let err = Library::load(
        &lib_dir,
        &Expectation {
            joints: Some(7),
            ..Expectation::default()
        },
    )
    .expect_err("joints")
    .to_string();
    assert!(err.contains("`joints`"), "{err}");

    // A library with another normaliser does not fit the model.
    let other = root.join("other");
    let mut m = lib.manifest().clone();
    m.normaliser.mean[0] += 0.5;
    Library::new(m, lib.store().clone())
        .expect("a valid library")
        .save(&other)
        .expect("saved");
    let err = Model::load(&model_dir, &expect_library(&other))
        .expect_err("normaliser")
        .to_string();
    assert!(
        err.contains("manifest.json") && err.contains("`normaliser`") && err.contains("other"),
        "{err}"
    );

    // A training configuration that differs from the library in a shared setting: the
    // horizon, or the normaliser's std floor (the task's networks read the library's
    // normaliser, so a different floor would have no effect).
    let shared = [
        (
            "horizon",
            TrainConfig {
                horizon: 2,
                ..small("task-x")
            },
        ),
        (
            "std_floor",
            TrainConfig {
                std_floor: small("task-x").std_floor * 2.0,
                ..small("task-x")
            },
        ),
    ];
    for (field, cfg) in shared {
        let err = train_demonstrations_on(&cfg, &data(), &lib, &root.join(field), Progress::Hidden)
            .expect_err(field)
            .to_string();
        assert!(
            err.contains(LIBRARY_FILE) && err.contains(&format!("`{field}`")),
            "{err}"
        );
    }

    // A corrupted or missing weights file.
    let broken = root.join("broken");
    lib.clone().save(&broken).expect("copy");
    let w = broken.join(WEIGHTS_FILE);
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
    let err = Library::load(&broken, &Expectation::default())
        .expect_err("truncated")
        .to_string();
    assert!(err.contains(WEIGHTS_FILE), "{err}");
    std::fs::remove_file(&w).unwrap();
    let err = Model::load(&model_dir, &expect_library(&broken))
        .expect_err("missing")
        .to_string();
    assert!(err.contains(WEIGHTS_FILE), "{err}");

    // A tensor missing from an otherwise valid file names the tensor.
    let mut store = lib.store().clone();
    store.remove_prefix("primitive.2.");
    let err = Library::new(lib.manifest().clone(), store)
        .expect_err("tensor")
        .to_string();
    assert!(err.contains("primitive.2.0.weight"), "{err}");

    // A failed add (a task the dataset does not have) leaves the library as it was and no
    // half-written folder beside it.
    let before = std::fs::read(lib_dir.join(LIBRARY_FILE)).unwrap();
    let err = add_primitives(&lib_dir, &data(), "task-z", Progress::Hidden)
        .expect_err("no such task")
        .to_string();
    assert!(err.contains("task-z"), "{err}");
    assert_eq!(std::fs::read(lib_dir.join(LIBRARY_FILE)).unwrap(), before);
    let leftovers: Vec<String> = std::fs::read_dir(&root)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    // Saving a library over a folder that is not one (a model, a dataset) is refused and
    // leaves it as it was.
    let before = std::fs::read(model_dir.join("manifest.json")).unwrap();
    let err = lib
        .clone()
        .save(&model_dir)
        .expect_err("a model folder is not a library")
        .to_string();
    assert!(
        err.contains("`folder`") && err.contains("left as it was"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(model_dir.join("manifest.json")).unwrap(),
        before
    );

    // `--primitives` for a model that stores its own primitives (from before libraries).
    let self_contained = root.join("self-contained");
    let model = Model::load(&model_dir, &Expectation::default()).expect("loads");
    let mut manifest = model.manifest().clone();
    manifest.primitive_library = None;
    Model::new(manifest, model.store().clone())
        .expect("valid")
        .save(&self_contained)
        .expect("saved");
    Model::load(&self_contained, &Expectation::default()).expect("a self-contained model loads");
    let err = Model::load(&self_contained, &expect_library(&lib_dir))
        .expect_err("no library to replace")
        .to_string();
    assert!(err.contains("`primitive_library`"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}
