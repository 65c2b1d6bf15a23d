//! `host::cores` on this machine's real scheduler: after `pin_process`, the planner, the MC-MPC
//! helper and every other thread each run only where the layout puts them (Linux). Its own test
//! binary, since it pins every thread of the process it runs in.
#![cfg(target_os = "linux")]

use host::cores::{allowed_cores, CoreLayout, HELPER_THREAD, PLANNER_THREAD};
use std::sync::{mpsc, Arc, Barrier};

#[test]
fn every_thread_runs_only_on_the_cores_its_name_is_given() {
    let cores = allowed_cores().expect("reads this thread's cores");
    assert!(!cores.is_empty());
    // On 3+ cores the real layout; on fewer, the servo on the first core and the planner and
    // helper on the last one (the same core on a one-core machine), so it is checked anywhere.
    let layout = CoreLayout::for_cores(&cores).unwrap_or_else(|| CoreLayout {
        servo: vec![cores[0]],
        helper: *cores.last().expect("one core"),
        planner: *cores.last().expect("one core"),
    });
    // A thread takes its name once it runs (std names it from inside), so each one is
    // waited for before the threads are pinned by name.
    let (started, pinned) = (Arc::new(Barrier::new(4)), Arc::new(Barrier::new(4)));
    let (tx, rx) = mpsc::channel();
    let workers: Vec<_> = [PLANNER_THREAD, HELPER_THREAD, "tokio-runtime-w"]
        .into_iter()
        .map(|name| {
            let (started, pinned, tx) = (started.clone(), pinned.clone(), tx.clone());
            std::thread::Builder::new()
                .name(name.into())
                .spawn(move || {
                    started.wait();
                    pinned.wait();
                    tx.send((name, allowed_cores().expect("reads its cores")))
                        .expect("sends");
                })
                .expect("spawns")
        })
        .collect();
    started.wait();
    let report = layout.pin_process().expect("pins");
    pinned.wait();
    for w in workers {
        w.join().expect("joins");
    }
    drop(tx);
    let seen: Vec<(&str, Vec<usize>)> = rx.iter().collect();
    assert_eq!(seen.len(), 3);
    for (name, got) in &seen {
        assert_eq!(got, &layout.cores_of(name), "thread {name:?}");
    }
    assert_eq!(
        allowed_cores().expect("reads"),
        layout.servo,
        "the test's own thread"
    );
    for name in [PLANNER_THREAD, HELPER_THREAD] {
        assert!(
            report
                .iter()
                .any(|(n, c)| n == name && c == &layout.cores_of(name)),
            "{name} pinned in the report {report:?}"
        );
    }
    // Threads started after pinning inherit their creator's cores.
    let later = std::thread::spawn(|| allowed_cores().expect("reads"));
    assert_eq!(later.join().expect("joins"), layout.servo);
}
