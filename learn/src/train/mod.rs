//! Training of every network of the hierarchical proportion models, and export to a model
//! directory the planners load. The MLPs train with burn (flex CPU backend, autodiff, Adam);
//! the upper LSTMs with the same Adam on gradients written by hand ([`bptt`], checked against
//! burn's autodiff in [`reference`]), several times faster over their long sequential windows.
//!
//! Data roles ([`crate::roles`]): the target task's episodes train the upper LSTM, the
//! baseline's lower MLP and the learning-based upper LSTM; the primitive tasks' episodes are cut
//! into the primitives; the L-to-F MLP, the normalisation and the command limits use every
//! episode. Without a target task every episode serves every role.
//!
//! Order: upper LSTM `F(k) → F̂(k+1..k+n)`; the baseline's lower MLP; one lower MLP per
//! primitive segment (inputs `[F(k), F(k+1..k+n)]`, the true future as teacher signal, target
//! `L(k+1)`); the L-to-F MLP `[F(k), L(k+1)] → F(k+1)`; the learning-based upper LSTM with a
//! softmax proportion head over the frozen primitives in the loop.

pub mod average;
pub mod bptt;
pub mod config;
pub mod fit;
pub mod held_out;
pub mod library;
mod matmul;
pub mod nets;
pub mod plot;
pub mod reference;
mod upper;

pub use config::{LstmSize, MlpSize, TrainConfig, UpperSelection};
pub use fit::Curve;

use crate::error::LearnError;
use crate::lower_target::LowerTarget;
use crate::model::{
    names, DatasetInfo, EpisodeRoles, HeldOutError, Library, LibraryRef, Manifest, Model,
    TensorStore, FORMAT_VERSION,
};
use crate::prepare::{prepare, Demonstrations, PrepareConfig, Prepared, SampleAt};
use crate::roles::{assign, spread, target_only};
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use fit::{fit, BurnLearner, NoiseRng, Selection};
use indicatif::{ProgressBar, ProgressStyle};
use nets::{matrix, Init, LstmNet, MlpNet};
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Whether training draws progress bars on the terminal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// indicatif bars on stderr with the running losses.
    Bars,
    /// Nothing on the terminal (tests, CI).
    Hidden,
}

/// Summary of one trained network.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NetworkSummary {
    /// Network name.
    pub name: String,
    /// Epochs run.
    pub epochs: usize,
    /// Epoch (1-based) of the kept weights.
    pub best_epoch: usize,
    /// Validation loss of the kept weights (NaN without validation data).
    pub best_validation: f64,
    /// Training loss of the last epoch.
    pub final_train: f64,
    /// Wall time spent training it, s.
    pub seconds: f64,
}

impl NetworkSummary {
    /// The summary of a trained network's loss curve.
    pub fn of(c: &Curve) -> Self {
        Self {
            name: c.name.clone(),
            epochs: c.train.len(),
            best_epoch: c.best_epoch + 1,
            best_validation: c.validation.get(c.best_epoch).copied().unwrap_or(f64::NAN),
            final_train: c.train.last().copied().unwrap_or(f64::NAN),
            seconds: c.seconds,
        }
    }
}

/// What `train` produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainReport {
    /// The model directory written.
    pub model_dir: PathBuf,
    /// Servo ticks per model step.
    pub decimation: usize,
    /// Primitives trained.
    pub primitives: usize,
    /// Target task (empty: every episode served every role).
    pub target_task: String,
    /// Episodes of each role, as recorded in the manifest.
    pub roles: EpisodeRoles,
    /// Per-network results.
    pub networks: Vec<NetworkSummary>,
    /// Open-loop error on the held-out episodes beside persistence: the upper LSTM, the
    /// baseline's lower MLP, the L-to-F MLP, the learning-based upper LSTM, and the
    /// primitives pooled (`primitives`); networks without held-out data are absent.
    pub held_out: Vec<HeldOutError>,
    /// Every primitive's held-out error (where its task has held-out episodes).
    pub primitive_held_out: Vec<HeldOutError>,
    /// Loss-curve image, if it could be drawn.
    pub loss_plot: Option<PathBuf>,
    /// Non-fatal problems (e.g. the plot could not be drawn).
    pub warnings: Vec<String>,
    /// Per training run of the upper LSTM (the first, then each restart,
    /// `TrainConfig::upper_restarts`), the score that chose its kept epoch.
    pub upper_scores: Vec<f64>,
    /// Which of those runs (0-based) the model keeps: the lowest score.
    pub upper_kept_run: usize,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// File name of the loss-curve image in a model directory.
pub const LOSS_PLOT_FILE: &str = "loss.png";
/// File name of the training report (JSON, with every loss curve) in a model directory.
pub const REPORT_FILE: &str = "training.json";

/// Input noise of std `sigma` on `v`, rows of `row` values made of `d`-value states: one draw
/// per row, added to every state in it. A sample that holds several states (`F(t)` and the
/// plan after it, or `F(t)` and `L(t+D)`) is moved as a whole, as if the arm stood elsewhere,
/// while the differences between its states — a plan's one-step change is a few hundredths
/// of a normalised unit — stay as recorded instead of drowning in the noise.
fn noisy(
    mut v: Vec<f32>,
    sigma: f32,
    rng: Option<&mut NoiseRng>,
    row: usize,
    d: usize,
) -> Vec<f32> {
    if let Some(rng) = rng {
        if sigma > 0.0 && d > 0 {
            let mut draw = vec![0.0f32; d];
            for r in v.chunks_mut(row.max(d)) {
                for e in draw.iter_mut() {
                    let z: f32 = StandardNormal.sample(rng);
                    *e = sigma * z;
                }
                for state in r.chunks_mut(d) {
                    for (x, e) in state.iter_mut().zip(&draw) {
                        *x += e;
                    }
                }
            }
        }
    }
    v
}

/// Moves channel `c` of every plan state in lower-MLP rows `x` of `row` values
/// (`[F(t), F̂(t+D), …]`, states of `d` values, normalised) by one draw of std `sigma` per row, and the row's target in `y`
/// with it where the target is taken over the plan ([`LowerTarget::FromPlan`]), so that the
/// target stays the recorded leader command: the network learns that command whatever the
/// plan says on that channel, from the follower state beside it.
fn offset_plan_channel(
    x: &mut [f32],
    y: &mut [f32],
    c: usize,
    sigma: f32,
    (row, d): (usize, usize),
    target: LowerTarget,
    rng: &mut NoiseRng,
) {
    if sigma.is_nan() || sigma <= 0.0 || d == 0 {
        return;
    }
    for (r, out) in x.chunks_mut(row).zip(y.chunks_mut(d)) {
        let z: f32 = StandardNormal.sample(rng);
        let delta = sigma * z;
        for state in r[d..].chunks_mut(d) {
            state[c] += delta;
        }
        if target == LowerTarget::FromPlan {
            out[c] -= delta;
        }
    }
}

/// Seconds the upper LSTM runs on its own predictions in the held-out free-run check.
const FREE_RUN_S: f64 = 1.0;
/// Row name of that check in the held-out table.
const FREE_RUN_NAME: &str = "upper (free-run 1 s)";
/// Suffix of the held-out rows of the upper LSTMs run the way they run in closed loop.
const AS_RUN_SUFFIX: &str = " (as run)";
/// Held-out windows the as-run selection score rolls out at most (evenly strided over the
/// episodes and decimation phases), so that scoring an epoch costs a fraction of training it.
const SELECTION_WINDOWS: usize = 32;

/// An upper LSTM's held-out error on `windows` run the way it runs in closed loop
/// (`config.run_anchor()`, `config.rollout_pull`), beside standing still at each anchor.
fn as_run_error(
    data: &Prepared,
    config: &TrainConfig,
    net: &LstmNet,
    name: &str,
    windows: &[SampleAt],
) -> Result<Option<HeldOutError>, LearnError> {
    held_out::lstm_rollout_error(
        data,
        net,
        config.run_anchor(),
        config.rollout_pull,
        name,
        windows,
    )
}

fn mse<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> Tensor<1> {
    (a - b).powi_scalar(2).mean()
}

fn mlp_sizes(input: usize, size: MlpSize, output: usize) -> Vec<usize> {
    let mut s = vec![input];
    s.extend(std::iter::repeat_n(
        size.width,
        size.layers.saturating_sub(1),
    ));
    s.push(output);
    s
}

struct Ctx<'a> {
    cfg: &'a TrainConfig,
    data: &'a Prepared,
    device: Device,
    bar: ProgressBar,
    curves: Vec<Curve>,
}

impl Ctx<'_> {
    fn lower_loss(
        &self,
        m: &MlpNet,
        at: &[SampleAt],
        dev: &Device,
        rng: Option<&mut NoiseRng>,
    ) -> Tensor<1> {
        self.lower_loss_offset(m, at, dev, rng, None)
    }

    /// [`Self::lower_loss`] with the plan's gripper angle (state channel `plan_gripper`)
    /// offset by `TrainConfig::plan_gripper_noise` ([`offset_plan_channel`]).
    fn lower_loss_offset(
        &self,
        m: &MlpNet,
        at: &[SampleAt],
        dev: &Device,
        mut rng: Option<&mut NoiseRng>,
        plan_gripper: Option<usize>,
    ) -> Tensor<1> {
        let p = self.data;
        let (mut x, mut y) = (Vec::new(), Vec::new());
        p.lower_batch(at, &mut x, &mut y);
        let (b, d) = (at.len(), p.dim);
        let row = (1 + p.horizon) * d;
        let mut x = noisy(x, self.cfg.input_noise, rng.as_deref_mut(), row, d);
        if let (Some(c), Some(rng)) = (plan_gripper, rng) {
            let sigma = self.cfg.plan_gripper_noise / p.norm.std[c];
            offset_plan_channel(&mut x, &mut y, c, sigma, (row, d), p.lower_target, rng);
        }
        let x = matrix(x, b, row, dev);
        mse(m.forward(x, self.cfg.activation), matrix(y, b, d, dev))
    }

    fn ltof_loss(
        &self,
        m: &MlpNet,
        at: &[SampleAt],
        dev: &Device,
        rng: Option<&mut NoiseRng>,
    ) -> Tensor<1> {
        let p = self.data;
        let (mut x, mut y) = (Vec::new(), Vec::new());
        p.ltof_batch(at, &mut x, &mut y);
        let (b, d) = (at.len(), p.dim);
        let x = matrix(noisy(x, self.cfg.input_noise, rng, 2 * d, d), b, 2 * d, dev);
        mse(m.forward(x, self.cfg.activation), matrix(y, b, d, dev))
    }

    /// The score that chose the last trained network's kept epoch (its selection score, or
    /// without one its validation loss).
    fn kept_score(&self) -> f64 {
        self.curves.last().map_or(f64::NAN, |c| {
            c.selection
                .get(c.best_epoch)
                .or(c.validation.get(c.best_epoch))
                .copied()
                .unwrap_or(f64::NAN)
        })
    }

    /// Trains an MLP with burn's autodiff on `loss`, drawing on `bar` (the context's own, or
    /// a hidden one for a worker thread training one of several networks at once): the
    /// trained network and its curve, which the caller records in `curves`.
    #[allow(clippy::too_many_arguments)]
    fn fit_burn<M: Module>(
        &self,
        model: M,
        name: &str,
        seed: u64,
        split: &(Vec<SampleAt>, Vec<SampleAt>),
        select: Option<Selection<'_, M>>,
        loss: impl Fn(&Self, &M, &[SampleAt], &Device, Option<&mut NoiseRng>) -> Tensor<1>,
        bar: &ProgressBar,
    ) -> Result<(M, Curve), LearnError> {
        let device = self.device.clone();
        let learner = BurnLearner::new(model, self.cfg, &device, |m, at, dev, rng| {
            loss(self, m, at, dev, rng)
        });
        fit(
            learner, name, self.cfg, seed, &split.0, &split.1, bar, select,
        )
    }

    /// Trains an upper LSTM ([`upper::UpperLearner`]); with `bank`, the learning-based one.
    fn run_upper_lstm(
        &mut self,
        model: &LstmNet,
        name: &str,
        seed: u64,
        select: Option<Selection<'_, LstmNet>>,
        bank: Option<bptt::PrimitiveBank>,
    ) -> Result<LstmNet, LearnError> {
        let learner = upper::UpperLearner::new(model, self.data, self.cfg, bank, &self.device)?;
        let windows = &self.data.windows;
        let (m, curve) = fit(
            learner, name, self.cfg, seed, &windows.0, &windows.1, &self.bar, select,
        )?;
        self.curves.push(curve);
        Ok(m)
    }
}

/// Reads the LeRobotDataset v3 folder `dataset_dir` (episodes filtered by
/// `config.outcomes`), trains every network on the episodes of its role (`config.target_task`,
/// `config.primitive_tasks`) and writes the model directory `model_dir`, its primitives in the
/// library `model_dir/primitives`. This is what `hpm train` calls.
pub fn train(
    config: &TrainConfig,
    dataset_dir: &Path,
    model_dir: &Path,
    progress: Progress,
) -> Result<TrainReport, LearnError> {
    let data = load_demonstrations(dataset_dir, &config.outcomes)?;
    train_demonstrations(config, &data, model_dir, progress)
}

/// Like [`train`], on the primitives of an existing library (`hpm train --primitives`): only
/// the task's networks are trained (upper LSTMs, baseline, learning-based head), with the
/// library's normaliser; the model records the library's path and hash.
pub fn train_on_library(
    config: &TrainConfig,
    dataset_dir: &Path,
    library_dir: &Path,
    model_dir: &Path,
    progress: Progress,
) -> Result<TrainReport, LearnError> {
    let data = load_demonstrations(dataset_dir, &config.outcomes)?;
    let library = Library::load(
        library_dir,
        &crate::model::Expectation {
            robot: Some(data.robot.clone()),
            joints: Some(data.joint_names.len()),
            library: None,
        },
    )?;
    train_demonstrations_on(config, &data, &library, model_dir, progress)
}

/// Trains the task's networks of `config.target_task` in `data` on `library` (saved: its
/// folder is what the model refers to) and writes the model directory `model_dir`.
pub fn train_demonstrations_on(
    config: &TrainConfig,
    data: &Demonstrations,
    library: &Library,
    model_dir: &Path,
    progress: Progress,
) -> Result<TrainReport, LearnError> {
    train_task(config, data, library, model_dir, progress, Vec::new())
}

/// Loads the episodes of a dataset folder whose outcome is in `outcomes` (all if empty).
pub fn load_demonstrations(
    dataset_dir: &Path,
    outcomes: &[String],
) -> Result<Demonstrations, LearnError> {
    let ctx =
        |e: dataset::DatasetError| LearnError::Data(format!("{}: {e}", dataset_dir.display()));
    let ds = dataset::Dataset::open(dataset_dir).map_err(ctx)?;
    let spec = ds.spec().clone();
    let mut demos = Vec::new();
    for (k, meta) in ds.episodes().iter().enumerate() {
        if !outcomes.is_empty() && !outcomes.contains(&meta.outcome) {
            continue;
        }
        let ep = ds.load(k).map_err(ctx)?;
        demos.push(crate::prepare::Demo {
            episode: meta.index,
            task: meta.task.clone(),
            follower: ep.follower,
            leader: ep.leader,
        });
    }
    if demos.is_empty() {
        return Err(LearnError::Data(format!(
            "{}: no episode with outcome in {outcomes:?} (of {})",
            dataset_dir.display(),
            ds.episodes().len()
        )));
    }
    Ok(Demonstrations {
        robot: spec.robot.clone(),
        joint_names: spec.joint_names.clone(),
        servo_rate_hz: spec.fps,
        dataset_hash: dataset::dataset_hash(dataset_dir).map_err(ctx)?,
        demos,
    })
}

/// What [`prepare`] needs of `config`, at `decimation` servo ticks per model step.
fn prepare_config(config: &TrainConfig, decimation: usize) -> PrepareConfig {
    PrepareConfig {
        decimation,
        horizon: config.horizon,
        sequence_length: config.sequence_length,
        residual: config.residual,
        residual_l_to_f: config.residual_l_to_f,
        lower_target: config.lower_target,
        std_floor: config.std_floor,
        validation_fraction: config.validation_fraction,
        primitives_per_demo: config.primitives_per_demo,
        segment_jitter: config.segment_jitter,
        segment_overlap: config.segment_overlap,
        limit_margin: config.limit_margin,
        seed: config.seed,
        normaliser: None,
    }
}

/// Servo ticks per model step for `config` on recordings at `data`'s rate.
fn decimation_of(config: &TrainConfig, data: &Demonstrations) -> Result<usize, LearnError> {
    config.validate()?;
    if !(data.servo_rate_hz > 0.0 && data.servo_rate_hz.is_finite()) {
        return Err(LearnError::Data(format!(
            "servo rate {} Hz is not a positive number",
            data.servo_rate_hz
        )));
    }
    Ok(((data.servo_rate_hz * config.model_period_s).round() as usize).max(1))
}

/// The progress bar training draws (hidden for [`Progress::Hidden`]).
fn progress_bar(progress: Progress) -> ProgressBar {
    match progress {
        Progress::Bars => {
            let b = ProgressBar::new(1);
            if let Ok(style) = ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}",
            ) {
                b.set_style(style);
            }
            b
        }
        Progress::Hidden => ProgressBar::hidden(),
    }
}

/// `target` as seen from the folder `from` (`../primitives`), or `target` made absolute
/// where the two share no root.
pub fn relative_path(from: &Path, target: &Path) -> String {
    let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (from, target) = (absolute(from), absolute(target));
    let (f, t): (Vec<_>, Vec<_>) = (from.components().collect(), target.components().collect());
    let common = f.iter().zip(&t).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return target.display().to_string();
    }
    let mut rel = PathBuf::new();
    for _ in common..f.len() {
        rel.push("..");
    }
    for c in &t[common..] {
        rel.push(c.as_os_str());
    }
    rel.display().to_string()
}

/// Folder, inside a model folder, of the library `hpm train` trains without `--primitives`.
pub const INLINE_LIBRARY_DIR: &str = "primitives";

/// Trains every network on the demonstrations of its role in `data`: first the primitive
/// library into `model_dir/primitives` ([`library::train_library`]), then the task's networks
/// on it, and writes the model directory `model_dir` (`manifest.json`, `weights.safetensors`
/// with the task's networks and the playback reference, `loss.png`, `training.json`).
pub fn train_demonstrations(
    config: &TrainConfig,
    data: &Demonstrations,
    model_dir: &Path,
    progress: Progress,
) -> Result<TrainReport, LearnError> {
    let started = Instant::now();
    let lib_dir = model_dir.join(INLINE_LIBRARY_DIR);
    let primitive = assign(data, &config.target_task, &config.primitive_tasks)?.primitive;
    let trained = library::train_library(config, data, &primitive, &lib_dir, progress)?;
    let mut report = train_task(
        config,
        data,
        &trained.library,
        model_dir,
        progress,
        trained.curves,
    )?;
    report.networks.extend(trained.report.networks);
    report.warnings.extend(trained.report.warnings);
    report.seconds = started.elapsed().as_secs_f64();
    Ok(report)
}

/// Trains the task's networks of `config.target_task` on `library` and writes the model
/// directory; `library_curves` (the library's own, when it was trained alongside) join the
/// loss plot and `training.json`.
fn train_task(
    config: &TrainConfig,
    data: &Demonstrations,
    library: &Library,
    model_dir: &Path,
    progress: Progress,
    library_curves: Vec<Curve>,
) -> Result<TrainReport, LearnError> {
    let started = Instant::now();
    let reference = LibraryRef {
        path: relative_path(model_dir, library.dir()),
        hash: library.hash().to_string(),
    };
    let decimation = decimation_of(config, data)?;
    let lib = library.manifest();
    library::check_config(config, decimation, library)?;
    let roles = target_only(data, &config.target_task)?;
    let prepared = prepare(
        data,
        &roles,
        &PrepareConfig {
            normaliser: Some(lib.normaliser.clone()),
            ..prepare_config(config, decimation)
        },
    )?;
    let device = Device::flex().autodiff();
    let mut init = Init::new(config.seed);
    let bar = progress_bar(progress);
    let d = prepared.dim;
    let n = prepared.horizon;
    let np = lib.primitives.len();
    let learning_subset = spread(np, config.learning_primitives);
    let mut ctx = Ctx {
        cfg: config,
        data: &prepared,
        device: device.clone(),
        bar,
        curves: Vec::new(),
    };
    let mut store = TensorStore::new();
    let mut networks = Vec::new();
    let seed = |k: u64| config.seed.wrapping_mul(1_000_003).wrapping_add(k);
    let free_run_steps = (FREE_RUN_S / config.model_period_s).round().max(1.0) as usize;
    let upper_net = |init: &mut Init| {
        LstmNet::new(
            d,
            config.upper.hidden,
            config.upper.layers,
            n * d,
            init,
            &device,
        )
    };
    let upper = upper_net(&mut init);
    let plain = device.clone().inner();
    let step = prepared.windows.1.len().div_ceil(SELECTION_WINDOWS).max(1);
    let selection_windows: Vec<SampleAt> =
        prepared.windows.1.iter().step_by(step).copied().collect();
    // The as-run selection score: the joint-angle error, mean over joints (NaN: no windows).
    let as_run = |m: &LstmNet| {
        let e = as_run_error(&prepared, config, m, "", &selection_windows)?;
        Ok(e.map_or(f64::NAN, |e| e.by_kind()[0].0))
    };
    let gripper_joint = crate::gripper::joint_index(&data.joint_names);
    // The grasp-pose selection score (rad), or the as-run one where there is no gripper event.
    let grasp_pose = |m: &LstmNet| {
        let e = match gripper_joint {
            Some(g) => held_out::grasp_pose_error(
                &prepared,
                m,
                config.run_anchor(),
                config.rollout_pull,
                g,
                decimation as f64 / data.servo_rate_hz,
                &selection_windows,
            )?,
            None => None,
        };
        e.map_or_else(|| as_run(m), Ok)
    };
    let upper_select: Option<Selection<'_, LstmNet>> = match config.upper_selection {
        UpperSelection::ValidationLoss => None,
        UpperSelection::AsRun => Some(&as_run),
        UpperSelection::GraspPose => Some(&grasp_pose),
    };
    // The first run starts from the shared initialiser's stream, every restart from its own.
    let mut upper = ctx.run_upper_lstm(&upper, names::UPPER, seed(1), upper_select, None)?;
    let (mut upper_scores, mut kept_restart) = (vec![ctx.kept_score()], 0);
    for r in 1..config.upper_restarts.max(1) {
        let restart_seed = seed(1_000 + r as u64);
        let net = upper_net(&mut Init::new(restart_seed));
        let name = format!("{} (restart {})", names::UPPER, r + 1);
        let m = ctx.run_upper_lstm(&net, &name, restart_seed, upper_select, None)?;
        let score = ctx.kept_score();
        // `total_cmp`: a NaN score (no held-out data) never beats a number.
        if score.total_cmp(&upper_scores[kept_restart]).is_lt() {
            upper = m;
            kept_restart = r;
        }
        upper_scores.push(score);
    }
    networks.push(upper.valid().export(names::UPPER, &mut store)?);
    let mut held_out = Vec::new();
    held_out.extend(held_out::lstm_error(
        &prepared,
        &upper.valid(),
        n * d,
        names::UPPER,
        &prepared.windows.1,
    )?);
    held_out.extend(held_out::lstm_rollout_error(
        &prepared,
        &upper.valid(),
        free_run_steps,
        0.0,
        FREE_RUN_NAME,
        &prepared.windows.1,
    )?);
    held_out.extend(as_run_error(
        &prepared,
        config,
        &upper.valid(),
        &format!("{}{AS_RUN_SUFFIX}", names::UPPER),
        &prepared.windows.1,
    )?);

    let lower_sizes = mlp_sizes((1 + n) * d, config.lower, d);
    let base = MlpNet::new(&lower_sizes, &mut init, &device);
    let (base, curve) = ctx.fit_burn(
        base,
        names::BASELINE_LOWER,
        seed(2),
        &prepared.target_steps,
        None,
        |c: &Ctx<'_>, m: &MlpNet, at: &[SampleAt], dev: &Device, rng: Option<&mut NoiseRng>| {
            c.lower_loss_offset(m, at, dev, rng, gripper_joint)
        },
        &ctx.bar,
    )?;
    ctx.curves.push(curve);
    networks.push(base.valid().export(names::BASELINE_LOWER, &mut store)?);
    held_out.extend(held_out::mlp_error(
        &prepared,
        &base.valid(),
        held_out::MlpKind::Lower,
        config.activation,
        names::BASELINE_LOWER,
        &prepared.target_steps.1,
        &plain,
    )?);
    held_out.extend(lib.l_to_f_held_out.clone());
    let primitive_held_out: Vec<HeldOutError> = lib
        .primitives
        .iter()
        .filter_map(|p| p.held_out.clone())
        .collect();
    held_out.extend(HeldOutError::pooled(&primitive_held_out, "primitives"));
    if config.train_learning_based {
        let lu = LstmNet::new(
            d,
            config.upper.hidden,
            config.upper.layers,
            n * d + learning_subset.len(),
            &mut init,
            &device,
        );
        let bank = bptt::PrimitiveBank::from_library(library, &learning_subset)?;
        let lu = ctx.run_upper_lstm(
            &lu,
            names::LEARNING_UPPER,
            seed(4),
            upper_select,
            Some(bank),
        )?;
        networks.push(lu.valid().export(names::LEARNING_UPPER, &mut store)?);
        held_out.extend(held_out::lstm_error(
            &prepared,
            &lu.valid(),
            n * d + learning_subset.len(),
            names::LEARNING_UPPER,
            &prepared.windows.1,
        )?);
        held_out.extend(as_run_error(
            &prepared,
            config,
            &lu.valid(),
            &format!("{}{AS_RUN_SUFFIX}", names::LEARNING_UPPER),
            &prepared.windows.1,
        )?);
    }
    ctx.bar.finish_and_clear();

    // Playback reference: the first target demonstration's follower states (servo rate).
    let playback = &data.demos[roles.target[0]];
    store.insert(
        names::PLAYBACK_FOLLOWER,
        vec![playback.follower.len() / d, d],
        playback.follower.clone(),
    )?;
    store.insert(
        names::PLAYBACK_LEADER,
        vec![playback.leader.len() / d, d],
        playback.leader.clone(),
    )?;
    let episodes_of = |positions: &[usize]| -> Vec<usize> {
        positions.iter().map(|&p| data.demos[p].episode).collect()
    };
    let episode_roles = EpisodeRoles {
        target: episodes_of(&roles.target),
        primitive: lib.primitive_episodes.clone(),
        primitive_tasks: lib.primitive_tasks.clone(),
        playback: Some(playback.episode),
    };

    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        robot: data.robot.clone(),
        joints: data.joint_names.len(),
        joint_names: data.joint_names.clone(),
        servo_rate_hz: data.servo_rate_hz,
        decimation,
        horizon: n,
        activation: config.activation,
        normaliser: prepared.norm.clone(),
        limits_lower: union(&prepared.limits.0, &lib.limits_lower, f32::min),
        limits_upper: union(&prepared.limits.1, &lib.limits_upper, f32::max),
        networks,
        primitives: lib.segments(),
        learning_primitives: if learning_subset.len() == np {
            Vec::new()
        } else {
            learning_subset.clone()
        },
        target_task: config.target_task.clone(),
        roles: episode_roles.clone(),
        residual: prepared.residual,
        residual_l_to_f: lib.residual_l_to_f,
        lower_target: prepared.lower_target,
        upper_window: if prepared.whole_episodes {
            0
        } else {
            prepared.sequence_length
        },
        upper_rollout: if config.rollout_steps > 1 {
            config.rollout_steps
        } else {
            0
        },
        upper_rollout_pull: if config.rollout_steps > 1 {
            config.rollout_pull
        } else {
            0.0
        },
        upper_run_anchor: (config.rollout_steps > 1).then_some(config.run_anchor_steps),
        demonstrated_speed: demonstrated_speed(data),
        primitive_library: Some(reference),
        dataset: DatasetInfo {
            hash: data.dataset_hash.clone(),
            episodes: data.demos.iter().map(|e| e.episode).collect(),
            validation_episodes: prepared
                .held_out
                .iter()
                .map(|&p| data.demos[p].episode)
                .collect(),
            frames: data.demos.iter().map(|e| e.follower.len() / d).sum(),
        },
        training: serde_json::to_value(config).map_err(|e| LearnError::Json {
            path: model_dir.join(crate::model::MANIFEST_FILE),
            source: e,
        })?,
    };
    let model = Model::new(manifest, store)?;
    model.save(model_dir)?;

    let mut warnings = Vec::new();
    let plot_path = model_dir.join(LOSS_PLOT_FILE);
    let library_names: Vec<String> = library_curves.iter().map(|c| c.name.clone()).collect();
    ctx.curves.extend(library_curves);
    let mut shown: Vec<Curve> = ctx
        .curves
        .iter()
        .filter(|c| !c.name.starts_with(names::PRIMITIVE_PREFIX))
        .cloned()
        .collect();
    if let Some(mean) = mean_curve(&ctx.curves, names::PRIMITIVE_PREFIX) {
        shown.push(mean);
    }
    let loss_plot = match plot::loss_curves(&plot_path, &shown) {
        Ok(()) => Some(plot_path),
        Err(e) => {
            warnings.push(format!("loss plot not drawn: {e}"));
            None
        }
    };
    let summaries = ctx
        .curves
        .iter()
        .filter(|c| !library_names.contains(&c.name))
        .map(NetworkSummary::of)
        .collect();
    let report = TrainReport {
        model_dir: model_dir.to_path_buf(),
        decimation,
        primitives: np,
        target_task: config.target_task.clone(),
        roles: episode_roles,
        networks: summaries,
        held_out,
        primitive_held_out,
        loss_plot,
        warnings,
        upper_scores,
        upper_kept_run: kept_restart,
        seconds: started.elapsed().as_secs_f64(),
    };
    let rpath = model_dir.join(REPORT_FILE);
    let json =
        serde_json::to_vec_pretty(&serde_json::json!({ "report": &report, "curves": &ctx.curves }))
            .map_err(|e| LearnError::Json {
                path: rpath.clone(),
                source: e,
            })?;
    crate::model::store::write_atomic(&rpath, &json)?;
    Ok(report)
}

/// Per channel, `f` of the two limits.
fn union(a: &[f32], b: &[f32], f: fn(f32, f32) -> f32) -> Vec<f32> {
    a.iter().zip(b).map(|(&x, &y)| f(x, y)).collect()
}

/// Per joint, the fastest leader speed `|ω|` over every demonstration, rad/s.
fn demonstrated_speed(data: &Demonstrations) -> Vec<f32> {
    let j = data.joint_names.len();
    let mut top = vec![0.0f32; j];
    for demo in &data.demos {
        for row in demo.leader.chunks_exact(3 * j) {
            for (t, w) in top.iter_mut().zip(&row[j..2 * j]) {
                *t = t.max(w.abs());
            }
        }
    }
    top
}

/// Epoch-wise mean of the curves whose name starts with `prefix` (shorter curves stop counting
/// after their last epoch); its `seconds` are their sum.
fn mean_curve(curves: &[Curve], prefix: &str) -> Option<Curve> {
    let sel: Vec<&Curve> = curves
        .iter()
        .filter(|c| c.name.starts_with(prefix))
        .collect();
    let epochs = sel.iter().map(|c| c.train.len()).max()?;
    let avg = |f: &dyn Fn(&Curve) -> &Vec<f64>| -> Vec<f64> {
        (0..epochs)
            .map(|e| {
                let v: Vec<f64> = sel.iter().filter_map(|c| f(c).get(e).copied()).collect();
                v.iter().sum::<f64>() / v.len().max(1) as f64
            })
            .collect()
    };
    let validation = avg(&|c| &c.validation);
    let best_epoch = (0..validation.len())
        .min_by(|a, b| validation[*a].total_cmp(&validation[*b]))
        .unwrap_or(0);
    Some(Curve {
        name: format!("primitives (mean of {})", sel.len()),
        train: avg(&|c| &c.train),
        validation,
        selection: Vec::new(),
        best_epoch,
        seconds: sel.iter().map(|c| c.seconds).sum(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;

    #[test]
    fn library_paths_are_relative_to_the_model_folder() {
        let p = |a: &str, b: &str| relative_path(Path::new(a), Path::new(b));
        assert_eq!(p("/d/models/task", "/d/models/primitives"), "../primitives");
        assert_eq!(
            p("/d/models/task", "/d/models/task/primitives"),
            "primitives"
        );
        assert_eq!(p("/d/models/task/seed-2", "/d/libs/p"), "../../../libs/p");
        assert_eq!(p("out/task", "out/primitives"), "../primitives");
    }

    #[test]
    fn a_plan_offset_moves_the_plan_and_its_target_but_not_the_follower_state() {
        // Two rows of [F(t), plan 1, plan 2], states of d = 3 values; channel 1 offset.
        let d = 3;
        let x0: Vec<f32> = (0..18).map(|v| v as f32).collect();
        let y0 = vec![0.5f32; 6];
        for target in [LowerTarget::FromPlan, LowerTarget::Leader] {
            let (mut x, mut y) = (x0.clone(), y0.clone());
            let mut rng = NoiseRng::seed_from_u64(7);
            offset_plan_channel(&mut x, &mut y, 1, 0.3, (9, d), target, &mut rng);
            for r in 0..2 {
                let at = |v: &[f32], s: usize, c: usize| v[r * 9 + s * d + c];
                let delta = at(&x, 1, 1) - at(&x0, 1, 1);
                assert!(delta.abs() > 1e-4, "row {r} not moved");
                assert_eq!(
                    at(&x, 2, 1) - at(&x0, 2, 1),
                    delta,
                    "both plan states move together"
                );
                for c in 0..d {
                    assert_eq!(at(&x, 0, c), at(&x0, 0, c), "follower state untouched");
                }
                assert_eq!(at(&x, 1, 0), at(&x0, 1, 0), "other channels untouched");
                let moved = y[r * d + 1] - y0[r * d + 1];
                let want = if target == LowerTarget::FromPlan {
                    -delta
                } else {
                    0.0
                };
                assert!(
                    (moved - want).abs() < 1e-6,
                    "{target:?}: target moved {moved}"
                );
            }
        }
    }

    #[test]
    fn input_noise_moves_each_sample_as_a_whole() {
        // Two samples of three 2-value states each: one draw per sample, on all three states.
        let clean: Vec<f32> = (0..12).map(|k| k as f32).collect();
        let mut rng = NoiseRng::seed_from_u64(7);
        let v = noisy(clean.clone(), 0.5, Some(&mut rng), 6, 2);
        for (sample, orig) in v.chunks(6).zip(clean.chunks(6)) {
            let shift: Vec<f32> = sample.iter().zip(orig).map(|(a, b)| a - b).collect();
            assert!(shift[0] != 0.0 && shift[1] != 0.0, "{shift:?}");
            for k in 2..6 {
                assert!((shift[k] - shift[k % 2]).abs() < 1e-5, "{shift:?}");
            }
        }
        let first = &v[..2];
        assert_ne!(
            first
                .iter()
                .zip(&clean)
                .map(|(a, b)| a - b)
                .collect::<Vec<_>>(),
            v[6..8]
                .iter()
                .zip(&clean[6..])
                .map(|(a, b)| a - b)
                .collect::<Vec<_>>(),
            "samples get their own draws"
        );
        // Validation (no generator) leaves the inputs as they are.
        assert_eq!(noisy(clean.clone(), 0.5, None, 6, 2), clean);
    }
}
