//! Read-only access to a dataset: its spec, tasks, committed episodes, and each episode's
//! ticks. Never writes; a data file a crash left unlisted is ignored (the next writer
//! adopts it).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::committed::{self, Committed};
use crate::data_file;
use crate::error::DatasetError;
use crate::spec::DatasetSpec;
use crate::stats::FeatureStats;

/// One committed episode as listed in the episodes table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeMeta {
    /// Episode index, 0-based, contiguous.
    pub index: usize,
    /// Task text (the task file's name) the episode demonstrates.
    pub task: String,
    /// Number of ticks.
    pub length: usize,
    /// Outcome label given at commit (e.g. `success`, `failure`).
    pub outcome: String,
}

/// One episode's ticks, row-major: row `k` of `follower` is `follower[k*3J..(k+1)*3J]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The episode's table entry.
    pub meta: EpisodeMeta,
    /// Seconds since the episode start per tick (stored as float32, widened).
    pub timestamps: Vec<f64>,
    /// Follower state F(k) per tick, `[θ (rad) × J, ω (rad/s) × J, τ (N·m) × J]`.
    pub follower: Vec<f32>,
    /// Leader state L(k) per tick, same layout as `follower`.
    pub leader: Vec<f32>,
    /// Follower command per tick, `[θref × J, ωref × J, τref × J, τcomp × J]`.
    pub command: Vec<f32>,
}

/// A dataset opened for reading.
#[derive(Debug, Clone)]
pub struct Dataset {
    root: PathBuf,
    committed: Committed,
    episodes: Vec<EpisodeMeta>,
    stats: Option<BTreeMap<String, FeatureStats>>,
}

impl Dataset {
    /// Opens the dataset at `dir`, checking `meta/info.json`, the tasks and episodes tables
    /// and every listed data file's footer. Refuses a foreign or damaged folder.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, DatasetError> {
        let root = dir.as_ref().to_path_buf();
        let committed = committed::open(&root)?;
        let episodes = committed
            .rows
            .iter()
            .map(|r| EpisodeMeta {
                index: r.index,
                task: committed.tasks[r.task_index].clone(),
                length: r.length,
                outcome: r.outcome.clone(),
            })
            .collect();
        let stats = committed.stats.as_ref().map(|s| s.public());
        Ok(Self {
            root,
            committed,
            episodes,
            stats,
        })
    }

    /// The dataset folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Robot, joint names and tick rate.
    pub fn spec(&self) -> &DatasetSpec {
        &self.committed.spec
    }

    /// Task texts by task index.
    pub fn tasks(&self) -> &[String] {
        &self.committed.tasks
    }

    /// Committed episodes, in index order.
    pub fn episodes(&self) -> &[EpisodeMeta] {
        &self.episodes
    }

    /// Ticks over all committed episodes.
    pub fn total_frames(&self) -> usize {
        self.committed.total_frames()
    }

    /// `meta/stats.json` per feature (LeRobot column names), or `None` if that file is
    /// missing or stale (a crash between commit and stats update; the next writer fixes it).
    pub fn stats(&self) -> Option<&BTreeMap<String, FeatureStats>> {
        self.stats.as_ref()
    }

    /// Episode `episode`'s own statistics per feature, from the episodes table's
    /// `stats/<feature>/<stat>` columns; `None` for an unknown episode or a table written
    /// before those columns existed (the next writer adds them).
    pub fn episode_stats(&self, episode: usize) -> Option<BTreeMap<String, FeatureStats>> {
        self.committed
            .rows
            .get(episode)
            .and_then(|r| r.stats.as_ref())
            .map(|s| s.public())
    }

    /// Path of episode `episode`'s data file.
    pub fn data_path(&self, episode: usize) -> PathBuf {
        committed::data_path(&self.root, episode)
    }

    /// Reads episode `episode`'s ticks, checking the file against the episodes table.
    pub fn load(&self, episode: usize) -> Result<Episode, DatasetError> {
        let (Some(row), Some(meta)) =
            (self.committed.rows.get(episode), self.episodes.get(episode))
        else {
            return Err(DatasetError::NoSuchEpisode {
                episode,
                count: self.episodes.len(),
            });
        };
        let path = self.data_path(episode);
        let file = data_file::read(&path, self.committed.spec.joints())?;
        let p = file.placement;
        let checks = [
            ("episode_index", p.episode, row.index),
            ("task_index", p.task_index, row.task_index),
            ("index", p.from_index, row.from_index),
            ("num_rows", file.columns.len(), row.length),
        ];
        for (field, found, want) in checks {
            if found != want {
                return Err(DatasetError::invalid(
                    &path,
                    field,
                    format!("{found}, but the episodes table says {want}"),
                ));
            }
        }
        let c = file.columns;
        Ok(Episode {
            meta: meta.clone(),
            timestamps: c.timestamps.iter().map(|&t| f64::from(t)).collect(),
            follower: c.follower,
            leader: c.leader,
            command: c.command,
        })
    }
}
