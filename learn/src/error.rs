//! Typed errors of the learning crate.

use std::path::PathBuf;

/// Everything that can go wrong while loading, training or building a planner.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder involved.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A JSON file could not be parsed or written.
    #[error("{path}: invalid JSON: {source}")]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// The parser's error.
        source: serde_json::Error,
    },
    /// The weights file could not be parsed or written.
    #[error("{path}: invalid safetensors file: {message}")]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// What the safetensors reader said.
        message: String,
    },
    /// A stored model does not fit what the caller (or the file itself) says it must be.
    #[error("{file}: field `{field}` is {found}, expected {expected}")]
    Mismatch {
        /// The file holding the wrong value.
        file: PathBuf,
        /// The field (or tensor name) that is wrong.
        field: String,
        /// What was expected.
        expected: String,
        /// What was found.
        found: String,
    },
    /// A learning-based model was given a primitive library other than the one it was
    /// trained with (its proportion head has one output per primitive of that library).
    #[error(
        "{model}: the learning-based model was trained with primitive library {trained}, but \
         {library} is {found} (primitives added or removed since): its proportion head is sized \
         to the library it was trained with; run it on that library, retrain it with \
         `hpm train --primitives`, or use the sampling- or playback-based planner, which run \
         on an edited library"
    )]
    LibraryChanged {
        /// The model's manifest.
        model: PathBuf,
        /// The library folder given.
        library: PathBuf,
        /// The hash the model was trained with.
        trained: String,
        /// The library's hash now.
        found: String,
    },
    /// A configuration value is out of its valid range.
    #[error("configuration field `{field}` = {value}: {reason}")]
    Config {
        /// The configuration field.
        field: &'static str,
        /// The offending value, printed.
        value: String,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// Arrays handed to a constructor have inconsistent lengths.
    #[error("{what}: length {found}, expected {expected}")]
    Shape {
        /// Which array.
        what: String,
        /// Expected length.
        expected: usize,
        /// Found length.
        found: usize,
    },
    /// The training data cannot be used (too short, empty, non-finite...).
    #[error("dataset: {0}")]
    Data(String),
    /// Training failed (for example the loss became non-finite).
    #[error("training: {0}")]
    Training(String),
}

impl LearnError {
    /// Builds an [`LearnError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}

/// Why one planner update could not produce a command (no allocation: `Copy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    /// The follower slice or the output slice does not have 3·J elements.
    #[error("state slice has {found} elements, the model expects {expected}")]
    WrongLength {
        /// Elements the model expects (3·J).
        expected: usize,
        /// Elements handed in.
        found: usize,
    },
    /// The follower state contains NaN or infinity; the output holds the last command.
    #[error("follower state is not finite")]
    NonFiniteInput,
}
