//! `hpm eval`: closed-loop trials of a model on the emulated rig, with a JSON report.

use anyhow::{Context, Result};
use host::state::ArmLayout;
use host::wiring::{load_robot, locate};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// `hpm eval`'s flags.
#[cfg(feature = "rig")]
#[derive(clap::Args, Debug)]
pub(crate) struct EvalArgs {
    /// Robot description file.
    #[arg(long, default_value = "robots/crane-x7.toml")]
    robot: PathBuf,
    /// Task file.
    #[arg(long)]
    task: PathBuf,
    /// Task variant: the name of one of the task file's `[[variants]]` (its execution
    /// objects; an unknown name is refused, listing the file's), or `none` for the
    /// demonstration objects.
    #[arg(long, default_value = "execution")]
    variant: String,
    /// Model folder (`hpm train --out`).
    #[arg(long)]
    model: PathBuf,
    /// Primitive library to run the model on instead of the one it was trained on (the
    /// sampling- and playback-based planners run on an edited one; the learning-based
    /// planner refuses any library but its own).
    #[arg(long)]
    primitives: Option<PathBuf>,
    /// Planner (`replay`: no model, the recorded leader replayed).
    #[arg(long, default_value = "sampling", value_parser = host::setup::planner_parser())]
    planner: learn::model::PlannerKind,
    /// Trials.
    #[arg(long, default_value_t = 20, value_parser = host::setup::count)]
    trials: usize,
    /// Seed of trial 0 (trial i uses seed + i).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Skip the 20 kHz FOC emulation (faster; the current loop is then not what runs).
    #[arg(long)]
    ideal_current_loop: bool,
    /// JSON report path (default: <model>/eval-<task>-<planner>.json).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also record every trial into this dataset folder (plot them with `hpm plot`).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Trials run at once, each on its own emulated rig (results identical to one at a
    /// time; not with --record).
    #[arg(long, default_value_t = 1, value_parser = host::setup::count)]
    jobs: usize,
    #[command(flatten)]
    sampling: crate::run_model::SamplingArgs,
    /// How the virtual leader moves between model updates: `step` (the prediction at
    /// once) or `ramp` (reached over the model period).
    #[arg(long, default_value = "step")]
    hold: host::command_ramp::Hold,
}

#[cfg(feature = "rig")]
impl EvalArgs {
    /// The job these flags ask for, and the report path (`--out`).
    pub(crate) fn into_job(self) -> Result<(EvalJob, Option<PathBuf>)> {
        let job = EvalJob {
            robot: self.robot,
            task: self.task,
            variant: (self.variant != "none").then_some(self.variant),
            model: self.model,
            primitives: self.primitives,
            planner: self.planner,
            trials: self.trials,
            seed: self.seed,
            ideal_current_loop: self.ideal_current_loop,
            record: self.record,
            sampling: self.sampling.config()?,
            hold: self.hold,
            bar: true,
            jobs: self.jobs,
        };
        Ok((job, self.out))
    }
}

/// What `hpm eval` runs.
#[cfg(feature = "rig")]
pub(crate) struct EvalJob {
    pub(crate) robot: PathBuf,
    pub(crate) task: PathBuf,
    pub(crate) variant: Option<String>,
    pub(crate) model: PathBuf,
    /// Primitive library overriding the model's own (`--primitives`).
    pub(crate) primitives: Option<PathBuf>,
    pub(crate) planner: learn::model::PlannerKind,
    pub(crate) trials: usize,
    pub(crate) seed: u64,
    pub(crate) ideal_current_loop: bool,
    pub(crate) record: Option<PathBuf>,
    pub(crate) sampling: learn::planner::SamplingConfig,
    pub(crate) hold: host::command_ramp::Hold,
    /// Show a progress bar (off while several evaluations share the terminal).
    pub(crate) bar: bool,
    /// Trials run at once.
    pub(crate) jobs: usize,
}

#[cfg(feature = "rig")]
/// `hpm eval`: trials with a progress bar; writes the JSON report and returns it with the
/// first trial's proportions.
pub(crate) async fn eval(
    job: &EvalJob,
    out: Option<PathBuf>,
) -> Result<(host::eval::EvalReport, host::eval::ProportionTrace)> {
    let robot = load_robot(&job.robot)?;
    let task_path = locate(&job.task);
    let task = hil_mock::task::Task::load(&task_path)
        .with_context(|| format!("reading task file {}", task_path.display()))?;
    let planner = job.planner;
    let model = learn::model::Model::load(
        &job.model,
        &learn::model::Expectation {
            robot: Some(robot.name.clone()),
            joints: Some(ArmLayout::of(&robot).joints()),
            library: job.primitives.clone(),
        },
    )
    .with_context(|| format!("loading model {}", job.model.display()))?;
    if let Some(lib) = model.library() {
        tracing::info!("{lib}");
    }
    let config = host::eval::EvalConfig {
        robot,
        task,
        variant: job.variant.clone(),
        planner,
        sampling: job.sampling.clone(),
        hold: job.hold,
        trials: job.trials,
        seed: job.seed,
        ideal_current_loop: job.ideal_current_loop,
        record: job.record.clone(),
        jobs: job.jobs,
    };
    let bar = if job.bar {
        ProgressBar::new(job.trials as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} trials  {msg}  {elapsed_precise}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("{} / {}", config.task.name, planner.name()));
    let mut wins = 0;
    let (report, trace) = host::eval::evaluate(&config, &model, |r| {
        wins += usize::from(r.success);
        bar.set_message(format!(
            "{} / {}: {wins} successes; last {}",
            config.task.name,
            planner.name(),
            r.outcome
        ));
        bar.inc(1);
    })
    .await
    .with_context(|| {
        format!(
            "evaluating {} on {}",
            job.model.display(),
            task_path.display()
        )
    })?;
    bar.finish_and_clear();
    let out = out.unwrap_or_else(|| {
        job.model
            .join(format!("eval-{}-{}.json", report.task, report.planner))
    });
    let json = serde_json::to_vec_pretty(&report).context("eval report as JSON")?;
    learn::model::store::write_atomic(&out, &json)
        .with_context(|| format!("writing eval report {}", out.display()))?;
    println!(
        "{} / {} ({}): {}/{} successes ({:.0} %, Wilson 95 % {:.0}–{:.0} %); report {}",
        report.task,
        report.planner,
        report.variant.as_deref().unwrap_or("demonstration objects"),
        report.successes,
        report.trials,
        100.0 * report.rate,
        100.0 * report.wilson95.0,
        100.0 * report.wilson95.1,
        out.display()
    );
    Ok((report, trace))
}
