//! Which cores the threads of `hpm run` on hardware use: the planner and the MC-MPC helper each
//! on a core of their own, every other thread of the process (the async runtime, where the host's
//! servo cycle runs, and the main thread) on the rest, so a planner update never delays a servo
//! cycle and the other way round. Linux only (`sched_setaffinity`); elsewhere pinning reports
//! that it is not supported and the threads run where the OS puts them.

use std::io;

pub use crate::planner_thread::PLANNER_THREAD;
pub use learn::planner::HELPER_THREAD;

/// Cores (as the OS numbers them) for each kind of thread.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CoreLayout {
    /// Every thread that is neither the planner nor the helper.
    pub servo: Vec<usize>,
    /// The planner thread.
    pub planner: usize,
    /// The MC-MPC helper thread.
    pub helper: usize,
}

impl CoreLayout {
    /// The layout for a machine whose process may run on `cores` (in the OS's numbering):
    /// the last for the planner, the one before for the helper, the rest for the servo cycle;
    /// `None` with fewer than 3 cores, where a core of their own for each is not possible.
    pub fn for_cores(cores: &[usize]) -> Option<Self> {
        let [servo @ .., helper, planner] = cores else {
            return None;
        };
        (!servo.is_empty()).then(|| Self {
            servo: servo.to_vec(),
            planner: *planner,
            helper: *helper,
        })
    }

    /// The cores a thread named `name` goes to.
    pub fn cores_of(&self, name: &str) -> Vec<usize> {
        match name {
            PLANNER_THREAD => vec![self.planner],
            HELPER_THREAD => vec![self.helper],
            _ => self.servo.clone(),
        }
    }

    /// Pins every thread of this process by its name ([`CoreLayout::cores_of`]); threads
    /// started later inherit their creator's cores. Returns the threads pinned, as
    /// `(name, cores)`.
    pub fn pin_process(&self) -> io::Result<Vec<(String, Vec<usize>)>> {
        let mut pinned = Vec::new();
        for (tid, name) in threads()? {
            let cores = self.cores_of(&name);
            set_affinity(tid, &cores)?;
            pinned.push((name, cores));
        }
        Ok(pinned)
    }
}

/// The cores this thread may run on.
pub fn allowed_cores() -> io::Result<Vec<usize>> {
    affinity(0)
}

#[cfg(target_os = "linux")]
/// This process's threads: `(thread id, name)`.
fn threads() -> io::Result<Vec<(i32, String)>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc/self/task")? {
        let entry = entry?;
        let Some(tid) = entry.file_name().to_str().and_then(|t| t.parse().ok()) else {
            continue;
        };
        // A thread that ended since the listing has no `comm` any more: skip it.
        if let Ok(name) = std::fs::read_to_string(entry.path().join("comm")) {
            out.push((tid, name.trim_end().to_string()));
        }
    }
    Ok(out)
}

#[cfg(target_os = "linux")]
fn set_affinity(tid: i32, cores: &[usize]) -> io::Result<()> {
    // SAFETY: `cpu_set_t` is plain bits (all zero: the empty set); CPU_SET writes inside it
    // for a core below its capacity, checked first; the call reads `size_of` bytes of it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cores {
            if c >= 8 * std::mem::size_of::<libc::cpu_set_t>() {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("core {c} is beyond what a CPU set holds"),
                ));
            }
            libc::CPU_SET(c, &mut set);
        }
        if libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

#[cfg(target_os = "linux")]
/// The cores thread `tid` (0: this one) may run on.
pub fn affinity(tid: i32) -> io::Result<Vec<usize>> {
    // SAFETY: as in `set_affinity`; the call writes at most `size_of` bytes into `set`.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok((0..8 * std::mem::size_of::<libc::cpu_set_t>())
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect())
    }
}

#[cfg(not(target_os = "linux"))]
fn unsupported() -> io::Error {
    io::Error::new(
        io::ErrorKind::Unsupported,
        "pinning threads to cores is implemented for Linux only",
    )
}

#[cfg(not(target_os = "linux"))]
fn threads() -> io::Result<Vec<(i32, String)>> {
    Err(unsupported())
}

#[cfg(not(target_os = "linux"))]
fn set_affinity(_tid: i32, _cores: &[usize]) -> io::Result<()> {
    Err(unsupported())
}

#[cfg(not(target_os = "linux"))]
/// The cores thread `tid` (0: this one) may run on.
pub fn affinity(_tid: i32) -> io::Result<Vec<usize>> {
    Err(unsupported())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_planner_and_helper_get_the_last_cores_and_the_servo_the_rest() {
        assert_eq!(CoreLayout::for_cores(&[0, 1]), None);
        assert_eq!(CoreLayout::for_cores(&[]), None);
        let l = CoreLayout::for_cores(&[0, 2, 5, 7]).expect("4 cores");
        assert_eq!(
            l,
            CoreLayout {
                servo: vec![0, 2],
                helper: 5,
                planner: 7
            }
        );
        assert_eq!(l.cores_of(PLANNER_THREAD), [7]);
        assert_eq!(l.cores_of(HELPER_THREAD), [5]);
        assert_eq!(l.cores_of("tokio-runtime-w"), [0, 2]);
    }
}
