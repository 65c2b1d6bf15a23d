//! Closed-loop evaluation of a trained model on the emulated rig: trials of a task (with its
//! execution objects) in lockstep, each judged by the rig's success detector; a JSON report
//! with the success rate and its Wilson 95 % interval.

use crate::bilateral::EngageOptions;
use crate::command_ramp::Hold;
use crate::coupling::Coupling;
use crate::execute::Executor;
use crate::reference_limit::ReferenceLimit;
use crate::rig::{rig_links, Clock, InProcessRig, RigOptions};
use crate::state::ArmLayout;
use dataset::{DatasetWriter, Tick};
use hil_mock::success::{Failure, Outcome};
use hil_mock::task::Task;
use learn::model::{Model, PlannerKind};
use learn::planner::SamplingConfig;
use protocol::JointCommand;
use robot::Robot;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// The robot.
    pub robot: Robot,
    /// The task as loaded from its file (before the variant).
    pub task: Task,
    /// Task variant with the execution objects (`None`: the demonstration objects).
    pub variant: Option<String>,
    /// Which planner runs the model.
    pub planner: PlannerKind,
    /// Sampling / playback planner settings (its seed is offset per trial).
    pub sampling: SamplingConfig,
    /// How the virtual leader moves between model updates.
    pub hold: Hold,
    /// Trials.
    pub trials: usize,
    /// Seed of trial 0; trial `i` uses `seed + i` for the rig and the planner noise.
    pub seed: u64,
    /// Rig with the ideal current loop (torque = iq·kt·gear) instead of the 20 kHz FOC.
    pub ideal_current_loop: bool,
    /// Record every trial (virtual leader, follower, commands) into this dataset folder.
    pub record: Option<PathBuf>,
    /// Trials run at once (each on its own rig; the same results as one at a time, which is
    /// what recording needs: with `record`, more than 1 is refused).
    pub jobs: usize,
}

/// One trial's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialResult {
    /// Trial index.
    pub index: usize,
    /// Seed of the rig and planner noise.
    pub seed: u64,
    /// Whether every object rests in its zone.
    pub success: bool,
    /// `success`, or the failure mode: `missed_grasp`, `dropped`, `wrong_place`,
    /// `stopped_after_first_object`, `not_finished`, `fault`, `timeout`, `error`.
    pub outcome: String,
    /// Details of the failure (object, heights, host error text).
    pub detail: String,
    /// Largest distance of an object's centre from its zone centre at the end, m.
    pub placement_error_m: f64,
    /// Where each object with a zone ended, its centre less the zone's centre (x, y), m.
    pub zone_offsets: Vec<ZoneOffset>,
    /// How closely each follower arm joint followed its commanded angle (the virtual
    /// leader's), in the state's joint order; the gripper, which stops on what it squeezes,
    /// is left out.
    pub tracking: Vec<JointTracking>,
    /// Seconds of autonomous execution (after the safe start).
    pub duration_s: f64,
    /// Largest |τ| (reaction-torque estimate) over the follower's joints, N·m.
    pub peak_torque_nm: f32,
    /// Largest |τ| of the gripper joint, N·m.
    pub peak_gripper_torque_nm: f32,
    /// Mean planner update time, µs (wall).
    pub plan_mean_us: f64,
    /// Longest planner update, µs (wall).
    pub plan_max_us: f64,
    /// Planner updates that failed (command held).
    pub plan_errors: u64,
    /// Servo ticks in which the virtual leader was slowed to its speed limit.
    pub slowed_ticks: u64,
}

impl TrialResult {
    /// Trial `index` with `seed` before it runs: no outcome yet, a NaN placement error and
    /// every counter at zero.
    pub fn pending(index: usize, seed: u64) -> TrialResult {
        TrialResult {
            index,
            seed,
            success: false,
            outcome: String::new(),
            detail: String::new(),
            placement_error_m: f64::NAN,
            zone_offsets: Vec::new(),
            tracking: Vec::new(),
            duration_s: 0.0,
            peak_torque_nm: 0.0,
            peak_gripper_torque_nm: 0.0,
            plan_mean_us: 0.0,
            plan_max_us: 0.0,
            plan_errors: 0,
            slowed_ticks: 0,
        }
    }
}

/// Where one object ended, relative to its target zone.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ZoneOffset {
    /// Object name (task file).
    pub object: String,
    /// Object centre less zone centre along the follower base's x (forward), m.
    pub dx_m: f64,
    /// Object centre less zone centre along the follower base's y (left), m.
    pub dy_m: f64,
}

/// How closely one follower joint followed its commanded angle over a trial (every servo
/// tick of the autonomous execution).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointTracking {
    /// Joint name (robot file).
    pub joint: String,
    /// RMS of the follower's angle less its commanded angle, rad.
    pub rms_rad: f64,
    /// Largest |follower angle − commanded angle|, rad.
    pub max_rad: f64,
}

/// Accumulates [`JointTracking`] tick by tick.
#[derive(Debug, Clone)]
struct TrackingAcc {
    sum_sq: Vec<f64>,
    max: Vec<f64>,
    ticks: usize,
}

impl TrackingAcc {
    fn new(joints: usize) -> TrackingAcc {
        TrackingAcc {
            sum_sq: vec![0.0; joints],
            max: vec![0.0; joints],
            ticks: 0,
        }
    }

    /// One tick: the follower's angles and their commanded angles, rad.
    fn add(&mut self, theta: &[f32], command: &[JointCommand]) {
        for (k, (t, c)) in theta.iter().zip(command).enumerate() {
            let e = f64::from(t - c.position);
            self.sum_sq[k] += e * e;
            self.max[k] = self.max[k].max(e.abs());
        }
        self.ticks += 1;
    }

    /// Per joint but `skip`, named by `names` (none before the first tick).
    fn finish(&self, names: &[String], skip: Option<usize>) -> Vec<JointTracking> {
        if self.ticks == 0 {
            return Vec::new();
        }
        names
            .iter()
            .zip(self.sum_sq.iter().zip(&self.max))
            .enumerate()
            .filter(|(k, _)| Some(*k) != skip)
            .map(|(_, (joint, (sq, max)))| JointTracking {
                joint: joint.clone(),
                rms_rad: (sq / self.ticks as f64).sqrt(),
                max_rad: *max,
            })
            .collect()
    }
}

/// Proportions over one trial, for plots: (time s, one weight per primitive) per update.
pub type ProportionTrace = Vec<(f64, Vec<f32>)>;

/// What [`evaluate`] measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Task name.
    pub task: String,
    /// Variant evaluated.
    pub variant: Option<String>,
    /// Planner name.
    pub planner: String,
    /// Model directory.
    pub model: String,
    /// Seed of trial 0.
    pub seed: u64,
    /// The rig's settings.
    pub rig: String,
    /// The sampling and playback planners' settings (noise, samples, weighting, precisions).
    pub sampling: SamplingConfig,
    /// How the virtual leader moved between model updates.
    pub hold: Hold,
    /// Successful trials.
    pub successes: usize,
    /// Trials run.
    pub trials: usize,
    /// Success rate.
    pub rate: f64,
    /// Wilson 95 % interval of the success rate.
    pub wilson95: (f64, f64),
    /// Every trial.
    pub results: Vec<TrialResult>,
    /// Wall time, s.
    pub wall_s: f64,
}

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The task variant is unknown.
    #[error("task {task}: {source}")]
    Task {
        /// Task name.
        task: String,
        /// What was wrong.
        source: hil_mock::task::TaskError,
    },
    /// The rig did not start.
    #[error("starting the rig: {0}")]
    Rig(#[from] hil_mock::rig::RigError),
    /// The links could not be set up.
    #[error("links: {0}")]
    Setup(#[from] crate::setup::SetupError),
    /// The boards never became ready.
    #[error("boards: {0}")]
    Host(#[from] crate::error::HostError),
    /// The model could not build the planner.
    #[error("model {model}: {source}")]
    Model {
        /// Model directory.
        model: String,
        /// What was wrong.
        source: learn::LearnError,
    },
    /// Trials in parallel cannot be recorded into one dataset.
    #[error("--jobs {jobs} cannot record trials (--record {dir}): record with --jobs 1")]
    JobsWithRecord {
        /// Trials asked to run at once.
        jobs: usize,
        /// Dataset folder.
        dir: String,
    },
    /// Recording a trial failed.
    #[error("recording trials into {dir}: {source}")]
    Record {
        /// Dataset folder.
        dir: String,
        /// What was wrong.
        source: dataset::DatasetError,
    },
}

/// The planner's command-line name.
pub fn planner_name(kind: PlannerKind) -> &'static str {
    kind.name()
}

/// Wilson score interval of `k` successes in `n` trials at z = 1.96 (95 %).
pub fn wilson95(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n, z) = (k as f64, n as f64, 1.959_963_984_540_054_f64);
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

fn failure_label(f: &Failure) -> (&'static str, String) {
    match f {
        Failure::MissedGrasp { object } => ("missed_grasp", object.clone()),
        Failure::Dropped { object, height } => {
            ("dropped", format!("{object} let go {height:.3} m up"))
        }
        Failure::WrongPlace { object, distance } => (
            "wrong_place",
            format!("{object} {distance:.3} m from its zone"),
        ),
        Failure::StoppedAfterFirstObject { object } => {
            ("stopped_after_first_object", object.clone())
        }
        Failure::NotFinished { object } => ("not_finished", object.clone()),
    }
}

/// Runs `config.trials` closed-loop trials of `model` and reports them; `on_trial` sees each
/// result as it comes (progress) and the first trial's proportions are returned for plots.
pub async fn evaluate(
    config: &EvalConfig,
    model: &Model,
    mut on_trial: impl FnMut(&TrialResult),
) -> Result<(EvalReport, ProportionTrace), EvalError> {
    let started = Instant::now();
    let task = match &config.variant {
        Some(v) => config
            .task
            .with_variant(v)
            .map_err(|source| EvalError::Task {
                task: config.task.name.clone(),
                source,
            })?,
        None => config.task.clone(),
    };
    let record_err = |dir: &Path| {
        let dir = dir.display().to_string();
        move |source| EvalError::Record { dir, source }
    };
    let mut writer = match &config.record {
        Some(dir) => {
            let layout = ArmLayout::of(&config.robot);
            let spec = crate::record::spec_for(&config.robot, &layout.names);
            Some(DatasetWriter::create_or_open(dir, &spec).map_err(record_err(dir))?)
        }
        None => None,
    };
    let jobs = config.jobs.max(1);
    if let (true, Some(dir)) = (jobs > 1, &config.record) {
        return Err(EvalError::JobsWithRecord {
            jobs,
            dir: dir.display().to_string(),
        });
    }
    let mut results = Vec::with_capacity(config.trials);
    let mut trace = ProportionTrace::new();
    // As reports have always said it: the last trial's rig.
    let rig_text = match config.trials {
        0 => String::new(),
        n => rig_options(config, config.seed.wrapping_add(n as u64 - 1)).describe(),
    };
    if jobs == 1 {
        for index in 0..config.trials {
            let (result, t) = seeded_trial(config, &task, model, index, writer.as_mut()).await?;
            if index == 0 {
                trace = t;
            }
            on_trial(&result);
            results.push(result);
        }
    } else {
        // In order, `jobs` at a time: trial i + jobs starts when trial i has ended.
        use futures_util::stream::StreamExt;
        let mut runs = futures_util::stream::iter(0..config.trials)
            .map(|i| seeded_trial(config, &task, model, i, None))
            .buffered(jobs);
        while let Some(run) = runs.next().await {
            let (result, t) = run?;
            if result.index == 0 {
                trace = t;
            }
            on_trial(&result);
            results.push(result);
        }
    }
    let successes = results.iter().filter(|r| r.success).count();
    let n = results.len();
    Ok((
        EvalReport {
            task: config.task.name.clone(),
            variant: config.variant.clone(),
            planner: planner_name(config.planner).to_string(),
            model: model.dir().display().to_string(),
            seed: config.seed,
            rig: rig_text,
            sampling: config.sampling.clone(),
            hold: config.hold,
            successes,
            trials: n,
            rate: if n > 0 {
                successes as f64 / n as f64
            } else {
                0.0
            },
            wilson95: wilson95(successes, n),
            results,
            wall_s: started.elapsed().as_secs_f64(),
        },
        trace,
    ))
}

/// Trial `index` on its own rig and planner, seeded by its index; the first one also returns
/// its proportions over time.
async fn seeded_trial(
    config: &EvalConfig,
    task: &Task,
    model: &Model,
    index: usize,
    writer: Option<&mut DatasetWriter>,
) -> Result<(TrialResult, ProportionTrace), EvalError> {
    let options = rig_options(config, config.seed.wrapping_add(index as u64));
    let mut sampling = config.sampling.clone();
    sampling.seed = sampling.seed.wrapping_add(options.seed);
    let planner = model
        .planner(config.planner, &sampling, None)
        .map_err(|source| EvalError::Model {
            model: model.dir().display().to_string(),
            source,
        })?;
    let mut trace = ProportionTrace::new();
    let keep_trace = index == 0;
    let result = trial(
        config,
        task,
        model,
        planner,
        options,
        index,
        writer,
        keep_trace.then_some(&mut trace),
    )
    .await?;
    Ok((result, trace))
}

/// The rig of trial seed `seed`.
fn rig_options(config: &EvalConfig, seed: u64) -> RigOptions {
    RigOptions {
        seed,
        clock: Clock::Lockstep,
        ideal_current_loop: config.ideal_current_loop,
        operator: false,
        ..RigOptions::default()
    }
}

#[allow(clippy::too_many_arguments)]
async fn trial(
    config: &EvalConfig,
    task: &Task,
    model: &Model,
    planner: Box<dyn learn::planner::Planner>,
    options: RigOptions,
    index: usize,
    writer: Option<&mut DatasetWriter>,
    mut trace: Option<&mut ProportionTrace>,
) -> Result<TrialResult, EvalError> {
    let robot = &config.robot;
    let mut rig = InProcessRig::spawn_task(robot.clone(), task.clone(), options.clone())?;
    let mut links = rig_links(robot, &mut rig, None)?;
    links.wait_ready(Duration::from_secs(5)).await?;
    let layout = ArmLayout::of(robot);
    let gripper = robot
        .gripper
        .as_ref()
        .and_then(|g| layout.names.iter().position(|n| n == &g.joint));
    // One executor cycle per telemetry frame: the recording's frame rate.
    let frame_hz = f64::from(crate::record::frame_rate(robot));
    let coupling = Coupling::for_robot(robot);
    let limit = ReferenceLimit::for_robot(robot)
        .with_demonstrated_speed(&model.manifest().demonstrated_speed);
    let decimation = model.manifest().decimation;
    let mut exec = Executor::new(links, coupling, limit, planner, decimation);
    exec.set_hold(config.hold);
    // A fault leaves the rig held at its tick until we stop the boards: judge the scene first.
    exec.defer_stop_on_fault();
    let mut result = TrialResult::pending(index, options.seed);
    let ticks = (task.duration * frame_hz).round() as usize;
    let mut episode = writer.map(|w| w.begin_episode(&task.name));
    let (mut f, mut l, mut c) = (Vec::new(), Vec::new(), Vec::new());
    let mut done = 0usize;
    let mut tracking = TrackingAcc::new(layout.names.len());
    let run: Result<(), crate::error::HostError> = async {
        exec.engage(EngageOptions::default()).await?;
        while done < ticks {
            exec.cycle(true).await?;
            let follower = &exec.links.follower;
            tracking.add(&follower.theta, &exec.coupling.follower_cmd);
            for (k, t) in follower.tau.iter().enumerate() {
                result.peak_torque_nm = result.peak_torque_nm.max(t.abs());
                if Some(k) == gripper {
                    result.peak_gripper_torque_nm = result.peak_gripper_torque_nm.max(t.abs());
                }
            }
            if let Some(tr) = trace.as_deref_mut() {
                if done.is_multiple_of(model.manifest().decimation.max(1)) {
                    tr.push((done as f64 / frame_hz, exec.proportions.clone()));
                }
            }
            if let Some(ep) = episode.as_mut() {
                follower.write_flat(&mut f);
                exec.leader.write_flat(&mut l);
                exec.coupling.write_follower_command(&mut c);
                let tick = Tick {
                    timestamp: done as f64 / frame_hz,
                    follower: &f,
                    leader: &l,
                    command: &c,
                };
                if let Err(e) = ep.push(&tick) {
                    tracing::warn!("trial {index} not recorded: {e}");
                }
            }
            done += 1;
        }
        Ok(())
    }
    .await;
    result.duration_s = done as f64 / frame_hz;
    result.tracking = tracking.finish(&layout.names, gripper);
    // Judge the scene before the follower lets go of it (and, after a fault, before the
    // rig runs on).
    let verdict = rig.handle.outcome();
    result.zone_offsets = rig.handle.with_world(|w| {
        task.targets
            .iter()
            .filter_map(|z| {
                let o = w.objects().iter().find(|o| o.name == z.object)?;
                Some(ZoneOffset {
                    object: z.object.clone(),
                    dx_m: o.position.x - z.center[0],
                    dy_m: o.position.y - z.center[1],
                })
            })
            .collect()
    });
    result.placement_error_m = result
        .zone_offsets
        .iter()
        .map(|o| (o.dx_m.powi(2) + o.dy_m.powi(2)).sqrt())
        .fold(0.0, f64::max);
    match (&run, verdict) {
        (Err(e), _) => {
            result.outcome = match e {
                crate::error::HostError::Fault { .. } => "fault",
                crate::error::HostError::UnexpectedMode {
                    mode: protocol::Mode::Timeout,
                    ..
                } => "timeout",
                _ => "error",
            }
            .into();
            result.detail = e.to_string();
        }
        (Ok(()), Outcome::Success) => {
            result.success = true;
            result.outcome = "success".into();
        }
        (Ok(()), Outcome::Failed(f)) => {
            let (label, detail) = failure_label(&f);
            result.outcome = label.into();
            result.detail = detail;
        }
    }
    let t = exec.timing();
    if t.updates > 0 {
        result.plan_mean_us = 1e6 * t.total_s / t.updates as f64;
    }
    result.plan_max_us = 1e6 * t.max_s;
    result.plan_errors = t.errors;
    result.slowed_ticks = t.slowed_ticks;
    exec.disengage(Duration::from_secs(1)).await;
    exec.links.shutdown().await;
    let _ = rig.handle.stop();
    if let Some(ep) = episode {
        if done > 0 {
            ep.commit(&result.outcome)
                .map_err(|source| EvalError::Record {
                    dir: config
                        .record
                        .as_deref()
                        .map(|p| p.display().to_string())
                        .unwrap_or_default(),
                    source,
                })?;
        } else {
            ep.discard();
        }
    }
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::wilson95;

    #[test]
    fn wilson_interval_matches_the_textbook_values() {
        // 9/10: Wilson 95 % = [0.596, 0.982]; 0/20: [0, 0.161]; 20/20: [0.839, 1].
        let (lo, hi) = wilson95(9, 10);
        assert!(
            (lo - 0.5958).abs() < 1e-3 && (hi - 0.9821).abs() < 1e-3,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson95(0, 20);
        assert!(lo == 0.0 && (hi - 0.1611).abs() < 1e-3, "{lo} {hi}");
        let (lo, hi) = wilson95(20, 20);
        assert!((lo - 0.8389).abs() < 1e-3 && hi == 1.0, "{lo} {hi}");
    }
}
