//! `hpm train`: a training configuration from preset, TOML file and flags, and training
//! on a blocking thread with the held-out report.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use tracing::warn;

/// The flags every training command shares.
#[derive(clap::Args, Debug)]
pub(crate) struct TrainingArgs {
    /// Sizes and hyperparameters: `quick` (small, minutes) or `paper` (the paper's sizes).
    #[arg(long, default_value = "quick", value_parser = host::setup::preset_parser())]
    preset: String,
    /// TOML file overriding any field of the preset (see `learn::train::TrainConfig`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Train only on episodes with one of these outcomes, comma-separated ("" = all).
    #[arg(long, default_value = "success")]
    outcomes: String,
}

impl TrainingArgs {
    /// The configuration these flags and `target_task` / `primitive_tasks` ask for.
    pub(crate) fn config(
        &self,
        target_task: Option<String>,
        primitive_tasks: Option<&str>,
    ) -> Result<learn::train::TrainConfig> {
        train_config(
            &self.preset,
            self.config.as_deref(),
            target_task,
            primitive_tasks,
            &self.outcomes,
        )
    }
}

/// A training configuration: the preset, then the TOML file's fields, then the flags.
pub(crate) fn train_config(
    preset: &str,
    file: Option<&Path>,
    target_task: Option<String>,
    primitive_tasks: Option<&str>,
    outcomes: &str,
) -> Result<learn::train::TrainConfig> {
    let mut cfg = learn::train::TrainConfig::preset(preset).context("--preset")?;
    if let Some(file) = file {
        cfg = overlay_toml(cfg, file, "training config")?;
    }
    if let Some(t) = target_task {
        cfg.target_task = t;
    }
    if let Some(p) = primitive_tasks {
        cfg.primitive_tasks = p
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(String::from)
            .collect();
    }
    cfg.outcomes = outcomes
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    cfg.validate().context("training config")?;
    Ok(cfg)
}

/// `base` with every field set in the TOML file `file` replaced; an unknown field or a value
/// of the wrong type is an error naming the file and field (`what`: "training config", …).
pub(crate) fn overlay_toml<T>(base: T, file: &Path, what: &str) -> Result<T>
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("reading {what} {}", file.display()))?;
    let over: toml::Table =
        toml::from_str(&text).with_context(|| format!("{what} {}", file.display()))?;
    let mut table = toml::Table::try_from(&base).with_context(|| format!("{what} as TOML"))?;
    for (k, v) in over {
        if !table.contains_key(&k) {
            bail!(
                "{what} {}: unknown field `{k}` (fields: {})",
                file.display(),
                table.keys().cloned().collect::<Vec<_>>().join(", ")
            );
        }
        table.insert(k, v);
    }
    table
        .try_into()
        .with_context(|| format!("{what} {}", file.display()))
}

/// `hpm train`: trains on a blocking thread (burn), with or without progress bars; on the
/// primitive library `library` if given (only the task's networks are trained), else with a
/// library of its own in `<out>/primitives`.
pub(crate) async fn train(
    cfg: learn::train::TrainConfig,
    dataset: PathBuf,
    library: Option<PathBuf>,
    out: PathBuf,
    progress: learn::train::Progress,
) -> Result<learn::train::TrainReport> {
    println!(
        "training preset {:?} on {} (target task {:?}{}) into {}",
        cfg.preset,
        dataset.display(),
        cfg.target_task,
        library
            .as_ref()
            .map(|l| format!(", primitives from {}", l.display()))
            .unwrap_or_default(),
        out.display()
    );
    let (d, o) = (dataset.clone(), out.clone());
    let report = tokio::task::spawn_blocking(move || match library {
        Some(lib) => learn::train::train_on_library(&cfg, &d, &lib, &o, progress),
        None => learn::train::train(&cfg, &d, &o, progress),
    })
    .await
    .context("training thread")?
    .with_context(|| format!("training on {} into {}", dataset.display(), out.display()))?;
    println!(
        "model {}: {} primitives, decimation {}, {} networks in {:.1} s{}",
        report.model_dir.display(),
        report.primitives,
        report.decimation,
        report.networks.len(),
        report.seconds,
        report
            .loss_plot
            .as_ref()
            .map(|p| format!("; loss curves {}", p.display()))
            .unwrap_or_default()
    );
    println!("training time: {}", time_by_network(&report.networks));
    if report.upper_scores.len() > 1 {
        let scores: Vec<String> = report
            .upper_scores
            .iter()
            .map(|s| format!("{s:.4}"))
            .collect();
        println!(
            "upper LSTM runs scored {} (lower is better): kept run {}",
            scores.join(", "),
            report.upper_kept_run + 1
        );
    }
    print!("{}", learn::train::held_out::table(&report.held_out));
    for r in report.held_out.iter().filter(|r| !r.beats_persistence()) {
        warn!(
            "{} does not beat persistence on the joint angles of the held-out episodes \
             (θ MSE {:.2}× that of \"no change\"): it is not trained",
            r.network,
            r.theta_ratio()
        );
    }
    if report.held_out.is_empty() {
        warn!("no held-out episodes (every task has one episode): networks are not validated");
    }
    for w in &report.warnings {
        warn!("{w}");
    }
    Ok(report)
}

/// Seconds each network took to train, the primitives summed: `upper 120 s, primitives (50)
/// 300 s, …`.
pub(crate) fn time_by_network(networks: &[learn::train::NetworkSummary]) -> String {
    let prims: Vec<&learn::train::NetworkSummary> = networks
        .iter()
        .filter(|n| n.name.starts_with(learn::model::names::PRIMITIVE_PREFIX))
        .collect();
    let mut parts: Vec<String> = networks
        .iter()
        .filter(|n| !n.name.starts_with(learn::model::names::PRIMITIVE_PREFIX))
        .map(|n| format!("{} {:.0} s", n.name, n.seconds))
        .collect();
    if !prims.is_empty() {
        let total: f64 = prims.iter().map(|n| n.seconds).sum();
        parts.push(format!("primitives ({}) {total:.0} s", prims.len()));
    }
    parts.join(", ")
}
