//! The model manifest (`manifest.json`): everything needed to rebuild and check the networks.

use crate::kernels::Activation;
use crate::normalise::Normaliser;
use serde::{Deserialize, Serialize};

/// Manifest format version written by this crate.
pub const FORMAT_VERSION: u32 = 1;

/// Shape of one stored network.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum NetworkShape {
    /// Dense layers `sizes[0] → sizes[1] → …`; tensors `{name}.{k}.weight [in, out]`,
    /// `{name}.{k}.bias [out]`.
    Mlp {
        /// Widths from input to output.
        sizes: Vec<usize>,
    },
    /// Stacked LSTM with a dense head; tensors `{name}.lstm.{k}.w_ih [in, 4H]`,
    /// `{name}.lstm.{k}.w_hh [H, 4H]`, `{name}.lstm.{k}.bias [4H]` (gates i, f, g, o),
    /// `{name}.head.weight [H, out]`, `{name}.head.bias [out]`.
    Lstm {
        /// Inputs per step.
        inputs: usize,
        /// Hidden size H of every layer.
        hidden: usize,
        /// Number of stacked layers.
        layers: usize,
        /// Head outputs.
        outputs: usize,
    },
}

/// One stored network: a name (tensor prefix) and its shape.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetworkEntry {
    /// Tensor-name prefix, e.g. `upper`, `primitive.3`.
    pub name: String,
    /// Layer sizes.
    pub shape: NetworkShape,
}

/// One motion primitive: the slice of a demonstration its lower MLP was trained on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PrimitiveSegment {
    /// Index in the primitive table (and network `primitive.{index}`).
    pub index: usize,
    /// Episode index in the dataset.
    pub episode: usize,
    /// First servo tick (inclusive).
    pub start: usize,
    /// Last servo tick (exclusive).
    pub end: usize,
}

/// Which data the model was trained on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct DatasetInfo {
    /// Content hash of the dataset (as reported by the caller, e.g. the dataset crate).
    pub hash: String,
    /// Episodes used.
    pub episodes: Vec<usize>,
    /// Episodes held out for validation.
    pub validation_episodes: Vec<usize>,
    /// Servo ticks in the training episodes.
    pub frames: usize,
}

/// Which episodes served which role in training (episode indices of the dataset).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct EpisodeRoles {
    /// Target-task episodes: upper LSTM, baseline lower MLP, learning-based upper LSTM.
    pub target: Vec<usize>,
    /// Primitive episodes, cut into the primitive table's segments.
    pub primitive: Vec<usize>,
    /// Tasks of the primitive episodes, sorted.
    pub primitive_tasks: Vec<String>,
    /// Episode whose follower trajectory is stored as the playback reference.
    pub playback: Option<usize>,
}

/// The primitive library a task model was trained on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LibraryRef {
    /// Its folder, relative to the model folder (or absolute).
    pub path: String,
    /// Its content hash when the model was trained ([`crate::model::Library::hash`]).
    pub hash: String,
}

/// `manifest.json` of a model directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`FORMAT_VERSION`] when written.
    pub format_version: u32,
    /// Robot name from the dataset (the robot description's name).
    pub robot: String,
    /// Active joint count J.
    pub joints: usize,
    /// Joint names, in state order.
    pub joint_names: Vec<String>,
    /// Servo rate of the recordings, Hz.
    pub servo_rate_hz: f64,
    /// Servo ticks per model update.
    pub decimation: usize,
    /// Upper-layer prediction horizon n (model steps).
    pub horizon: usize,
    /// Hidden-layer activation of every MLP.
    pub activation: Activation,
    /// Normalisation applied to leader and follower states.
    pub normaliser: Normaliser,
    /// Lower command limit per channel, physical units.
    pub limits_lower: Vec<f32>,
    /// Upper command limit per channel, physical units.
    pub limits_upper: Vec<f32>,
    /// Stored networks.
    pub networks: Vec<NetworkEntry>,
    /// Primitive table.
    pub primitives: Vec<PrimitiveSegment>,
    /// Primitive-table indices the learning-based model weighs, ascending (empty: all); its
    /// proportions are reported in this order.
    #[serde(default)]
    pub learning_primitives: Vec<usize>,
    /// Task the model was trained for (empty: every episode served every role).
    #[serde(default)]
    pub target_task: String,
    /// Episodes of each training role.
    #[serde(default)]
    pub roles: EpisodeRoles,
    /// Whether the upper LSTM predicts changes from the present follower state `F(k)`
    /// (`F(k+s) − F(k)`, normalised) rather than the states: "no change" is then its zero
    /// output, which it must beat. `false` for models from before.
    #[serde(default)]
    pub residual: bool,
    /// Whether the L-to-F MLP predicts `F(k+1) − F(k)` rather than `F(k+1)`.
    #[serde(default)]
    pub residual_l_to_f: bool,
    /// What the lower MLPs (baseline, primitives) predict: the leader state (models from
    /// before), its change from `F(k)`, or its lead over the plan's `F̂(k+1)`.
    #[serde(default)]
    pub lower_target: crate::lower_target::LowerTarget,
    /// Model steps of the windows the upper LSTMs were trained on, each from the zero state;
    /// they run the same way, over the last this many states at every update (see
    /// [`crate::kernels::LstmStack::windowed`]). 0: trained on whole episodes, run statefully.
    #[serde(default)]
    pub upper_window: usize,
    /// The upper LSTMs were trained on their own predictions, anchored to the recording
    /// every this many model steps, and run the same way (see
    /// [`crate::kernels::LstmStack::rollout`]). 0: trained and run on the follower state.
    #[serde(default)]
    pub upper_rollout: usize,
    /// Between those anchors, the fraction of the way from the LSTM's own predicted state to
    /// the follower state it moves at every step (0: none).
    #[serde(default)]
    pub upper_rollout_pull: f32,
    /// How the upper LSTMs of a model trained on their own predictions run: they read the
    /// follower state at the first step and every this many model steps after, in between
    /// they feed themselves their plan. 0: at the first step only. Missing (models from
    /// before): every `upper_rollout` steps, as they were trained.
    #[serde(default)]
    pub upper_run_anchor: Option<usize>,
    /// Per joint, the fastest leader speed in the demonstrations, rad/s (empty for models
    /// from before): the host limits a planner's reference speed by a margin over it.
    #[serde(default)]
    pub demonstrated_speed: Vec<f32>,
    /// The primitive library holding the model's primitives and L-to-F MLP (`None`: they are
    /// stored in the model's own weights, as in models from before libraries). The model's
    /// `primitives` table is then a copy of the library's at training time; loading replaces
    /// it with the library's present one.
    #[serde(default)]
    pub primitive_library: Option<LibraryRef>,
    /// Training data.
    pub dataset: DatasetInfo,
    /// The training configuration, as JSON.
    pub training: serde_json::Value,
}

impl Manifest {
    /// State channels 3·J.
    pub fn state_dim(&self) -> usize {
        3 * self.joints
    }

    /// Model period in seconds.
    pub fn model_period_s(&self) -> f64 {
        self.decimation as f64 / self.servo_rate_hz
    }

    /// The entry named `name`.
    pub fn network(&self, name: &str) -> Option<&NetworkEntry> {
        self.networks.iter().find(|n| n.name == name)
    }
}

/// The anchor period an upper LSTM runs with ([`crate::kernels::LstmStack::rollout`]'s
/// `every`), from the rollout period it was trained with (`upper_rollout`) and the manifest's
/// `upper_run_anchor`: as trained when it was teacher-forced (`≤ 1`) or no run anchor is
/// stored, [`crate::kernels::FIRST_INPUT_ONLY`] for `Some(0)`.
pub fn upper_anchor_period(trained: usize, run_anchor: Option<usize>) -> usize {
    match run_anchor {
        _ if trained <= 1 => trained,
        None => trained,
        Some(0) => crate::kernels::FIRST_INPUT_ONLY,
        Some(every) => every,
    }
}
