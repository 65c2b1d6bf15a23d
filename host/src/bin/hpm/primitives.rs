//! `hpm primitives`: train a primitive library once, list it, add the primitives of new
//! demonstrations, remove primitives — without retraining the task models built on it.

use crate::train::time_by_network;
use anyhow::{Context, Result};
use clap::Subcommand;
use learn::model::{Expectation, Library};
use learn::train::{held_out, Progress};
use std::path::{Path, PathBuf};

/// `hpm primitives …`.
#[derive(Subcommand, Debug)]
pub(crate) enum PrimitivesCmd {
    /// Train a library: one lower MLP per primitive segment of the primitive tasks'
    /// demonstrations and the L-to-F network (which learns from every episode of the
    /// dataset, as does the normaliser). Task models built on it take its horizon, model
    /// period and lower-layer settings: train them with the same preset.
    Train {
        /// Dataset folder (LeRobotDataset v3, as `hpm record` writes it).
        #[arg(long, default_value = "datasets/demos")]
        dataset: PathBuf,
        /// Primitive tasks, comma-separated (default: every task of the dataset).
        #[arg(long)]
        tasks: Option<String>,
        /// Library folder to write.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        training: crate::train::TrainingArgs,
    },
    /// Print a library's primitives: id, task, episode, ticks, held-out error.
    List {
        /// Library folder.
        library: PathBuf,
    },
    /// Cut a task's demonstrations into new primitives, train them alone with the library's
    /// settings and normaliser, and add them (the library is rewritten whole or not at all).
    Add {
        /// Library folder.
        library: PathBuf,
        /// Dataset folder holding the new demonstrations.
        #[arg(long)]
        dataset: PathBuf,
        /// Task whose demonstrations become primitives.
        #[arg(long)]
        task: String,
        /// Use only episodes with one of these outcomes, comma-separated ("" = all).
        #[arg(long, default_value = "success")]
        outcomes: String,
    },
    /// Remove primitives by id (`hpm primitives list` shows them), e.g. `3,7,12`.
    Remove {
        /// Library folder.
        library: PathBuf,
        /// Ids, comma-separated.
        #[arg(value_delimiter = ',', required = true)]
        ids: Vec<usize>,
    },
}

/// Runs one `hpm primitives` command.
pub(crate) async fn run(cmd: PrimitivesCmd) -> Result<()> {
    match cmd {
        PrimitivesCmd::Train {
            dataset,
            tasks,
            out,
            training,
        } => {
            let cfg = training.config(None, tasks.as_deref())?;
            let report = train_library(cfg, dataset, out, Progress::Bars).await?;
            print_report(&report);
            Ok(())
        }
        PrimitivesCmd::List { library } => {
            let lib = load(&library)?;
            print!("{}", table(&lib));
            Ok(())
        }
        PrimitivesCmd::Add {
            library,
            dataset,
            task,
            outcomes,
        } => {
            let outcomes: Vec<String> = outcomes
                .split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect();
            let (l, d) = (library.clone(), dataset.clone());
            let report = tokio::task::spawn_blocking(move || {
                let data = learn::train::load_demonstrations(&d, &outcomes)?;
                learn::train::library::add_primitives(&l, &data, &task, Progress::Bars)
            })
            .await
            .context("training thread")?
            .with_context(|| {
                format!(
                    "adding primitives from {} to {} (the library is unchanged)",
                    dataset.display(),
                    library.display()
                )
            })?;
            print_report(&report);
            Ok(())
        }
        PrimitivesCmd::Remove { library, ids } => {
            let mut lib = load(&library)?;
            lib.remove(&ids)
                .with_context(|| format!("removing primitives from {}", library.display()))?;
            lib.save(&library)?;
            println!(
                "removed {} primitive(s) from {}: {} left, hash {}",
                ids.len(),
                library.display(),
                lib.manifest().primitives.len(),
                lib.hash()
            );
            Ok(())
        }
    }
}

/// Trains a library on a blocking thread from the dataset's `cfg.primitive_tasks` (all
/// tasks when empty).
pub(crate) async fn train_library(
    cfg: learn::train::TrainConfig,
    dataset: PathBuf,
    out: PathBuf,
    progress: Progress,
) -> Result<learn::train::library::LibraryReport> {
    let (d, o) = (dataset.clone(), out.clone());
    let trained = tokio::task::spawn_blocking(move || {
        let data = learn::train::load_demonstrations(&d, &cfg.outcomes)?;
        let primitive = learn::roles::assign(&data, "", &cfg.primitive_tasks)?.primitive;
        learn::train::library::train_library(&cfg, &data, &primitive, &o, progress)
    })
    .await
    .context("training thread")?
    .with_context(|| {
        format!(
            "training a primitive library on {} into {}",
            dataset.display(),
            out.display()
        )
    })?;
    Ok(trained.report)
}

fn load(dir: &Path) -> Result<Library> {
    Library::load(dir, &Expectation::default())
        .with_context(|| format!("loading primitive library {}", dir.display()))
}

fn print_report(r: &learn::train::library::LibraryReport) {
    println!(
        "library {}: {} primitives (trained now: {}), hash {}, {:.1} s",
        r.dir.display(),
        r.primitives,
        learn::model::library::id_list(&r.trained_ids),
        r.hash,
        r.seconds
    );
    println!("training time: {}", time_by_network(&r.networks));
    if let Some(z) = r.largest_z {
        println!("largest |z| of the new data under the library's normaliser: {z:.2}");
    }
    print!("{}", held_out::table(&r.held_out));
    for w in &r.warnings {
        tracing::warn!("{w}");
    }
}

/// The `hpm primitives list` table.
pub(crate) fn table(lib: &Library) -> String {
    let m = lib.manifest();
    let rate = m.servo_rate_hz;
    let mut out = format!(
        "library {}: robot {}, {} primitives, {} joints, horizon {} × {} ticks, hash {}\n\
         id    task                                     episode  ticks            s      held-out θ model / none\n",
        lib.dir().display(),
        m.robot,
        m.primitives.len(),
        m.joints,
        m.horizon,
        m.decimation,
        lib.hash()
    );
    for p in &m.primitives {
        let err = p.held_out.as_ref().map_or_else(
            || "— (no held-out episode)".to_string(),
            |h| {
                let [(t, none), _, _] = h.by_kind();
                format!("{t:.4} / {none:.4}")
            },
        );
        out.push_str(&format!(
            "{:<5} {:<40} {:>7}  {:>6}–{:<6}  {:>5.2}  {err}\n",
            p.id,
            p.task,
            p.episode,
            p.start,
            p.end,
            (p.end - p.start) as f64 / rate
        ));
    }
    out
}
