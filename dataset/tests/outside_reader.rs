//! A dataset written by this crate opened by an outside reader: `scripts/check_dataset.py`
//! (pyarrow and numpy, installed by `scripts/setup.sh`) checks columns, dtypes, episode
//! indices, timestamps against fps, per-episode and whole-dataset statistics and Snappy
//! compression. In CI (`CI` set) a missing pyarrow fails the test; elsewhere it skips.

mod common;

use std::path::Path;
use std::process::Command;

use common::{record, spec, temp_dir};
use dataset::DatasetWriter;

/// Runs the outside reader on `dir`; false when pyarrow is not installed outside CI.
fn outside_reader(dir: &Path, args: &[&str]) -> Result<bool, String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let probe = Command::new("python3")
        .args(["-c", "import pyarrow, numpy"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        if std::env::var_os("CI").is_some() {
            return Err(
                "python3 with pyarrow and numpy missing: scripts/setup.sh installs them".into(),
            );
        }
        println!("skipped: python3 with pyarrow and numpy not installed (scripts/setup.sh)");
        return Ok(false);
    }
    let out = Command::new("python3")
        .arg(root.join("scripts/check_dataset.py"))
        .arg(dir)
        .args(args)
        .output()
        .map_err(|e| e.to_string())?;
    print!("{}", String::from_utf8_lossy(&out.stdout));
    if out.status.success() {
        Ok(true)
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

#[test]
fn pyarrow_reads_columns_indices_and_statistics() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    record(&mut writer, "right-to-left", "success", 1, 1200);
    record(&mut writer, "pick-place", "failure", 2, 800);
    record(&mut writer, "right-to-left", "success", 3, 1);
    drop(writer);
    if !outside_reader(dir.path(), &["--fps", "1000", "--episodes", "3"]).unwrap() {
        return;
    }
    // The reader is no rubber stamp: a stats.json whose q50 is off is refused, naming the
    // file and the feature.
    let path = dir.path().join("meta/stats.json");
    let mut stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    stats["action"]["q50"][3] = serde_json::json!(1e3);
    std::fs::write(&path, serde_json::to_vec(&stats).unwrap()).unwrap();
    let err = outside_reader(dir.path(), &[]).unwrap_err();
    println!("refused: {err}");
    assert!(
        err.contains("meta/stats.json") && err.contains("action"),
        "{err}"
    );
}
