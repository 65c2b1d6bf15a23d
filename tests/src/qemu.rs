//! The QEMU board (`firmware/boards/qemu-mps2-an386`) as a test fixture: build its firmware,
//! run it in `qemu-system-arm` with UART0 on a local TCP port, connect, collect its exit
//! status and semihosting output.
//!
//! The firmware is built with the board crate's own Cargo workspace and `.cargo/config.toml`
//! into `<target dir>/boards/qemu-mps2-an386` — the place `scripts/build-boards.sh` builds it,
//! so after that script the build here is a no-op. A separate target directory also keeps
//! this nested cargo off the build lock that the outer `cargo test` holds.

use std::io::{self, Read};
use std::net::{Ipv4Addr, SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::net::TcpStream;

/// The board crate, relative to the repository root.
pub const BOARD_DIR: &str = "firmware/boards/qemu-mps2-an386";
/// The board's binary name.
pub const BOARD_BIN: &str = "qemu-mps2-an386";
/// The Cortex-M target the board builds for.
pub const TARGET: &str = "thumbv7em-none-eabihf";
/// The QEMU executable.
pub const QEMU: &str = "qemu-system-arm";

/// The repository root (the parent of this crate).
pub fn repo_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

/// Whether `qemu-system-arm` can be started.
pub fn qemu_available() -> bool {
    Command::new(QEMU)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Where the board's build products go: `$CARGO_TARGET_DIR/boards/<board>` (or
/// `<repo>/target/boards/<board>`), as `scripts/build-boards.sh` does.
pub fn board_target_dir() -> PathBuf {
    let base = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .map(|p| {
            if p.is_relative() {
                repo_root().join(p)
            } else {
                p
            }
        })
        .unwrap_or_else(|| repo_root().join("target"));
    base.join("boards").join(BOARD_BIN)
}

/// Builds the QEMU board firmware in release (`cargo build --release --locked` in the board
/// crate) and returns the ELF's path. Cargo's output is passed through to stderr.
pub fn build_firmware() -> io::Result<PathBuf> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let target_dir = board_target_dir();
    let status = Command::new(cargo)
        .current_dir(repo_root().join(BOARD_DIR))
        .args(["build", "--release", "--locked"])
        .env("CARGO_TARGET_DIR", &target_dir)
        // Flags meant for the host build of the outer workspace must not reach a Cortex-M
        // build (the board's link arguments come from its build.rs, so they stay).
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .env_remove("CARGO_BUILD_TARGET")
        .env_remove("CARGO_MAKEFLAGS")
        .env_remove("MAKEFLAGS")
        .env_remove("MFLAGS")
        .stdout(Stdio::inherit())
        .stderr(Stdio::inherit())
        .status()?;
    if !status.success() {
        return Err(io::Error::other(format!(
            "building {BOARD_DIR} failed ({status})"
        )));
    }
    let elf = target_dir.join(TARGET).join("release").join(BOARD_BIN);
    if !elf.is_file() {
        return Err(io::Error::other(format!(
            "the build succeeded but {} does not exist",
            elf.display()
        )));
    }
    Ok(elf)
}

/// A running QEMU with the board firmware; killed when dropped.
pub struct QemuBoard {
    child: Child,
    port: u16,
    output: Option<JoinHandle<String>>,
    started: Instant,
}

impl QemuBoard {
    /// Starts `elf` on `mps2-an386` with semihosting and UART0 as a TCP server on a free
    /// local port (QEMU holds the core until the first client connects). Tries a few ports
    /// in case another process takes the one picked.
    ///
    /// QEMU runs with `-icount shift=0`: its virtual clock advances 1 ns per emulated
    /// instruction, so the firmware's watchdog (CMSDK APB watchdog, clocked from that clock)
    /// counts instructions and a loaded host cannot trip it (see the board's `watchdog.rs`).
    pub fn start(elf: &Path) -> io::Result<Self> {
        Self::start_with(elf, &[])
    }

    /// As [`QemuBoard::start`], with `extra` QEMU arguments (e.g. `-append inject=stall@200`
    /// for the firmware's semihosting command line, `-trace <event>` for QEMU's trace log on
    /// stderr).
    pub fn start_with(elf: &Path, extra: &[&str]) -> io::Result<Self> {
        let mut last_error = None;
        for _ in 0..3 {
            let port = free_port()?;
            let mut child = Command::new(QEMU)
                .args(["-cpu", "cortex-m4", "-machine", "mps2-an386"])
                .args(["-display", "none", "-monitor", "none"])
                .args(["-icount", "shift=0"])
                .args(["-semihosting-config", "enable=on,target=native"])
                .arg("-serial")
                .arg(format!("tcp:127.0.0.1:{port},server=on,wait=on,nodelay=on"))
                .arg("-kernel")
                .arg(elf)
                .args(extra)
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()?;
            let output = collect_output(&mut child);
            let mut board = Self {
                child,
                port,
                output: Some(output),
                started: Instant::now(),
            };
            // Wait for QEMU to listen (or to fail binding the port).
            let deadline = Instant::now() + Duration::from_secs(10);
            while Instant::now() < deadline {
                if let Some(status) = board.child.try_wait()? {
                    let out = board.take_output();
                    last_error = Some(io::Error::other(format!(
                        "qemu exited at start ({status}): {out}"
                    )));
                    break;
                }
                if port_taken(port) {
                    return Ok(board);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            if last_error.is_none() {
                return Err(io::Error::other("qemu did not listen within 10 s"));
            }
        }
        Err(last_error.unwrap_or_else(|| io::Error::other("qemu did not start")))
    }

    /// The local TCP port of the board's UART.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Connects to the board's UART with `TCP_NODELAY` (QEMU accepts one client at a time
    /// and accepts the next after the previous one closed).
    pub async fn connect(&self) -> io::Result<TcpStream> {
        let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, self.port));
        let stream = TcpStream::connect(addr).await?;
        stream.set_nodelay(true)?;
        Ok(stream)
    }

    /// Wall time since QEMU was started.
    pub fn uptime(&self) -> Duration {
        self.started.elapsed()
    }

    /// Waits up to `limit` for QEMU to exit by itself; returns its status and everything it
    /// printed (the firmware's semihosting output). Kills it if it is still running then.
    pub fn wait(mut self, limit: Duration) -> io::Result<(Option<ExitStatus>, String)> {
        let deadline = Instant::now() + limit;
        let status = loop {
            if let Some(status) = self.child.try_wait()? {
                break Some(status);
            }
            if Instant::now() >= deadline {
                self.child.kill()?;
                self.child.wait()?;
                break None;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        Ok((status, self.take_output()))
    }

    fn take_output(&mut self) -> String {
        self.output
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for QemuBoard {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A host session against a running board: the future it runs, borrowing the board.
pub type Session<'a> = std::pin::Pin<Box<dyn std::future::Future<Output = ()> + 'a>>;

/// Runs `session` on a current-thread tokio runtime, bounded by `limit` of wall time, and
/// gives the board back. If the session panics (a failed assertion) or times out, prints
/// everything QEMU printed (with its status) and re-raises the panic.
pub fn run_session(
    board: QemuBoard,
    limit: Duration,
    session: impl for<'a> FnOnce(&'a QemuBoard) -> Session<'a>,
) -> QemuBoard {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a tokio runtime");
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        runtime.block_on(async {
            tokio::time::timeout(limit, session(&board))
                .await
                .unwrap_or_else(|_| {
                    panic!("the QEMU session finishes within {limit:?} of wall time")
                })
        })
    }));
    if let Err(panic) = outcome {
        let (status, output) = board.wait(Duration::ZERO).unwrap_or_default();
        eprintln!("QEMU ({status:?}) printed:\n{output}");
        std::panic::resume_unwind(panic);
    }
    board
}

/// A local TCP port that was free a moment ago.
fn free_port() -> io::Result<u16> {
    let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0))?;
    Ok(listener.local_addr()?.port())
}

/// Whether something (QEMU) listens on `port`. Connecting to probe would make the probe
/// QEMU's client, so try to bind the port instead: that fails once QEMU listens on it.
fn port_taken(port: u16) -> bool {
    TcpListener::bind((Ipv4Addr::LOCALHOST, port)).is_err()
}

/// Reads the child's stdout and stderr to the end on a thread; returns both, stdout first.
fn collect_output(child: &mut Child) -> JoinHandle<String> {
    let stdout = child.stdout.take();
    let stderr = child.stderr.take();
    std::thread::spawn(move || {
        let err_thread = std::thread::spawn(move || {
            let mut s = String::new();
            if let Some(mut e) = stderr {
                let _ = e.read_to_string(&mut s);
            }
            s
        });
        let mut out = String::new();
        if let Some(mut o) = stdout {
            let _ = o.read_to_string(&mut out);
        }
        let err = err_thread.join().unwrap_or_default();
        format!("{out}{err}")
    })
}
