//! Model directories: `manifest.json` + `weights.safetensors`, loading with checks, and the
//! planners built from them.

pub mod held_out;
pub mod library;
pub mod manifest;
pub mod store;

pub use held_out::HeldOutError;
pub use library::{Library, LibraryManifest, LibraryPrimitive, LIBRARY_FILE};
pub use manifest::{
    DatasetInfo, EpisodeRoles, LibraryRef, Manifest, NetworkEntry, NetworkShape, PrimitiveSegment,
    FORMAT_VERSION,
};
pub use store::TensorStore;

use crate::error::LearnError;
use crate::kernels::{Dense, LstmLayer, LstmStack, Mlp};
use crate::planner::{
    BaselinePlanner, LearningPlanner, OutputLimits, Planner, ReplayPlanner, SamplingConfig,
    SamplingPlanner,
};
use std::path::{Path, PathBuf};

/// File name of the manifest inside a model directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// File name of the weights inside a model directory.
pub const WEIGHTS_FILE: &str = "weights.safetensors";

/// Network names used by the trainer and the planners.
pub mod names {
    /// Upper LSTM predicting `F̂(k+1..k+n)` (baseline and sampling-based).
    pub const UPPER: &str = "upper";
    /// The baseline's single lower MLP.
    pub const BASELINE_LOWER: &str = "baseline_lower";
    /// Upper LSTM of the learning-based model (prediction + proportion logits).
    pub const LEARNING_UPPER: &str = "learning_upper";
    /// L-to-F MLP `[F(k), L(k+1)] → F(k+1)`.
    pub const L_TO_F: &str = "l_to_f";

    /// Playback reference: one target-task episode's follower states at the servo rate,
    /// `[T × 3J]`, physical units (a tensor, not a network).
    pub const PLAYBACK_FOLLOWER: &str = "playback.follower";

    /// The same episode's leader states at the servo rate, `[T × 3J]`, physical units: what
    /// the `replay` planner sends (a tensor, not a network).
    pub const PLAYBACK_LEADER: &str = "playback.leader";

    /// What every primitive's lower-MLP name starts with.
    pub const PRIMITIVE_PREFIX: &str = "primitive.";

    /// Name of primitive `p`'s lower MLP.
    pub fn primitive(p: usize) -> String {
        format!("{PRIMITIVE_PREFIX}{p}")
    }
}

/// Which of the four planners to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerKind {
    /// Upper LSTM + one lower MLP.
    Baseline,
    /// Softmax proportions from the upper LSTM.
    Learning,
    /// MC-MPC against the upper LSTM's prediction.
    Sampling,
    /// MC-MPC against a recorded follower trajectory.
    Playback,
    /// No model: the recorded leader trajectory replayed as the reference (the ceiling).
    Replay,
}

impl PlannerKind {
    /// Every planner, in report order.
    pub const ALL: [PlannerKind; 5] = [
        PlannerKind::Baseline,
        PlannerKind::Learning,
        PlannerKind::Sampling,
        PlannerKind::Playback,
        PlannerKind::Replay,
    ];

    /// The name `--planner` takes.
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::Baseline => "baseline",
            PlannerKind::Learning => "learning",
            PlannerKind::Sampling => "sampling",
            PlannerKind::Playback => "playback",
            PlannerKind::Replay => "replay",
        }
    }
}

impl std::str::FromStr for PlannerKind {
    type Err = LearnError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "baseline" => Ok(Self::Baseline),
            "learning" => Ok(Self::Learning),
            "sampling" => Ok(Self::Sampling),
            "playback" => Ok(Self::Playback),
            "replay" => Ok(Self::Replay),
            other => Err(LearnError::Config {
                field: "planner",
                value: other.to_string(),
                reason: "expected baseline, learning, sampling, playback or replay",
            }),
        }
    }
}

/// What the caller requires of a model before running it on a robot.
#[derive(Debug, Clone, Default)]
pub struct Expectation {
    /// Robot name the model must have been trained for.
    pub robot: Option<String>,
    /// Active joint count the model must have.
    pub joints: Option<usize>,
    /// Primitive library to run the model on instead of the one its manifest names (only
    /// for models trained on a library).
    pub library: Option<PathBuf>,
}

impl Expectation {
    /// Refuses a file (`file`: a model's or a library's manifest) of another format version
    /// (`(found, written by this crate)`), robot or joint count than expected.
    pub fn check(
        &self,
        file: &Path,
        (version, current): (u32, u32),
        robot: &str,
        joints: usize,
    ) -> Result<(), LearnError> {
        let mismatch = |field: &str, expected: String, found: String| LearnError::Mismatch {
            file: file.to_path_buf(),
            field: field.into(),
            expected,
            found,
        };
        if version != current {
            return Err(mismatch(
                "format_version",
                current.to_string(),
                version.to_string(),
            ));
        }
        if let Some(r) = self.robot.as_ref().filter(|r| r.as_str() != robot) {
            return Err(mismatch("robot", r.clone(), robot.to_string()));
        }
        if let Some(j) = self.joints.filter(|&j| j != joints) {
            return Err(mismatch("joints", j.to_string(), joints.to_string()));
        }
        Ok(())
    }
}

/// The primitive library a loaded model runs on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LibraryInUse {
    /// Its folder.
    pub dir: PathBuf,
    /// Its content hash now.
    pub hash: String,
    /// The hash the model was trained with: another one means the library was edited (or
    /// another library given) since.
    pub trained_hash: String,
    /// Its primitive count.
    pub primitives: usize,
}

impl std::fmt::Display for LibraryInUse {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "primitive library {} ({} primitives, {})",
            self.dir.display(),
            self.primitives,
            self.hash
        )?;
        if !self.is_as_trained() {
            write!(
                f,
                "; edited since the model was trained on {}",
                self.trained_hash
            )?;
        }
        Ok(())
    }
}

impl LibraryInUse {
    /// Whether the library is the one the model was trained with.
    pub fn is_as_trained(&self) -> bool {
        self.hash == self.trained_hash
    }
}

/// A loaded, checked model directory.
#[derive(Debug, Clone)]
pub struct Model {
    dir: PathBuf,
    manifest: Manifest,
    store: TensorStore,
    library: Option<LibraryInUse>,
}

impl Model {
    /// Bundles a manifest and its tensors (as the trainer produces them), checking shapes.
    pub fn new(manifest: Manifest, store: TensorStore) -> Result<Self, LearnError> {
        let m = Self {
            dir: PathBuf::new(),
            manifest,
            store,
            library: None,
        };
        m.check(Path::new(MANIFEST_FILE))?;
        Ok(m)
    }

    /// Writes `manifest.json` and `weights.safetensors` into `dir` (created if missing).
    pub fn save(&self, dir: &Path) -> Result<(), LearnError> {
        std::fs::create_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
        self.store.save(&dir.join(WEIGHTS_FILE))?;
        let path = dir.join(MANIFEST_FILE);
        let json = serde_json::to_vec_pretty(&self.manifest).map_err(|e| LearnError::Json {
            path: path.clone(),
            source: e,
        })?;
        store::write_atomic(&path, &json)
    }

    /// Reads a model directory and refuses it, naming file, field and value, if its robot,
    /// joint count or any tensor shape does not match. A model trained on a primitive
    /// library gets the library's primitives and L-to-F MLP (from `expect.library`, or the
    /// folder its manifest names), after checking that the library fits it.
    pub fn load(dir: &Path, expect: &Expectation) -> Result<Self, LearnError> {
        let mpath = dir.join(MANIFEST_FILE);
        let text = std::fs::read(&mpath).map_err(|e| LearnError::io(&mpath, e))?;
        let manifest: Manifest = serde_json::from_slice(&text).map_err(|e| LearnError::Json {
            path: mpath.clone(),
            source: e,
        })?;
        expect.check(
            &mpath,
            (manifest.format_version, FORMAT_VERSION),
            &manifest.robot,
            manifest.joints,
        )?;
        let mismatch = |field: &str, expected: String, found: String| LearnError::Mismatch {
            file: mpath.clone(),
            field: field.into(),
            expected,
            found,
        };
        let mut store = TensorStore::load(&dir.join(WEIGHTS_FILE))?;
        let mut manifest = manifest;
        let library = match (&manifest.primitive_library, &expect.library) {
            (None, None) => None,
            (None, Some(lib)) => {
                return Err(mismatch(
                    "primitive_library",
                    format!("a library, to run the model on {}", lib.display()),
                    "none: the model stores its own primitives".into(),
                ))
            }
            (Some(r), given) => {
                let lib_dir = given.clone().unwrap_or_else(|| dir.join(&r.path));
                let lib = Library::load(&lib_dir, expect)?;
                library::check_fits(&manifest, &mpath, &lib)?;
                manifest.primitives = lib.manifest().segments();
                manifest.networks.extend(lib.manifest().networks.clone());
                store.absorb(lib.store().clone());
                Some(LibraryInUse {
                    dir: lib_dir,
                    hash: lib.hash().to_string(),
                    trained_hash: r.hash.clone(),
                    primitives: lib.manifest().primitives.len(),
                })
            }
        };
        let m = Self {
            dir: dir.to_path_buf(),
            manifest,
            store,
            library,
        };
        m.check(&mpath)?;
        Ok(m)
    }

    /// Refuses a library other than the one the learning-based model was trained with: its
    /// proportion head has one output per primitive of that library.
    fn check_learning_library(&self) -> Result<(), LearnError> {
        match &self.library {
            Some(lib) if !lib.is_as_trained() => Err(LearnError::LibraryChanged {
                model: self.dir.join(MANIFEST_FILE),
                library: lib.dir.clone(),
                trained: lib.trained_hash.clone(),
                found: lib.hash.clone(),
            }),
            _ => Ok(()),
        }
    }

    /// The primitive library the model runs on (`None`: it stores its own primitives).
    pub fn library(&self) -> Option<&LibraryInUse> {
        self.library.as_ref()
    }

    fn check(&self, mpath: &Path) -> Result<(), LearnError> {
        let m = &self.manifest;
        let d = m.state_dim();
        let bad = |field: &str, expected: usize, found: usize| LearnError::Mismatch {
            file: mpath.to_path_buf(),
            field: field.into(),
            expected: expected.to_string(),
            found: found.to_string(),
        };
        check_channels(
            mpath,
            (m.joints, &m.joint_names),
            &m.normaliser,
            (&m.limits_lower, &m.limits_upper),
        )?;
        if m.decimation == 0 {
            return Err(bad("decimation", 1, 0));
        }
        // The learning-based head's indices refer to the table it was trained with, which an
        // edited library no longer has (its planner refuses such a library).
        let as_trained = self
            .library
            .as_ref()
            .is_none_or(LibraryInUse::is_as_trained);
        if let Some(&p) = m
            .learning_primitives
            .iter()
            .find(|&&p| as_trained && p >= m.primitives.len())
        {
            return Err(LearnError::Mismatch {
                file: mpath.to_path_buf(),
                field: "learning_primitives".into(),
                expected: format!("indices below {}", m.primitives.len()),
                found: p.to_string(),
            });
        }
        for name in [names::PLAYBACK_FOLLOWER, names::PLAYBACK_LEADER] {
            if let Some(shape) = self.store.shape(name) {
                if shape.len() != 2 || shape[0] == 0 || shape[1] != d {
                    return Err(LearnError::Mismatch {
                        file: self.dir.join(WEIGHTS_FILE),
                        field: format!("{name} shape"),
                        expected: format!("[T ≥ 1, {d}]"),
                        found: format!("{shape:?}"),
                    });
                }
            }
        }
        for net in &m.networks {
            match &net.shape {
                NetworkShape::Mlp { sizes } => {
                    for k in 0..sizes.len().saturating_sub(1) {
                        self.store.get(
                            &format!("{}.{k}.weight", net.name),
                            &[sizes[k], sizes[k + 1]],
                        )?;
                        self.store
                            .get(&format!("{}.{k}.bias", net.name), &[sizes[k + 1]])?;
                    }
                }
                NetworkShape::Lstm {
                    inputs,
                    hidden,
                    layers,
                    outputs,
                } => {
                    for k in 0..*layers {
                        let n_in = if k == 0 { *inputs } else { *hidden };
                        let p = format!("{}.lstm.{k}", net.name);
                        self.store.get(&format!("{p}.w_ih"), &[n_in, 4 * hidden])?;
                        self.store
                            .get(&format!("{p}.w_hh"), &[*hidden, 4 * hidden])?;
                        self.store.get(&format!("{p}.bias"), &[4 * hidden])?;
                    }
                    self.store
                        .get(&format!("{}.head.weight", net.name), &[*hidden, *outputs])?;
                    self.store
                        .get(&format!("{}.head.bias", net.name), &[*outputs])?;
                }
            }
        }
        Ok(())
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The tensors.
    pub fn store(&self) -> &TensorStore {
        &self.store
    }

    /// The directory the model was loaded from (empty for an in-memory model).
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn entry(&self, name: &str) -> Result<&NetworkEntry, LearnError> {
        self.manifest
            .network(name)
            .ok_or_else(|| LearnError::Mismatch {
                file: self.dir.join(MANIFEST_FILE),
                field: "networks".into(),
                expected: format!("an entry named `{name}`"),
                found: "none".into(),
            })
    }

    /// Builds the inference MLP `name` for up to `max_batch` rows.
    pub fn mlp(&self, name: &str, max_batch: usize) -> Result<Mlp, LearnError> {
        let NetworkShape::Mlp { sizes } = &self.entry(name)?.shape else {
            return Err(self.wrong_kind(name, "mlp"));
        };
        build_mlp(
            &self.store,
            name,
            sizes,
            self.manifest.activation,
            max_batch,
        )
    }

    /// Builds the inference LSTM stack `name`.
    pub fn lstm(&self, name: &str) -> Result<LstmStack, LearnError> {
        let shape = &self.entry(name)?.shape;
        if !matches!(shape, NetworkShape::Lstm { .. }) {
            return Err(self.wrong_kind(name, "lstm"));
        }
        build_lstm(&self.store, name, shape)?
            .windowed(self.manifest.upper_window)
            .rollout(
                self.upper_anchor(),
                self.manifest.upper_rollout_pull,
                self.manifest.residual,
            )
    }

    /// The anchor period the upper LSTMs run with ([`LstmStack::rollout`]'s `every`).
    fn upper_anchor(&self) -> usize {
        manifest::upper_anchor_period(self.manifest.upper_rollout, self.manifest.upper_run_anchor)
    }

    fn wrong_kind(&self, name: &str, kind: &str) -> LearnError {
        LearnError::Mismatch {
            file: self.dir.join(MANIFEST_FILE),
            field: format!("networks[{name}].kind"),
            expected: kind.into(),
            found: "another kind".into(),
        }
    }

    fn limits(&self) -> OutputLimits {
        OutputLimits {
            lower: self.manifest.limits_lower.clone(),
            upper: self.manifest.limits_upper.clone(),
        }
    }

    fn primitives(&self) -> Result<Vec<Mlp>, LearnError> {
        self.manifest
            .primitives
            .iter()
            .map(|p| self.mlp(&names::primitive(p.index), 1))
            .collect()
    }

    /// The primitives the learning-based model weighs (`manifest.learning_primitives`, or all).
    fn learning_primitives(&self) -> Result<Vec<Mlp>, LearnError> {
        if self.manifest.learning_primitives.is_empty() {
            return self.primitives();
        }
        self.manifest
            .learning_primitives
            .iter()
            .map(|&p| self.mlp(&names::primitive(self.manifest.primitives[p].index), 1))
            .collect()
    }

    /// The stored playback reference: the follower states of one target-task episode at the
    /// servo rate, `[T × 3J]` row-major, physical units (`None` for a model without one).
    pub fn playback_reference(&self) -> Option<&[f32]> {
        let shape = self.store.shape(names::PLAYBACK_FOLLOWER)?;
        self.store.get(names::PLAYBACK_FOLLOWER, shape).ok()
    }

    /// The stored playback episode's leader states at the servo rate, `[T × 3J]`, physical
    /// units (`None` for a model without them: trained before the replay planner existed).
    pub fn playback_leader(&self) -> Option<&[f32]> {
        let shape = self.store.shape(names::PLAYBACK_LEADER)?;
        self.store.get(names::PLAYBACK_LEADER, shape).ok()
    }

    /// Builds one of the five planners. For [`PlannerKind::Playback`], `trajectory` (a recorded
    /// follower trajectory at the model period, `[len × 3J]`, physical units) overrides the
    /// stored playback reference; with `None` the stored one is used, decimated to the model
    /// period from phase 0.
    pub fn planner(
        &self,
        kind: PlannerKind,
        config: &SamplingConfig,
        trajectory: Option<&[f32]>,
    ) -> Result<Box<dyn Planner>, LearnError> {
        let norm = self.manifest.normaliser.clone();
        let n = self.manifest.primitives.len() * config.samples_per_primitive;
        let (residual, lower) = (self.manifest.residual, self.manifest.lower_target);
        Ok(match kind {
            PlannerKind::Baseline => Box::new(
                BaselinePlanner::new(
                    self.lstm(names::UPPER)?,
                    self.mlp(names::BASELINE_LOWER, 1)?,
                    norm,
                    self.limits(),
                )?
                .with_residual(residual, lower),
            ),
            PlannerKind::Learning => {
                self.check_learning_library()?;
                Box::new(
                    LearningPlanner::new(
                        self.lstm(names::LEARNING_UPPER)?,
                        self.learning_primitives()?,
                        norm,
                        self.limits(),
                    )?
                    .with_residual(residual, lower),
                )
            }
            PlannerKind::Sampling => Box::new(
                SamplingPlanner::sampling(
                    self.lstm(names::UPPER)?,
                    self.primitives()?,
                    self.mlp(names::L_TO_F, n)?,
                    norm,
                    self.limits(),
                    config.clone(),
                )?
                .with_residual(residual, lower)
                .with_residual_l_to_f(self.manifest.residual_l_to_f)
                .with_helper_if(config.helper_thread),
            ),
            PlannerKind::Replay => {
                let rows = self.playback_leader().ok_or(LearnError::Config {
                    field: "planner",
                    value: "replay".into(),
                    reason: "the model stores no recorded leader trajectory (trained before \
                             replay existed): retrain it",
                })?;
                let d = self.manifest.state_dim();
                let leader = decimate(rows, d, self.manifest.decimation, 0);
                Box::new(ReplayPlanner::new(&leader, norm, self.limits())?)
            }
            PlannerKind::Playback => {
                let stored;
                let traj = match trajectory {
                    Some(t) => t,
                    None => {
                        let rows = self.playback_reference().ok_or(LearnError::Config {
                            field: "trajectory",
                            value: "none".into(),
                            reason: "the playback planner needs a recorded follower trajectory \
                                     and the model stores none",
                        })?;
                        let d = self.manifest.state_dim();
                        stored = decimate(rows, d, self.manifest.decimation, 0);
                        &stored
                    }
                };
                Box::new(
                    SamplingPlanner::playback(
                        traj,
                        self.manifest.horizon,
                        self.primitives()?,
                        self.mlp(names::L_TO_F, n)?,
                        norm,
                        self.limits(),
                        config.clone(),
                    )?
                    .with_residual(residual, lower)
                    .with_residual_l_to_f(self.manifest.residual_l_to_f)
                    .with_helper_if(config.helper_thread),
                )
            }
        })
    }
}

/// Refuses a manifest (`file`: a model's or a library's) whose normaliser or command limits do
/// not have 3·J channels for its `(J, joint names)`, or whose joint names are not J.
pub(crate) fn check_channels(
    file: &Path,
    (joints, joint_names): (usize, &[String]),
    normaliser: &crate::normalise::Normaliser,
    (lower, upper): (&[f32], &[f32]),
) -> Result<(), LearnError> {
    let bad = |field: &str, expected: usize, found: usize| LearnError::Mismatch {
        file: file.to_path_buf(),
        field: field.into(),
        expected: expected.to_string(),
        found: found.to_string(),
    };
    let d = 3 * joints;
    for (field, len) in [
        ("normaliser.mean", normaliser.mean.len()),
        ("normaliser.std", normaliser.std.len()),
        ("limits_lower", lower.len()),
        ("limits_upper", upper.len()),
    ] {
        if len != d {
            return Err(bad(field, d, len));
        }
    }
    if joint_names.len() != joints {
        return Err(bad("joint_names", joints, joint_names.len()));
    }
    Ok(())
}

/// Builds an inference MLP from the tensors `{name}.{k}.weight/bias` of `store`.
pub fn build_mlp(
    store: &TensorStore,
    name: &str,
    sizes: &[usize],
    activation: crate::kernels::Activation,
    max_batch: usize,
) -> Result<Mlp, LearnError> {
    let mut layers = Vec::with_capacity(sizes.len());
    for k in 0..sizes.len().saturating_sub(1) {
        let w = store.get(&format!("{name}.{k}.weight"), &[sizes[k], sizes[k + 1]])?;
        let b = store.get(&format!("{name}.{k}.bias"), &[sizes[k + 1]])?;
        layers.push(Dense::new(sizes[k], sizes[k + 1], w.to_vec(), b.to_vec())?);
    }
    Mlp::new(layers, activation, max_batch)
}

/// Builds an inference LSTM stack from the tensors `{name}.lstm.{k}.*` and `{name}.head.*`.
pub fn build_lstm(
    store: &TensorStore,
    name: &str,
    shape: &NetworkShape,
) -> Result<LstmStack, LearnError> {
    let NetworkShape::Lstm {
        inputs,
        hidden,
        layers,
        outputs,
    } = *shape
    else {
        return Err(LearnError::Shape {
            what: format!("{name}: an LSTM shape"),
            expected: 1,
            found: 0,
        });
    };
    let mut stack = Vec::with_capacity(layers);
    for k in 0..layers {
        let n_in = if k == 0 { inputs } else { hidden };
        let p = format!("{name}.lstm.{k}");
        let w_ih = store.get(&format!("{p}.w_ih"), &[n_in, 4 * hidden])?;
        let w_hh = store.get(&format!("{p}.w_hh"), &[hidden, 4 * hidden])?;
        let b = store.get(&format!("{p}.bias"), &[4 * hidden])?;
        stack.push(LstmLayer::new(
            n_in,
            hidden,
            w_ih.to_vec(),
            w_hh.to_vec(),
            b.to_vec(),
        )?);
    }
    let hw = store.get(&format!("{name}.head.weight"), &[hidden, outputs])?;
    let hb = store.get(&format!("{name}.head.bias"), &[outputs])?;
    LstmStack::new(
        stack,
        Dense::new(hidden, outputs, hw.to_vec(), hb.to_vec())?,
    )
}

/// Every `decimation`-th row of `rows` (`[len × dim]`) starting at `phase`: a servo-rate
/// recording brought to the model period.
pub fn decimate(rows: &[f32], dim: usize, decimation: usize, phase: usize) -> Vec<f32> {
    rows.chunks_exact(dim.max(1))
        .skip(phase)
        .step_by(decimation.max(1))
        .flatten()
        .copied()
        .collect()
}
