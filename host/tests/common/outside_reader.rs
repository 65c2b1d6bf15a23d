//! The outside reader: `scripts/check_dataset.py` (pyarrow and numpy, installed by
//! `scripts/setup.sh`) run on a recorded dataset folder.

use std::path::Path;
use std::process::Command;

/// Runs `scripts/check_dataset.py DIR ARGS` and asserts that it accepts the dataset; false
/// (skipped) when python3 with pyarrow and numpy is missing outside CI. In CI (`CI` set)
/// their absence fails: `scripts/setup.sh` installs them.
pub fn check(dir: &Path, args: &[&str]) -> bool {
    let probe = Command::new("python3")
        .args(["-c", "import pyarrow, numpy"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        assert!(
            std::env::var_os("CI").is_none(),
            "python3 with pyarrow and numpy missing: scripts/setup.sh installs them"
        );
        println!("outside reader skipped: no python3 with pyarrow and numpy (scripts/setup.sh)");
        return false;
    }
    let script = super::hil_mock::workspace_root().join("scripts/check_dataset.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(dir)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("run python3 {}: {e}", script.display()));
    print!("{}", String::from_utf8_lossy(&out.stdout));
    assert!(
        out.status.success(),
        "outside reader refused {}: {}",
        dir.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    true
}
