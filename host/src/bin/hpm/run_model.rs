//! `hpm run`: a trained model drives the follower arm. Every model period the planner
//! predicts the leader state `L̂(k+1)` from the follower's state; every servo tick the
//! follower's bilateral law tracks that virtual leader ([`host::execute::Executor`]). A late
//! or failed update never reaches a board: the last good command is held and counted.
//!
//! On real or pty boards, and on the in-process rig with `--realtime`, the planner runs on
//! its own thread ([`host::planner_thread::PlannerThread`]); on the lockstep rig (the
//! default) it runs in the host cycle, so a run is reproducible from its seed.

use crate::teleop::{print_run_end, print_timing};
use anyhow::{Context, Result};
use clap::Args;
use host::bilateral::EngageOptions;
use host::command_ramp::Hold;
use host::coupling::Coupling;
use host::execute::Executor;
use host::planner_thread::PLANNER_THREAD;
use host::reference_limit::ReferenceLimit;
use host::state::ArmLayout;
use host::task::TaskInfo;
use host::wiring::RigArgs;
use host::wiring::{ctrl_c_flag, locate, Setup};
use learn::kernels::Precision;
use learn::model::{Expectation, Model, PlannerKind};
use learn::planner::SamplingConfig;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tracing::info;

/// Options of `hpm run`.
#[derive(Args)]
pub struct RunArgs {
    #[command(flatten)]
    rig: RigArgs,
    /// Model folder (`hpm train --out`).
    #[arg(long)]
    model: PathBuf,
    /// Primitive library to run the model on instead of the one it was trained on (see
    /// `hpm eval --primitives`).
    #[arg(long)]
    primitives: Option<PathBuf>,
    /// Planner (`replay`: no model, the recorded leader replayed).
    #[arg(long, default_value = "sampling", value_parser = host::setup::planner_parser())]
    planner: PlannerKind,
    /// Task file (in-process rig: the scene and its success detector).
    #[arg(long, default_value = "tasks/validation-right-to-left.toml")]
    task: PathBuf,
    /// In-process rig: task variant, the name of one of the task file's `[[variants]]` (its
    /// execution objects; an unknown name is refused, listing the file's), or `none` for the
    /// demonstration objects.
    #[arg(long, default_value = "execution")]
    variant: String,
    /// Stop after this many seconds of execution (rig default: the task's duration;
    /// hardware default: until Ctrl-C).
    #[arg(long, value_parser = host::setup::positive_seconds)]
    duration: Option<f64>,
    #[command(flatten)]
    sampling: SamplingArgs,
    /// How the virtual leader moves between model updates: `step` (the prediction at once)
    /// or `ramp` (reached over the model period: no steps in the command).
    #[arg(long, default_value = "step")]
    hold: Hold,
}

/// Settings of the sampling and playback planners (`hpm run`, `hpm eval`).
#[derive(Args, Debug, Clone)]
pub struct SamplingArgs {
    /// TOML file overriding any field of the MC-MPC settings (`learn::planner::SamplingConfig`:
    /// noise_std, samples_per_primitive, top_m, temperature, alpha, beta, gamma, seed, …).
    #[arg(long)]
    pub sampling_config: Option<PathBuf>,
    /// Precision of the primitive bank's weights: f32 (default, equal to training), bf16,
    /// int8 (f32 compute) or int8-int16 (integer compute).
    #[arg(long)]
    pub primitive_precision: Option<Precision>,
    /// Precision of the L-to-F network's weights (same choices; default f32).
    #[arg(long)]
    pub l_to_f_precision: Option<Precision>,
}

impl SamplingArgs {
    /// The planners' settings: the defaults, then the file, then the precision flags.
    pub fn config(&self) -> Result<SamplingConfig> {
        let mut cfg = SamplingConfig::default();
        if let Some(file) = &self.sampling_config {
            cfg = crate::train::overlay_toml(cfg, file, "sampling config")?;
            cfg.validate()
                .with_context(|| format!("sampling config {}", file.display()))?;
        }
        if let Some(p) = self.primitive_precision {
            cfg.primitive_precision = p;
        }
        if let Some(p) = self.l_to_f_precision {
            cfg.l_to_f_precision = p;
        }
        Ok(cfg)
    }
}

/// Runs `hpm run`.
pub async fn run(args: RunArgs) -> Result<()> {
    let stop = ctrl_c_flag();
    let kind = args.planner;
    let variant = (args.variant != "none").then_some(args.variant.as_str());
    let setup = Setup::open_autonomous(&args.rig, &args.task, args.rig.seed, variant).await?;
    drive(setup, &args, kind, stop).await
}

async fn drive(
    setup: Setup,
    args: &RunArgs,
    kind: PlannerKind,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> Result<()> {
    let (robot, mut links, rig) = setup.split();
    let layout = ArmLayout::of(&robot);
    let model = match Model::load(
        &args.model,
        &Expectation {
            robot: Some(robot.name.clone()),
            joints: Some(layout.joints()),
            library: args.primitives.clone(),
        },
    ) {
        Ok(m) => m,
        Err(e) => {
            links.shutdown().await;
            return Err(e).with_context(|| format!("loading model {}", args.model.display()));
        }
    };
    if let Some(lib) = model.library() {
        tracing::info!("{lib}");
    }
    if let Err(e) = links.wait_ready(Duration::from_secs(5)).await {
        links.shutdown().await;
        return Err(e).context("connecting to the boards");
    }
    let mut sampling = args.sampling.config()?;
    // A core each for the servo cycle, the planner and the MC-MPC helper thread.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    sampling.helper_thread |= cores >= 3;
    let planner = match model.planner(kind, &sampling, None) {
        Ok(p) => p,
        Err(e) => {
            links.shutdown().await;
            return Err(e).with_context(|| format!("building the {} planner", kind.name()));
        }
    };
    let servo_hz = f64::from(robot.boards.servo_hz);
    let coupling = Coupling::for_robot(&robot);
    let limit = ReferenceLimit::for_robot(&robot)
        .with_demonstrated_speed(&model.manifest().demonstrated_speed);
    let decimation = model.manifest().decimation;
    let lockstep_rig = rig.present() && !args.rig.realtime;
    let mut exec = if lockstep_rig {
        Executor::new(links, coupling, limit, planner, decimation)
    } else {
        Executor::threaded(links, coupling, limit, planner, decimation)
            .context("starting the planner thread")?
    };
    exec.set_hold(args.hold);
    if !lockstep_rig {
        pin_threads();
    }
    let limit = args.duration.or_else(|| {
        rig.present()
            .then(|| TaskInfo::load(locate(&args.task)).ok().map(|t| t.duration))
            .flatten()
    });
    info!(
        "{} planner, model period {:.1} ms, {}; engaging",
        exec.planner_name(),
        1e3 * model.manifest().model_period_s(),
        if lockstep_rig {
            "in the host cycle (lockstep rig)"
        } else {
            "on its own thread"
        }
    );
    if let Err(e) = exec.engage(EngageOptions::default()).await {
        exec.links.shutdown().await;
        return Err(e).context("safe start");
    }
    exec.links.reset_timing();
    let start = Instant::now();
    let mut ticks = 0u64;
    let result = loop {
        if stop.load(Ordering::SeqCst) {
            break Ok(());
        }
        if limit.is_some_and(|l| ticks as f64 / servo_hz >= l) {
            break Ok(());
        }
        if let Err(e) = exec.cycle(true).await {
            break Err(e);
        }
        ticks += 1;
    };
    if result.is_ok() {
        host::terminal::hold_until_released(&mut exec.links, &mut exec.coupling).await;
    }
    let stopped = exec.disengage(Duration::from_secs(1)).await;
    print_timing(&exec.links);
    let t = exec.timing();
    let th = exec.thread_counters();
    println!(
        "planner {}: {} updates, mean {:.3} ms, max {:.3} ms, {} failed (command held), {} ticks slowed to the speed limit; thread: {} used, {} late (dropped), {} busy",
        exec.planner_name(),
        t.updates,
        if t.updates > 0 { 1e3 * t.total_s / t.updates as f64 } else { 0.0 },
        1e3 * t.max_s,
        t.errors,
        t.slowed_ticks,
        th.used,
        th.late,
        th.busy
    );
    print_run_end(
        "run",
        "follower",
        ticks,
        1.0 / servo_hz,
        start,
        stopped,
        &rig,
    );
    exec.links.shutdown().await;
    result.context("execution stopped")?;
    Ok(())
}

/// Pins the planner, its MC-MPC helper and the servo cycle to cores of their own
/// ([`host::cores`]) where the machine has at least three; says what it did.
fn pin_threads() {
    let layout =
        host::cores::allowed_cores().map(|cores| host::cores::CoreLayout::for_cores(&cores));
    // A new thread takes its name once it runs: pinning by name waits (up to 0.1 s) until
    // the planner thread has.
    let pin = |layout: &host::cores::CoreLayout| {
        let mut tries = 0;
        loop {
            let pinned = layout.pin_process()?;
            tries += 1;
            if tries == 50 || pinned.iter().any(|(name, _)| name == PLANNER_THREAD) {
                return Ok::<_, std::io::Error>(pinned);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    match layout {
        Ok(Some(layout)) => match pin(&layout) {
            Ok(_) => info!(
                "threads pinned: planner on core {}, MC-MPC helper on core {}, servo cycle on \
                 cores {:?}",
                layout.planner, layout.helper, layout.servo
            ),
            Err(e) => tracing::warn!("threads not pinned to cores: {e}"),
        },
        Ok(None) => info!("fewer than 3 cores: the planner shares cores with the servo cycle"),
        Err(e) => tracing::warn!("threads not pinned to cores: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(file: &str, precision: Option<Precision>) -> (tempfile::TempDir, SamplingArgs) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sampling.toml");
        std::fs::write(&path, file).unwrap();
        let args = SamplingArgs {
            sampling_config: Some(path),
            primitive_precision: precision,
            l_to_f_precision: None,
        };
        (dir, args)
    }

    #[test]
    fn a_sampling_file_overrides_fields_and_the_flags_override_the_file() {
        let (_dir, a) = args(
            "beta = 0.5\nprimitive_precision = \"bf16\"\n",
            Some(Precision::Int8),
        );
        let cfg = a.config().unwrap();
        assert_eq!(cfg.beta, 0.5);
        assert_eq!(cfg.primitive_precision, Precision::Int8, "the flag wins");
        assert_eq!(cfg.gamma, SamplingConfig::default().gamma, "untouched");
    }

    #[test]
    fn a_bad_sampling_file_is_refused_naming_file_and_field() {
        for (text, names) in [
            ("bta = 0.5\n", "unknown field `bta`"),
            ("beta = \"high\"\n", "in `beta`"),
            ("top_m = 0\n", "top_m"),
        ] {
            let (_dir, a) = args(text, None);
            let e = format!("{:#}", a.config().unwrap_err());
            assert!(
                e.contains("sampling.toml") && e.contains(names),
                "{text}: {e}"
            );
        }
    }
}
