//! Reading the committed state of a dataset folder, shared by the reader and the writer:
//! `meta/info.json` → spec, the episodes table (the commit record) → episodes, the tasks
//! table, a footer check of every listed data file, and `meta/stats.json` if it is current.

use std::fs::{self, File};
use std::io::ErrorKind;
use std::path::{Path, PathBuf};

use crate::data_file;
use crate::error::DatasetError;
use crate::layout::{data_file as data_rel, EPISODES_PATH, INFO_PATH, STATS_PATH, TASKS_PATH};
use crate::meta::{self, EpisodeRow};
use crate::spec::{parse_info, DatasetSpec, Totals};
use crate::stats::Stats;

/// What a dataset folder holds once committed.
#[derive(Debug, Clone)]
pub(crate) struct Committed {
    /// Robot, joints and rate, from `meta/info.json`.
    pub spec: DatasetSpec,
    /// Totals as `meta/info.json` states them (may lag the episodes table by a crash).
    pub info_totals: Totals,
    /// Task texts by task index.
    pub tasks: Vec<String>,
    /// Committed episodes, in order.
    pub rows: Vec<EpisodeRow>,
    /// `meta/stats.json` if it parses and covers exactly the committed ticks.
    pub stats: Option<Stats>,
}

impl Committed {
    /// Ticks over all committed episodes.
    pub fn total_frames(&self) -> usize {
        self.rows.last().map_or(0, |r| r.from_index + r.length)
    }
}

/// Reads `root/meta/info.json`, or `None` when the file does not exist.
pub(crate) fn read_info_bytes(root: &Path) -> Result<Option<Vec<u8>>, DatasetError> {
    let path = root.join(INFO_PATH);
    match fs::read(&path) {
        Ok(bytes) => Ok(Some(bytes)),
        Err(e) if e.kind() == ErrorKind::NotFound => Ok(None),
        Err(e) => Err(DatasetError::io(path, e)),
    }
}

/// Opens and checks the committed state of the dataset at `root` without changing anything.
pub(crate) fn open(root: &Path) -> Result<Committed, DatasetError> {
    let meta = fs::metadata(root).map_err(|e| DatasetError::io(root, e))?;
    if !meta.is_dir() {
        return Err(DatasetError::Foreign {
            path: root.into(),
            reason: "not a folder".into(),
        });
    }
    let info_path = root.join(INFO_PATH);
    let Some(info) = read_info_bytes(root)? else {
        return Err(DatasetError::Foreign {
            path: root.into(),
            reason: format!("no {INFO_PATH}"),
        });
    };
    let (spec, info_totals) = parse_info(&info_path, &info)?;

    // Episodes table before tasks: a writer adds a task before the episode that uses it.
    let episodes_path = root.join(EPISODES_PATH);
    let episodes_file =
        File::open(&episodes_path).map_err(|e| DatasetError::io(&episodes_path, e))?;
    let tasks = meta::read_tasks(&root.join(TASKS_PATH))?;
    let rows = meta::read_episodes(&episodes_path, episodes_file, &tasks, spec.joints())?;

    if info_totals.episodes > rows.len() as u64 {
        return Err(DatasetError::invalid(
            info_path,
            "total_episodes",
            format!(
                "{} but {EPISODES_PATH} lists {} episodes",
                info_totals.episodes,
                rows.len()
            ),
        ));
    }
    for row in &rows {
        let path = data_path(root, row.index);
        if !path.is_file() {
            return Err(DatasetError::invalid(
                path,
                "(file)",
                format!("missing, but {EPISODES_PATH} lists episode {}", row.index),
            ));
        }
        let found = data_file::row_count(&path)?;
        if found != row.length {
            return Err(DatasetError::invalid(
                path,
                "num_rows",
                format!("{found}, but {EPISODES_PATH} says length {}", row.length),
            ));
        }
    }
    let mut committed = Committed {
        spec,
        info_totals,
        tasks,
        rows,
        stats: None,
    };
    let stats_path = root.join(STATS_PATH);
    committed.stats = fs::read(&stats_path)
        .ok()
        .and_then(|text| Stats::from_json(&stats_path, &text, committed.spec.joints()).ok())
        .filter(|s| s.count() == committed.total_frames() as u64);
    Ok(committed)
}

/// Absolute path of episode `episode`'s data file.
pub(crate) fn data_path(root: &Path, episode: usize) -> PathBuf {
    root.join(data_rel(episode))
}
