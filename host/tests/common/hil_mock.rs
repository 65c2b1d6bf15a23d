//! The `hil-mock` binary as a subprocess: built once per test run with the same cargo,
//! profile and target directory as the test itself, started with a robot, task and options,
//! its printed pty paths parsed, and stopped (SIGINT, then kill) when the guard drops — also
//! when a test fails, so no rig is left running.

use host::link::ArmSide;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, OnceLock};
use std::thread;
use std::time::{Duration, Instant};

/// The workspace root (robot and task files live under it).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// One board's serial device as the binary printed it.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardPty {
    /// Which arm.
    pub arm: ArmSide,
    /// Board id.
    pub board: u8,
    /// The pty path, e.g. `/dev/pts/7`.
    pub path: String,
}

/// Where cargo put this test binary: (target dir, profile dir name, target triple if any).
fn build_layout() -> (PathBuf, PathBuf, String, Option<String>) {
    let exe = std::env::current_exe().expect("path of the test binary");
    // <target>/[<triple>/]<profile>/deps/<test>-<hash>
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test binary under <profile>/deps")
        .to_path_buf();
    let profile = profile_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "debug".into());
    let above = profile_dir
        .parent()
        .expect("profile dir has a parent")
        .to_path_buf();
    // Cargo tags the target directory's root; a cross build adds a triple level below it.
    let (target_dir, triple) = if above.join("CACHEDIR.TAG").exists() {
        (above, None)
    } else {
        let triple = above.file_name().map(|n| n.to_string_lossy().into_owned());
        (
            above
                .parent()
                .expect("triple dir has a parent")
                .to_path_buf(),
            triple,
        )
    };
    (target_dir, profile_dir, profile, triple)
}

/// The `hil-mock` binary, built (or found up to date) by the cargo running this test.
///
/// `CARGO_BIN_EXE_hil-mock` only exists for hil-mock's own tests, so this runs
/// `cargo build -p hpm-hil-mock --bin hil-mock` with the same profile and target dir; a
/// binary built by an earlier run is only reused after cargo has checked it is current.
pub fn binary() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let (target_dir, profile_dir, profile, triple) = build_layout();
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(workspace_root())
            .args([
                "build",
                "--quiet",
                "-p",
                "hpm-hil-mock",
                "--bin",
                "hil-mock",
            ])
            .arg("--target-dir")
            .arg(&target_dir);
        match profile.as_str() {
            "debug" => {}
            "release" => {
                cmd.arg("--release");
            }
            other => {
                cmd.args(["--profile", other]);
            }
        }
        if let Some(t) = &triple {
            cmd.args(["--target", t]);
        }
        let t0 = Instant::now();
        let status = cmd.status().expect("run cargo to build hil-mock");
        assert!(status.success(), "building hil-mock failed: {cmd:?}");
        let bin = profile_dir.join(format!("hil-mock{}", std::env::consts::EXE_SUFFIX));
        assert!(bin.is_file(), "{} missing after the build", bin.display());
        println!(
            "hil-mock binary {} (cargo build {:.1} s)",
            bin.display(),
            t0.elapsed().as_secs_f64()
        );
        bin
    })
}

/// A running `hil-mock`; stopped when dropped.
pub struct HilMock {
    child: Option<Child>,
    /// Every board's pty, in the order printed.
    pub boards: Vec<BoardPty>,
    /// Everything the process printed so far (stdout and `stderr: ` lines).
    output: Arc<Mutex<Vec<String>>>,
}

/// Parses `"<arm> board <id> joints [..]: <path>"`.
fn parse_board_line(line: &str) -> Option<BoardPty> {
    let (head, path) = line.rsplit_once(": ")?;
    let mut words = head.split_whitespace();
    let arm = match words.next()? {
        "leader" => ArmSide::Leader,
        "follower" => ArmSide::Follower,
        _ => return None,
    };
    if words.next()? != "board" {
        return None;
    }
    let board = words.next()?.parse().ok()?;
    Some(BoardPty {
        arm,
        board,
        path: path.trim().to_string(),
    })
}

impl HilMock {
    /// Starts `hil-mock --robot <robots/crane-x7.toml> --task <task> <extra...>` from the
    /// workspace root and waits (up to 30 s) until it has printed every board's pty.
    pub fn start(task: &str, extra: &[&str]) -> HilMock {
        let root = workspace_root();
        let mut child = Command::new(binary())
            .current_dir(&root)
            .arg("--robot")
            .arg(root.join("robots/crane-x7.toml"))
            .arg("--task")
            .arg(root.join(task))
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start hil-mock");
        let output = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = mpsc::channel::<String>();
        let stdout = child.stdout.take().expect("piped stdout");
        let stderr = child.stderr.take().expect("piped stderr");
        {
            let (output, tx) = (output.clone(), tx.clone());
            thread::spawn(move || {
                for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                    if let Ok(mut o) = output.lock() {
                        o.push(line.clone());
                    }
                    let _ = tx.send(line);
                }
            });
        }
        {
            let output = output.clone();
            thread::spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    if let Ok(mut o) = output.lock() {
                        o.push(format!("stderr: {line}"));
                    }
                }
            });
        }
        drop(tx);
        let mut rig = HilMock {
            child: Some(child),
            boards: Vec::new(),
            output,
        };
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(line) if line.starts_with("hil-mock: running") => break,
                Ok(line) => rig.boards.extend(parse_board_line(&line)),
                Err(e) => panic!(
                    "hil-mock did not print its ptys within 30 s ({e}); output:\n{}",
                    rig.output().join("\n")
                ),
            }
        }
        assert!(!rig.boards.is_empty(), "hil-mock printed no board");
        rig
    }

    /// Process id (for messages).
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// The pty paths of one arm in board-id order (what `--leader-ports` takes).
    pub fn ports(&self, arm: ArmSide) -> Vec<String> {
        let mut p: Vec<&BoardPty> = self.boards.iter().filter(|b| b.arm == arm).collect();
        p.sort_by_key(|b| b.board);
        p.into_iter().map(|b| b.path.clone()).collect()
    }

    /// One board's pty.
    pub fn pty(&self, arm: ArmSide, board: u8) -> &str {
        self.boards
            .iter()
            .find(|b| b.arm == arm && b.board == board)
            .map(|b| b.path.as_str())
            .unwrap_or_else(|| panic!("hil-mock printed no pty for {arm} board {board}"))
    }

    /// What the process printed so far.
    pub fn output(&self) -> Vec<String> {
        self.output.lock().map(|o| o.clone()).unwrap_or_default()
    }

    /// Stops the process as Ctrl-C would (it then prints its report and exits); kills it
    /// if it has not exited within `limit`. Returns whether it exited on its own, and its
    /// output.
    pub fn stop(&mut self, limit: Duration) -> (bool, Vec<String>) {
        let Some(mut child) = self.child.take() else {
            return (true, self.output());
        };
        // SIGINT through kill(1): the process we started, by its id.
        let _ = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status();
        let deadline = Instant::now() + limit;
        let clean = loop {
            match child.try_wait() {
                Ok(Some(status)) => break status.success(),
                Ok(None) if Instant::now() < deadline => thread::sleep(Duration::from_millis(20)),
                _ => {
                    let _ = child.kill();
                    let _ = child.wait();
                    break false;
                }
            }
        };
        // Let the reader threads take the last lines.
        thread::sleep(Duration::from_millis(100));
        (clean, self.output())
    }
}

impl Drop for HilMock {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            if thread::panicking() {
                eprintln!(
                    "hil-mock (pid {}) output:\n{}",
                    child.id(),
                    self.output().join("\n")
                );
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
