//! Training of a primitive library ([`crate::model::Library`]): one lower MLP per primitive
//! segment of the primitive demonstrations and the L-to-F MLP, and adding the primitives of
//! new demonstrations to a trained library without touching the rest.
//!
//! The L-to-F MLP, the normaliser and the command limits learn from every demonstration
//! handed in (as in a model trained in one go); the primitives only from the primitive
//! demonstrations.

use super::{
    decimation_of, mlp_sizes, prepare_config, progress_bar, Ctx, Curve, NetworkSummary, Progress,
    TrainConfig, REPORT_FILE,
};
use crate::error::LearnError;
use crate::model::{
    names, HeldOutError, Library, LibraryManifest, LibraryPrimitive, NetworkEntry, TensorStore,
};
use crate::prepare::{prepare, Demonstrations, PrepareConfig, Prepared};
use crate::roles::{assign, Roles};
use burn::module::Module;
use burn::tensor::Device;
use indicatif::ProgressBar;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use super::held_out;
use super::nets::{Init, MlpNet};

/// What training a library (or adding to one) produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LibraryReport {
    /// The library folder written.
    pub dir: PathBuf,
    /// Its content hash.
    pub hash: String,
    /// Primitives in the library now.
    pub primitives: usize,
    /// Ids of the primitives this run trained.
    pub trained_ids: Vec<usize>,
    /// Per trained network (primitives, and the L-to-F MLP when the library was trained).
    pub networks: Vec<NetworkSummary>,
    /// Held-out error of the L-to-F MLP and of the primitives pooled.
    pub held_out: Vec<HeldOutError>,
    /// Largest |z-score| of the new demonstrations under the library's normaliser (`add`
    /// only; beyond the library's own largest the networks extrapolate).
    pub largest_z: Option<f32>,
    /// Non-fatal problems.
    pub warnings: Vec<String>,
    /// Wall time, s.
    pub seconds: f64,
}

/// A trained library with its report and loss curves.
pub struct TrainedLibrary {
    /// The library, saved.
    pub library: Library,
    /// What was trained.
    pub report: LibraryReport,
    /// Loss curves of every network trained.
    pub curves: Vec<Curve>,
}

/// `add` warns when new data reaches this many times the library's own largest |z|.
const FAR_Z: f32 = 1.25;

/// Trains the library of `config` on `data` (primitives cut from the demonstrations at
/// positions `primitive`) and writes it to `dir` (`library.json`, `weights.safetensors`,
/// `training.json`). Its primitives train on every core at once.
pub fn train_library(
    config: &TrainConfig,
    data: &Demonstrations,
    primitive: &[usize],
    dir: &Path,
    progress: Progress,
) -> Result<TrainedLibrary, LearnError> {
    train_library_on(config, data, primitive, dir, progress, cores())
}

/// [`train_library`] with its primitives trained `threads` at once (each on its own thread):
/// the same library on any number.
pub fn train_library_on(
    config: &TrainConfig,
    data: &Demonstrations,
    primitive: &[usize],
    dir: &Path,
    progress: Progress,
    threads: usize,
) -> Result<TrainedLibrary, LearnError> {
    let started = Instant::now();
    let decimation = decimation_of(config, data)?;
    let roles = Roles {
        target: Vec::new(),
        primitive: primitive.to_vec(),
    };
    let prepared = prepare(data, &roles, &prepare_config(config, decimation))?;
    let device = Device::flex().autodiff();
    let mut ctx = Ctx {
        cfg: config,
        data: &prepared,
        device,
        bar: progress_bar(progress),
        curves: Vec::new(),
    };
    let mut init = Init::new(config.seed);
    let mut store = TensorStore::new();
    let mut networks = Vec::new();
    let mut primitives = Vec::new();
    for (k, (p, entry, tensors)) in train_primitives(&mut ctx, &mut init, data, 0, threads)?
        .into_iter()
        .enumerate()
    {
        debug_assert_eq!(p.id, k);
        primitives.push(p);
        networks.push(entry);
        store.absorb(tensors);
    }
    let d = prepared.dim;
    let ltof = MlpNet::new(
        &mlp_sizes(2 * d, config.l_to_f, d),
        &mut init,
        &ctx.device.clone(),
    );
    let (ltof, curve) = ctx.fit_burn(
        ltof,
        names::L_TO_F,
        seed(config, 3),
        &prepared.all_steps,
        None,
        Ctx::ltof_loss,
        &ctx.bar,
    )?;
    ctx.curves.push(curve);
    networks.push(ltof.valid().export(names::L_TO_F, &mut store)?);
    let l_to_f_held_out = held_out::mlp_error(
        &prepared,
        &ltof.valid(),
        held_out::MlpKind::LToF,
        config.activation,
        names::L_TO_F,
        &prepared.all_steps.1,
        &ctx.device.clone().inner(),
    )?;
    ctx.bar.finish_and_clear();
    let manifest = LibraryManifest {
        format_version: crate::model::library::LIBRARY_FORMAT_VERSION,
        robot: data.robot.clone(),
        joints: data.joint_names.len(),
        joint_names: data.joint_names.clone(),
        servo_rate_hz: data.servo_rate_hz,
        decimation,
        horizon: prepared.horizon,
        activation: config.activation,
        lower_target: prepared.lower_target,
        residual_l_to_f: prepared.residual_l_to_f,
        normaliser: prepared.norm.clone(),
        largest_z: largest_z(&prepared, &(0..data.demos.len()).collect::<Vec<_>>()),
        limits_lower: prepared.limits.0.clone(),
        limits_upper: prepared.limits.1.clone(),
        networks,
        next_id: primitives.len(),
        primitives,
        primitive_episodes: primitive.iter().map(|&p| data.demos[p].episode).collect(),
        primitive_tasks: tasks_of(data, primitive),
        l_to_f_held_out,
        training: serde_json::to_value(config).map_err(|e| LearnError::Json {
            path: dir.join(crate::model::LIBRARY_FILE),
            source: e,
        })?,
    };
    let mut library = Library::new(manifest, store)?;
    library.save(dir)?;
    let trained_ids = (0..library.manifest().primitives.len()).collect();
    let curves = std::mem::take(&mut ctx.curves);
    let report = report(&library, trained_ids, &curves, None, started);
    write_report(dir, &report, &curves)?;
    Ok(TrainedLibrary {
        library,
        report,
        curves,
    })
}

/// Cuts the demonstrations of `task` in `data` into primitives (segmented as the library's
/// own were), trains them alone with the library's settings and normaliser, and adds them to
/// the library at `dir`, which is rewritten whole or left as it was.
pub fn add_primitives(
    dir: &Path,
    data: &Demonstrations,
    task: &str,
    progress: Progress,
) -> Result<LibraryReport, LearnError> {
    let started = Instant::now();
    let mut library = Library::load(
        dir,
        &crate::model::Expectation {
            robot: Some(data.robot.clone()),
            joints: Some(data.joint_names.len()),
            library: None,
        },
    )?;
    let lib = library.manifest().clone();
    let file = dir.join(crate::model::LIBRARY_FILE);
    let config: TrainConfig =
        serde_json::from_value(lib.training.clone()).map_err(|e| LearnError::Json {
            path: file.clone(),
            source: e,
        })?;
    let decimation = decimation_of(&config, data)?;
    if decimation != lib.decimation || data.servo_rate_hz != lib.servo_rate_hz {
        return Err(LearnError::Mismatch {
            file,
            field: "servo_rate_hz".into(),
            expected: format!("{} Hz (the new demonstrations')", data.servo_rate_hz),
            found: format!("{} Hz", lib.servo_rate_hz),
        });
    }
    let roles = Roles {
        target: Vec::new(),
        primitive: assign(data, "", &[task.to_string()])?.primitive,
    };
    // Segment lengths from their own stream, so that a second `add` of the same recording
    // does not repeat the first's cuts.
    let prepared = prepare(
        data,
        &roles,
        &PrepareConfig {
            normaliser: Some(lib.normaliser.clone()),
            seed: config.seed.wrapping_add(lib.next_id as u64),
            ..prepare_config(&config, decimation)
        },
    )?;
    let largest_z = largest_z(&prepared, &roles.primitive);
    let mut ctx = Ctx {
        cfg: &config,
        data: &prepared,
        device: Device::flex().autodiff(),
        bar: progress_bar(progress),
        curves: Vec::new(),
    };
    let mut init = Init::new(config.seed.wrapping_add(lib.next_id as u64));
    let added = train_primitives(&mut ctx, &mut init, data, lib.next_id, cores())?;
    ctx.bar.finish_and_clear();
    let trained_ids = added.iter().map(|(p, _, _)| p.id).collect();
    library.add(
        added,
        roles.primitive.iter().map(|&p| data.demos[p].episode),
        tasks_of(data, &roles.primitive),
    )?;
    library.save(dir)?;
    let curves = std::mem::take(&mut ctx.curves);
    let mut report = report(&library, trained_ids, &curves, Some(largest_z), started);
    if largest_z > FAR_Z * lib.largest_z {
        report.warnings.push(format!(
            "the new demonstrations reach |z| = {largest_z:.1} under the library's normaliser, \
             beyond the {:.1} of its own data (it is never refitted): its networks \
             extrapolate there",
            lib.largest_z
        ));
    }
    Ok(report)
}

/// Trains one lower MLP per segment of `ctx.data`, ids from `first_id`, each its tensors and
/// entry. The networks are independent (each its own seed, data and initial weights, drawn
/// from `init` in id order first), so they train `threads` at once, one per thread, with the
/// same result as one after another; their curves go to `ctx.curves` in id order.
fn train_primitives(
    ctx: &mut Ctx<'_>,
    init: &mut Init,
    data: &Demonstrations,
    first_id: usize,
    threads: usize,
) -> Result<Vec<PrimitiveOut>, LearnError> {
    let p: &Prepared = ctx.data;
    let sizes = mlp_sizes((1 + p.horizon) * p.dim, ctx.cfg.lower, p.dim);
    let count = p.segments.len();
    // Built here, in id order, so that each network's initial weights do not depend on the
    // threads; the workers then take them one at a time.
    let queue = Mutex::new(
        (0..count)
            .map(|_| MlpNet::new(&sizes, init, &ctx.device))
            .enumerate()
            .collect::<Vec<_>>()
            .into_iter(),
    );
    ctx.bar.set_length(count as u64);
    ctx.bar.set_position(0);
    ctx.bar.set_message("primitives");
    let shared: &Ctx<'_> = ctx;
    let mut done: Vec<(usize, Result<Trained, LearnError>)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads.clamp(1, count.max(1)))
            .map(|_| {
                scope.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        // The lock is released before the network trains.
                        let next = queue.lock().ok().and_then(|mut q| q.next());
                        let Some((k, net)) = next else {
                            return out;
                        };
                        out.push((k, train_primitive(shared, net, data, first_id, k)));
                        shared.bar.inc(1);
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_default())
            .collect()
    });
    done.sort_by_key(|(k, _)| *k);
    if done.len() != count {
        return Err(LearnError::Training(
            "a primitive worker thread panicked".into(),
        ));
    }
    let mut out = Vec::with_capacity(count);
    for (_, result) in done {
        let trained = result?;
        ctx.curves.push(trained.curve);
        out.push(trained.primitive);
    }
    Ok(out)
}

/// The cores this process may use: how many primitives train at once.
fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A trained primitive: its library entry, network entry and tensors.
type PrimitiveOut = (LibraryPrimitive, NetworkEntry, TensorStore);

/// A primitive trained by a worker thread, with its loss curve.
struct Trained {
    primitive: PrimitiveOut,
    curve: Curve,
}

/// Trains the `k`-th segment's lower MLP `net` (id `first_id + k`) and exports it.
fn train_primitive(
    ctx: &Ctx<'_>,
    net: MlpNet,
    data: &Demonstrations,
    first_id: usize,
    k: usize,
) -> Result<Trained, LearnError> {
    let p: &Prepared = ctx.data;
    let segment = &p.segments[k];
    let id = first_id + k;
    let name = names::primitive(id);
    let (m, curve) = ctx.fit_burn(
        net,
        &name,
        seed(ctx.cfg, 100 + id as u64),
        &p.primitive_samples[k],
        None,
        Ctx::lower_loss,
        &ProgressBar::hidden(),
    )?;
    let mut tensors = TensorStore::new();
    let entry = m.valid().export(&name, &mut tensors)?;
    let held_out = held_out::mlp_error(
        p,
        &m.valid(),
        held_out::MlpKind::Lower,
        ctx.cfg.activation,
        &name,
        &p.primitive_samples[k].1,
        &ctx.device.clone().inner(),
    )?;
    let task = data
        .demos
        .iter()
        .find(|e| e.episode == segment.episode)
        .map(|e| e.task.clone())
        .unwrap_or_default();
    let primitive = LibraryPrimitive {
        id,
        task,
        dataset_hash: data.dataset_hash.clone(),
        episode: segment.episode,
        start: segment.start,
        end: segment.end,
        held_out,
    };
    Ok(Trained {
        primitive: (primitive, entry, tensors),
        curve,
    })
}

/// The sorted tasks of the demonstrations at `positions`.
fn tasks_of(data: &Demonstrations, positions: &[usize]) -> Vec<String> {
    let mut tasks: Vec<String> = positions
        .iter()
        .map(|&p| data.demos[p].task.clone())
        .collect();
    tasks.sort();
    tasks.dedup();
    tasks
}

/// The seed of network `k` (as the task models derive theirs).
fn seed(config: &TrainConfig, k: u64) -> u64 {
    config.seed.wrapping_mul(1_000_003).wrapping_add(k)
}

/// Largest |z| over the leader and follower data of the demonstrations at `positions`.
fn largest_z(p: &Prepared, positions: &[usize]) -> f32 {
    positions
        .iter()
        .flat_map(|&k| p.leader[k].iter().chain(&p.follower[k]))
        .fold(0.0f32, |m, v| m.max(v.abs()))
}

fn report(
    library: &Library,
    trained_ids: Vec<usize>,
    curves: &[Curve],
    largest_z: Option<f32>,
    started: Instant,
) -> LibraryReport {
    let m = library.manifest();
    let prims: Vec<HeldOutError> = m
        .primitives
        .iter()
        .filter_map(|p| p.held_out.clone())
        .collect();
    let mut held_out: Vec<HeldOutError> = m.l_to_f_held_out.iter().cloned().collect();
    held_out.extend(HeldOutError::pooled(&prims, "primitives"));
    LibraryReport {
        dir: library.dir().to_path_buf(),
        hash: library.hash().to_string(),
        primitives: m.primitives.len(),
        trained_ids,
        networks: curves.iter().map(NetworkSummary::of).collect(),
        held_out,
        largest_z,
        warnings: Vec::new(),
        seconds: started.elapsed().as_secs_f64(),
    }
}

fn write_report(dir: &Path, report: &LibraryReport, curves: &[Curve]) -> Result<(), LearnError> {
    let path = dir.join(REPORT_FILE);
    let json =
        serde_json::to_vec_pretty(&serde_json::json!({ "report": report, "curves": curves }))
            .map_err(|e| LearnError::Json {
                path: path.clone(),
                source: e,
            })?;
    crate::model::store::write_atomic(&path, &json)
}

/// Refuses a training configuration whose settings shared with the library differ from the
/// library's (a task model runs the library's primitives on its plan, so they must agree):
/// the error names the library file, the field and both values.
pub fn check_config(
    config: &TrainConfig,
    decimation: usize,
    library: &Library,
) -> Result<(), LearnError> {
    let l = library.manifest();
    let mut pairs: Vec<(&str, String, String)> = vec![
        (
            "model_period_s",
            format!("{decimation} servo ticks"),
            format!("{} servo ticks", l.decimation),
        ),
        ("horizon", config.horizon.to_string(), l.horizon.to_string()),
        (
            "activation",
            format!("{:?}", config.activation),
            format!("{:?}", l.activation),
        ),
        (
            "lower_target",
            format!("{:?}", config.lower_target),
            format!("{:?}", l.lower_target),
        ),
        (
            "residual_l_to_f",
            config.residual_l_to_f.to_string(),
            l.residual_l_to_f.to_string(),
        ),
    ];
    // The task's networks read the library's normaliser, so a different floor in the task's
    // configuration would silently have no effect. Libraries store their configuration.
    if let Some(floor) = l.training.get("std_floor").and_then(|v| v.as_f64()) {
        pairs.push((
            "std_floor",
            config.std_floor.to_string(),
            (floor as f32).to_string(),
        ));
    }
    for (field, ours, theirs) in pairs {
        if ours != theirs {
            return Err(LearnError::Mismatch {
                file: library.dir().join(crate::model::LIBRARY_FILE),
                field: field.into(),
                expected: format!(
                    "{ours} (the training configuration's; a task model takes its library's \
                     setting: train it with the same preset or set the field)"
                ),
                found: theirs,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The primitives of two synthetic demonstrations, trained on `threads` threads: each
    /// one's library entry, tensors and per-epoch losses (as text, so that NaN equals NaN).
    fn primitives(threads: usize) -> (Vec<PrimitiveOut>, Vec<String>) {
        let data = crate::synthetic::demonstrations_of_tasks(&["prim-a", "prim-b"], 1200);
        let config = TrainConfig {
            max_epochs_unvalidated: 2,
            batches_per_epoch: 3,
            primitives_per_demo: 3,
            ..TrainConfig::quick()
        };
        let roles = Roles {
            target: Vec::new(),
            primitive: vec![0, 1],
        };
        let decimation = decimation_of(&config, &data).expect("decimation");
        let prepared =
            prepare(&data, &roles, &prepare_config(&config, decimation)).expect("prepared");
        let mut ctx = Ctx {
            cfg: &config,
            data: &prepared,
            device: Device::flex().autodiff(),
            bar: ProgressBar::hidden(),
            curves: Vec::new(),
        };
        let out = train_primitives(&mut ctx, &mut Init::new(config.seed), &data, 0, threads)
            .expect("primitives train");
        let curves = ctx
            .curves
            .iter()
            .map(|c| {
                format!(
                    "{} {:?} {:?} {}",
                    c.name, c.train, c.validation, c.best_epoch
                )
            })
            .collect();
        (out, curves)
    }

    #[test]
    fn primitives_trained_at_once_on_several_threads_equal_those_trained_one_after_another() {
        let (serial, serial_curves) = primitives(1);
        assert_eq!(serial.len(), 6, "three primitives per demonstration");
        let (parallel, parallel_curves) = primitives(4);
        assert_eq!(serial_curves, parallel_curves);
        assert!(serial == parallel, "same entries and weights, bit for bit");
        // Not trivially equal: the networks' losses differ from one another.
        let losses = |c: &str| c.split_once(' ').map(|(_, l)| l.to_string());
        assert_ne!(losses(&serial_curves[0]), losses(&serial_curves[1]));
    }
}
