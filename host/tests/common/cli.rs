//! Running the `hpm` binary from the repository root, as a user would.

use std::process::{Command, Output};

/// Runs `hpm args…` from the repository root and waits for it.
pub fn hpm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hpm"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args(args)
        .output()
        .expect("run hpm")
}

/// A finished run's stdout followed by its stderr.
pub fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}
