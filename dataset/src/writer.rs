//! Recording: [`DatasetWriter`] creates or reopens a dataset folder (one writer at a time),
//! [`EpisodeWriter`] buffers one episode's ticks in memory and commits it atomically.
//!
//! Commit order: data file (temp + fsync + rename) → `meta/tasks.parquet` if the task is
//! new → episodes table (the commit point) → `meta/stats.json` → `meta/info.json`, each by
//! temp + fsync + rename. A `kill -9` before the data rename loses only that episode; one
//! between the data rename and the episodes table leaves an unlisted data file, which the
//! next [`DatasetWriter::create_or_open`] adopts after checking it (see `recovery.rs`).

use std::fs::{self, File, TryLockError};
use std::io::{ErrorKind, Write};
use std::path::{Path, PathBuf};

use crate::atomic::write_bytes_atomic;
use crate::committed::{self, data_path, read_info_bytes};
use crate::data_file::{self, Columns, Placement};
use crate::error::DatasetError;
use crate::layout::{
    COMMAND_QUANTITIES, EPISODES_PATH, INFO_PATH, STATE_QUANTITIES, STATS_PATH, TASKS_PATH,
};
use crate::meta::{self, EpisodeRow};
use crate::recovery;
use crate::spec::{info_json, DatasetSpec, Totals};
use crate::stats::Stats;

/// Environment variable (test hook): when set, `commit` prints [`TEST_PAUSE_MARKER`] on
/// stdout right after the data file is renamed into place and then sleeps forever, so a
/// test can `kill -9` the process exactly between the data rename and the meta update.
pub const TEST_PAUSE_ENV: &str = "HPM_DATASET_TEST_PAUSE_AFTER_DATA_RENAME";
/// The line printed when [`TEST_PAUSE_ENV`] pauses a commit.
pub const TEST_PAUSE_MARKER: &str = "hpm-dataset: paused after data rename";

/// One servo tick to record. Slices are borrowed so the control loop need not allocate.
#[derive(Debug, Clone, Copy)]
pub struct Tick<'a> {
    /// Seconds since the episode start; strictly increasing within an episode. Stored as
    /// float32 (LeRobot's dtype), exact to ~1 µs below 8 s and ~60 µs at 1000 s.
    pub timestamp: f64,
    /// Follower state F(k): θ (rad) × J, ω (rad/s) × J, τ (N·m) × J.
    pub follower: &'a [f32],
    /// Leader state L(k), same layout as `follower`.
    pub leader: &'a [f32],
    /// Follower command: θref × J, ωref × J, τref × J, compensation torque τcomp × J.
    pub command: &'a [f32],
}

/// Appends episodes to one dataset folder. Holds an exclusive lock on the folder while alive.
#[derive(Debug)]
pub struct DatasetWriter {
    pub(crate) root: PathBuf,
    pub(crate) spec: DatasetSpec,
    pub(crate) tasks: Vec<String>,
    pub(crate) rows: Vec<EpisodeRow>,
    pub(crate) stats: Stats,
    _lock: File,
}

impl DatasetWriter {
    /// Creates a dataset in `dir` (missing or empty folder) or reopens one recorded with the
    /// same `spec` to append to it. Refuses, changing nothing, a non-empty folder without
    /// `meta/info.json`, a foreign or damaged dataset, or one of another robot, joint set or
    /// rate. On reopen it removes its own leftover temporary files, adopts a data file a crash
    /// left unlisted (after checking it) and brings `info.json`/`stats.json` up to date.
    pub fn create_or_open(dir: impl AsRef<Path>, spec: &DatasetSpec) -> Result<Self, DatasetError> {
        spec.validate()?;
        let root = dir.as_ref().to_path_buf();
        match fs::metadata(&root) {
            Ok(m) if !m.is_dir() => {
                return Err(DatasetError::Foreign {
                    path: root,
                    reason: "not a folder".into(),
                })
            }
            Ok(_) => {}
            Err(e) if e.kind() == ErrorKind::NotFound => {
                fs::create_dir_all(&root).map_err(|e| DatasetError::io(&root, e))?;
            }
            Err(e) => return Err(DatasetError::io(root, e)),
        }
        let lock = lock_folder(&root)?;
        if read_info_bytes(&root)?.is_none() {
            let mut entries = fs::read_dir(&root).map_err(|e| DatasetError::io(&root, e))?;
            if let Some(entry) = entries.next() {
                let entry = entry.map_err(|e| DatasetError::io(&root, e))?;
                return Err(DatasetError::Foreign {
                    path: root,
                    reason: format!(
                        "no {INFO_PATH} and the folder is not empty (it has {:?})",
                        entry.file_name()
                    ),
                });
            }
            create_empty(&root, spec)?;
        }
        // Another robot, joint set or rate is named as such before any table is parsed
        // against the spec in info.json.
        if let Some(info) = read_info_bytes(&root)? {
            let info_path = root.join(INFO_PATH);
            let (found, _) = crate::spec::parse_info(&info_path, &info)?;
            check_same_spec(&info_path, &found, spec)?;
        }
        let committed = committed::open(&root)?;
        let stats_current = committed.stats.is_some();
        let info_totals = committed.info_totals;
        let mut writer = Self {
            stats: committed
                .stats
                .clone()
                .unwrap_or_else(|| Stats::empty(spec.joints())),
            root,
            spec: committed.spec,
            tasks: committed.tasks,
            rows: committed.rows,
            _lock: lock,
        };
        recovery::recover(&mut writer, stats_current, info_totals)?;
        Ok(writer)
    }

    /// The dataset folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Robot, joints and rate of the dataset.
    pub fn spec(&self) -> &DatasetSpec {
        &self.spec
    }

    /// Committed episodes so far (the next commit gets this index).
    pub fn episode_count(&self) -> usize {
        self.rows.len()
    }

    /// Committed ticks so far.
    pub fn total_frames(&self) -> usize {
        self.rows.last().map_or(0, |r| r.from_index + r.length)
    }

    /// Task texts by task index.
    pub fn tasks(&self) -> &[String] {
        &self.tasks
    }

    /// Starts an episode demonstrating `task` (e.g. the task file's name). Ticks stay in
    /// memory until [`EpisodeWriter::commit`]; dropping the episode discards it.
    pub fn begin_episode(&mut self, task: &str) -> EpisodeWriter<'_> {
        let j = self.spec.joints();
        let hint = (self.spec.fps as usize).saturating_mul(10).min(1 << 20);
        EpisodeWriter {
            task: task.to_string(),
            columns: Columns {
                timestamps: Vec::with_capacity(hint),
                follower: Vec::with_capacity(hint * 3 * j),
                leader: Vec::with_capacity(hint * 3 * j),
                command: Vec::with_capacity(hint * 4 * j),
            },
            last_timestamp: None,
            writer: self,
        }
    }

    /// `meta/info.json` totals for the current state.
    pub(crate) fn totals(&self) -> Totals {
        Totals {
            episodes: self.rows.len() as u64,
            frames: self.total_frames() as u64,
            tasks: self.tasks.len() as u64,
        }
    }

    /// Rewrites the meta files after `rows`/`tasks`/`stats` changed, in commit order.
    pub(crate) fn write_meta(&self, tasks_changed: bool) -> Result<(), DatasetError> {
        if tasks_changed {
            meta::write_tasks(&self.root.join(TASKS_PATH), &self.tasks)?;
        }
        meta::write_episodes(
            &self.root.join(EPISODES_PATH),
            &self.rows,
            &self.tasks,
            self.spec.joints(),
        )?;
        self.write_derived()
    }

    /// Rewrites `meta/stats.json` and `meta/info.json`.
    pub(crate) fn write_derived(&self) -> Result<(), DatasetError> {
        write_bytes_atomic(&self.root.join(STATS_PATH), self.stats.to_json().as_bytes())?;
        write_bytes_atomic(
            &self.root.join(INFO_PATH),
            info_json(&self.spec, self.totals()).as_bytes(),
        )
    }

    /// Commits one episode's columns; returns its index.
    fn commit_columns(
        &mut self,
        task: &str,
        outcome: &str,
        columns: &Columns,
    ) -> Result<usize, DatasetError> {
        let episode = self.rows.len();
        let known = self.tasks.iter().position(|t| t == task);
        let placement = Placement {
            episode,
            task_index: known.unwrap_or(self.tasks.len()),
            from_index: self.total_frames(),
        };
        let path = data_path(&self.root, episode);
        data_file::write(&path, self.spec.joints(), placement, task, outcome, columns)?;
        if std::env::var_os(TEST_PAUSE_ENV).is_some() {
            let mut out = std::io::stdout();
            let _ = writeln!(out, "{TEST_PAUSE_MARKER}");
            let _ = out.flush();
            loop {
                std::thread::sleep(std::time::Duration::from_secs(3600));
            }
        }
        if known.is_none() {
            self.tasks.push(task.to_string());
        }
        let episode_stats = Stats::of_episode(self.spec.joints(), columns, placement);
        self.rows.push(EpisodeRow {
            index: episode,
            task_index: placement.task_index,
            length: columns.len(),
            from_index: placement.from_index,
            outcome: outcome.to_string(),
            stats: Some(episode_stats.clone()),
        });
        let tables = (|| {
            if known.is_none() {
                meta::write_tasks(&self.root.join(TASKS_PATH), &self.tasks)?;
            }
            meta::write_episodes(
                &self.root.join(EPISODES_PATH),
                &self.rows,
                &self.tasks,
                self.spec.joints(),
            )
        })();
        if let Err(e) = tables {
            // Not committed: undo in memory and remove the data file so no later open adopts
            // an episode the recorder was told had failed. (A new task row, if written, is
            // harmless: unused tasks are allowed.)
            self.rows.pop();
            if known.is_none() {
                self.tasks.pop();
            }
            let _ = fs::remove_file(&path);
            return Err(e);
        }
        // Committed. A failure below leaves stats/info stale; the next open repairs them.
        self.stats.merge(&episode_stats);
        self.write_derived()?;
        Ok(episode)
    }
}

/// An episode being recorded; see [`DatasetWriter::begin_episode`].
#[derive(Debug)]
pub struct EpisodeWriter<'w> {
    writer: &'w mut DatasetWriter,
    task: String,
    columns: Columns,
    last_timestamp: Option<f64>,
}

impl EpisodeWriter<'_> {
    /// Appends one tick after checking slice lengths (3J, 3J, 4J), that every value is
    /// finite, and that the timestamp is after the previous one. A refused tick is not
    /// recorded; the episode so far is kept.
    pub fn push(&mut self, tick: &Tick) -> Result<(), DatasetError> {
        let spec = &self.writer.spec;
        let j = spec.joints();
        let k = self.columns.len();
        let bad = |field: String, problem: String| DatasetError::BadTick {
            tick: k,
            field,
            problem,
        };
        let t32 = tick.timestamp as f32;
        if !tick.timestamp.is_finite() || !t32.is_finite() {
            return Err(bad(
                "timestamp".into(),
                format!("{} is not finite", tick.timestamp),
            ));
        }
        if let Some(last) = self.last_timestamp {
            if tick.timestamp <= last {
                return Err(bad(
                    "timestamp".into(),
                    format!("{} is not after the previous tick's {last}", tick.timestamp),
                ));
            }
        }
        for (field, values, quantities) in [
            ("follower", tick.follower, &STATE_QUANTITIES[..]),
            ("leader", tick.leader, &STATE_QUANTITIES[..]),
            ("command", tick.command, &COMMAND_QUANTITIES[..]),
        ] {
            let want = quantities.len() * j;
            if values.len() != want {
                return Err(bad(
                    field.into(),
                    format!(
                        "{} values, expected {want} ({} × {j} joints)",
                        values.len(),
                        quantities.len()
                    ),
                ));
            }
            if let Some(at) = values.iter().position(|v| !v.is_finite()) {
                let name = &spec.block_names(quantities)[at];
                return Err(bad(
                    format!("{field}[{at}] ({name})"),
                    format!("{} is not finite", values[at]),
                ));
            }
        }
        self.columns.timestamps.push(t32);
        self.columns.follower.extend_from_slice(tick.follower);
        self.columns.leader.extend_from_slice(tick.leader);
        self.columns.command.extend_from_slice(tick.command);
        self.last_timestamp = Some(tick.timestamp);
        Ok(())
    }

    /// Ticks pushed so far.
    pub fn len(&self) -> usize {
        self.columns.len()
    }

    /// Whether no tick was pushed yet.
    pub fn is_empty(&self) -> bool {
        self.columns.len() == 0
    }

    /// The task this episode demonstrates.
    pub fn task(&self) -> &str {
        &self.task
    }

    /// Writes the episode durably and returns its index. `outcome` is a short label
    /// (e.g. `success`). Refuses an empty episode, task or outcome. An error returned after
    /// the episodes table was written (only `stats.json`/`info.json` failed) still leaves the
    /// episode committed; the next open repairs those files.
    pub fn commit(self, outcome: &str) -> Result<usize, DatasetError> {
        let bad = |field: &str, problem: String| DatasetError::BadEpisode {
            field: field.into(),
            problem,
        };
        if self.columns.len() == 0 {
            return Err(bad("ticks", "no tick pushed".into()));
        }
        for (field, text) in [("task", &self.task[..]), ("outcome", outcome)] {
            if text.trim().is_empty() || text.chars().any(char::is_control) || text.len() > 4096 {
                return Err(bad(
                    field,
                    format!("{text:?} is empty, too long or has control characters"),
                ));
            }
        }
        self.writer
            .commit_columns(&self.task, outcome, &self.columns)
    }

    /// Drops the episode without writing anything (same as dropping the value).
    pub fn discard(self) {}
}

/// Takes the exclusive writer lock on the dataset folder itself (released by the OS when
/// the process dies, so a `kill -9` never leaves a stale lock).
fn lock_folder(root: &Path) -> Result<File, DatasetError> {
    let handle = File::open(root).map_err(|e| DatasetError::io(root, e))?;
    match handle.try_lock() {
        Ok(()) => Ok(handle),
        Err(TryLockError::WouldBlock) => Err(DatasetError::Locked { path: root.into() }),
        Err(TryLockError::Error(e)) => Err(DatasetError::io(root, e)),
    }
}

/// Writes the meta files of an empty dataset; `info.json` last, so a folder without it
/// was never a complete dataset.
fn create_empty(root: &Path, spec: &DatasetSpec) -> Result<(), DatasetError> {
    meta::write_tasks(&root.join(TASKS_PATH), &[])?;
    meta::write_episodes(&root.join(EPISODES_PATH), &[], &[], spec.joints())?;
    write_bytes_atomic(
        &root.join(STATS_PATH),
        Stats::empty(spec.joints()).to_json().as_bytes(),
    )?;
    write_bytes_atomic(
        &root.join(INFO_PATH),
        info_json(spec, Totals::default()).as_bytes(),
    )
}

/// Refuses to append with a spec other than the dataset's.
fn check_same_spec(
    info: &Path,
    found: &DatasetSpec,
    wanted: &DatasetSpec,
) -> Result<(), DatasetError> {
    let mismatch = |field: &str, found: String, expected: String| DatasetError::SpecMismatch {
        path: info.into(),
        field: field.into(),
        found,
        expected,
    };
    if found.robot != wanted.robot {
        return Err(mismatch(
            "robot_type",
            format!("{:?}", found.robot),
            format!("{:?}", wanted.robot),
        ));
    }
    if found.fps != wanted.fps {
        return Err(mismatch(
            "fps",
            found.fps.to_string(),
            wanted.fps.to_string(),
        ));
    }
    if found.joint_names != wanted.joint_names {
        return Err(mismatch(
            "joint names",
            format!("{} joints {:?}", found.joints(), found.joint_names),
            format!("{} joints {:?}", wanted.joints(), wanted.joint_names),
        ));
    }
    Ok(())
}
