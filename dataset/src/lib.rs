//! HPM demonstration datasets in the [LeRobotDataset v3.0] layout, written so a crash
//! loses at most the episode being recorded.
//!
//! ```text
//! <dataset>/meta/info.json                        codebase_version "v3.0", robot_type, fps, features
//! <dataset>/meta/stats.json                       per feature: min, max, mean, std, count,
//!                                                 q01, q10, q50, q90, q99
//! <dataset>/meta/tasks.parquet                    task_index, task
//! <dataset>/meta/episodes/chunk-000/file-000.parquet   one row per committed episode, with
//!                                                 its statistics (stats/<feature>/<stat>)
//! <dataset>/data/chunk-CCC/file-FFF.parquet       one file per episode (episode = 1000·C + F)
//! ```
//!
//! Each data file row is one servo tick: `timestamp`, `frame_index`, `episode_index`,
//! `index`, `task_index`, `observation.state` (follower θ, ω, τ), `action` (leader θ, ω, τ)
//! and `observation.command` (follower references and compensation torque).
//!
//! * Record: [`DatasetWriter::create_or_open`] → [`DatasetWriter::begin_episode`] →
//!   [`EpisodeWriter::push`] per tick → [`EpisodeWriter::commit`].
//! * Read: [`Dataset::open`] → [`Dataset::episodes`] → [`Dataset::load`].
//! * Identify: [`dataset_hash`].
//!
//! Every Parquet file is Snappy-compressed (LeRobot's codec). Every file is written to a
//! temporary sibling, fsynced and renamed; the episodes table is
//! the commit record. See `docs/dataset.md` for the crash analysis.
//!
//! [LeRobotDataset v3.0]: https://huggingface.co/docs/lerobot/lerobot-dataset-v3
#![deny(missing_docs)]

mod atomic;
mod committed;
mod data_file;
mod error;
mod hash;
pub mod layout;
mod meta;
mod reader;
mod recovery;
mod spec;
mod stats;
mod writer;

pub use error::DatasetError;
pub use hash::dataset_hash;
pub use reader::{Dataset, Episode, EpisodeMeta};
pub use spec::DatasetSpec;
pub use stats::{FeatureStats, QUANTILES};
pub use writer::{DatasetWriter, EpisodeWriter, Tick, TEST_PAUSE_ENV, TEST_PAUSE_MARKER};
