//! What a reopening writer does about a crash: remove its own temporary files, adopt a data
//! file that was renamed into place but never listed (crash between the data rename and the
//! episodes-table update), and rewrite `stats.json`/`info.json` if they lag the table. A
//! table written before per-episode statistics gets them, computed from its data files.
//!
//! Decision: the unlisted file is **adopted**, not ignored. It was fsynced before its rename,
//! so it is complete, and it carries its task and outcome in Parquet key-value metadata; LeRobot
//! loads every `data/*/*.parquet`, so leaving it unlisted would misalign its index. It is
//! adopted only if it is exactly the next episode (file number, `episode_index`, first
//! `index`, `task_index` all consistent, every value finite); otherwise the folder is refused
//! and nothing is changed. Any other unlisted Parquet file under `data/` is refused as well.

use std::fs;
use std::io::ErrorKind;
use std::path::{Path, PathBuf};

use crate::data_file::{self, Placement};
use crate::error::DatasetError;
use crate::layout::{episode_of_data_file, DATA_DIR, TEMP_SUFFIX};
use crate::meta::EpisodeRow;
use crate::spec::Totals;
use crate::stats::Stats;
use crate::writer::DatasetWriter;

/// Brings a freshly opened writer's folder to a clean committed state (see module docs).
/// `stats_current`: `meta/stats.json` covered exactly the listed episodes;
/// `info_totals`: the totals `meta/info.json` stated.
pub(crate) fn recover(
    writer: &mut DatasetWriter,
    stats_current: bool,
    info_totals: Totals,
) -> Result<(), DatasetError> {
    let orphan = find_unlisted(&writer.root, writer.rows.len())?;
    let joints = writer.spec.joints();
    // Check the orphan before touching anything, so a refused folder stays as it was.
    let adopted = match &orphan {
        Some(path) => Some(check_orphan(writer, path)?),
        None => None,
    };
    remove_temp_files(&writer.root)?;
    // An episodes table written before per-episode statistics: compute them from the data.
    let mut table_stale = false;
    for row in writer.rows.iter_mut().filter(|r| r.stats.is_none()) {
        let path = crate::committed::data_path(&writer.root, row.index);
        let file = data_file::read(&path, joints)?;
        let placement = Placement {
            episode: row.index,
            task_index: row.task_index,
            from_index: row.from_index,
        };
        row.stats = Some(Stats::of_episode(joints, &file.columns, placement));
        table_stale = true;
    }
    if !stats_current || table_stale {
        writer.stats = Stats::empty(joints);
        for stats in writer.rows.iter().filter_map(|r| r.stats.as_ref()) {
            writer.stats.merge(stats);
        }
    }
    match adopted {
        Some((file, task, outcome)) => {
            let new_task = file.placement.task_index == writer.tasks.len();
            if new_task {
                writer.tasks.push(task);
            }
            let stats = Stats::of_episode(joints, &file.columns, file.placement);
            writer.stats.merge(&stats);
            writer.rows.push(EpisodeRow {
                index: file.placement.episode,
                task_index: file.placement.task_index,
                length: file.columns.len(),
                from_index: file.placement.from_index,
                outcome,
                stats: Some(stats),
            });
            writer.write_meta(new_task)
        }
        None if table_stale => writer.write_meta(false),
        None if !stats_current || info_totals != writer.totals() => writer.write_derived(),
        None => Ok(()),
    }
}

/// The unlisted data file of episode `committed` if there is one; refuses any other
/// Parquet file under `data/` that the episodes table does not list.
fn find_unlisted(root: &Path, committed: usize) -> Result<Option<PathBuf>, DatasetError> {
    let data = root.join(DATA_DIR);
    let chunks = match fs::read_dir(&data) {
        Ok(c) => c,
        Err(e) if e.kind() == ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(DatasetError::io(data, e)),
    };
    let mut orphan = None;
    for chunk in chunks {
        let chunk = chunk.map_err(|e| DatasetError::io(&data, e))?;
        let chunk_path = chunk.path();
        if !chunk_path.is_dir() {
            continue;
        }
        let chunk_name = chunk.file_name().to_string_lossy().into_owned();
        for file in fs::read_dir(&chunk_path).map_err(|e| DatasetError::io(&chunk_path, e))? {
            let file = file.map_err(|e| DatasetError::io(&chunk_path, e))?;
            let name = file.file_name().to_string_lossy().into_owned();
            if !name.ends_with(".parquet") {
                continue;
            }
            let path = file.path();
            match episode_of_data_file(&chunk_name, &name) {
                Some(e) if e < committed => {}
                Some(e) if e == committed => orphan = Some(path),
                Some(e) => {
                    return Err(DatasetError::invalid(
                        path,
                        "file name",
                        format!(
                            "data file of episode {e}, but only {committed} episodes are \
                             committed; not left by this recorder, move it away"
                        ),
                    ))
                }
                None => {
                    return Err(DatasetError::invalid(
                        path,
                        "file name",
                        "does not follow data/chunk-NNN/file-NNN.parquet; move it away",
                    ))
                }
            }
        }
    }
    Ok(orphan)
}

/// Reads and checks an unlisted data file as the next episode; returns it with its task
/// and outcome texts.
fn check_orphan(
    writer: &DatasetWriter,
    path: &Path,
) -> Result<(data_file::DataFile, String, String), DatasetError> {
    let context = |e: DatasetError| match e {
        DatasetError::Invalid {
            path,
            field,
            problem,
        } => DatasetError::Invalid {
            path,
            field,
            problem: format!(
                "{problem} (unlisted data file left by a crash, not adopted; move it away)"
            ),
        },
        other => other,
    };
    let file = data_file::read(path, writer.spec.joints()).map_err(context)?;
    let want = |field: &str, found: usize, want: usize| {
        if found == want {
            Ok(())
        } else {
            Err(context(DatasetError::invalid(
                path,
                field,
                format!("expected {want}, found {found}"),
            )))
        }
    };
    want("episode_index", file.placement.episode, writer.rows.len())?;
    want(
        "index row 0",
        file.placement.from_index,
        writer.total_frames(),
    )?;
    let task = file
        .task
        .clone()
        .filter(|t| !t.trim().is_empty())
        .ok_or_else(|| context(DatasetError::invalid(path, "hpm.task", "missing or empty")))?;
    let outcome = file
        .outcome
        .clone()
        .ok_or_else(|| context(DatasetError::invalid(path, "hpm.outcome", "missing")))?;
    let task_index = writer
        .tasks
        .iter()
        .position(|t| *t == task)
        .unwrap_or(writer.tasks.len());
    want("task_index", file.placement.task_index, task_index)?;
    Ok((file, task, outcome))
}

/// Removes `*.hpm-tmp` files (this crate's own, left by a crash mid-write) from the meta
/// and data folders.
fn remove_temp_files(root: &Path) -> Result<(), DatasetError> {
    let mut dirs = vec![root.join("meta"), root.join("meta/episodes/chunk-000")];
    if let Ok(chunks) = fs::read_dir(root.join(DATA_DIR)) {
        dirs.extend(chunks.flatten().map(|c| c.path()).filter(|p| p.is_dir()));
    }
    for dir in dirs {
        let Ok(entries) = fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().ends_with(TEMP_SUFFIX) {
                let path = entry.path();
                fs::remove_file(&path).map_err(|e| DatasetError::io(path, e))?;
            }
        }
    }
    Ok(())
}
