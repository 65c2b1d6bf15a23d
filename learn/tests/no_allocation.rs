//! Every planner's `update` allocates nothing: a counting global allocator in this test binary
//! counts allocations made by the test thread between two marks.

use learn::kernels::Precision;
use learn::planner::{OutputLimits, Planner, SamplingConfig};
use learn::synthetic::{RandomWeights, Sizes};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only adds a thread-local counter.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn allocations() -> u64 {
    COUNT.with(|c| c.get())
}

fn check(planner: &mut dyn Planner, dim: usize) {
    let mut follower = vec![0.0f32; dim];
    let mut out = vec![0.0f32; dim];
    // Warm-up (first update may touch lazily initialised CPU-feature detection).
    let _ = planner.update(&follower, &mut out);
    let bad = vec![f32::NAN; dim];
    let before = allocations();
    for k in 0..50 {
        for (c, v) in follower.iter_mut().enumerate() {
            *v = ((k * 7 + c) as f32 * 0.37).sin();
        }
        let ok = planner.update(&follower, &mut out).is_ok();
        assert!(ok, "{} rejected a valid input", planner.name());
    }
    // Error paths must not allocate either.
    assert!(planner.update(&bad, &mut out).is_err());
    assert!(planner.update(&follower[..dim - 1], &mut out).is_err());
    let made = allocations() - before;
    println!(
        "{}: {made} allocations in 52 updates (bound 0)",
        planner.name()
    );
    assert_eq!(made, 0, "{} allocated {made} times", planner.name());
}

#[test]
fn no_planner_allocates_per_update() {
    let s = Sizes::tiny();
    let d = s.dim();
    let mut rw = RandomWeights::new(1);
    let cfg = SamplingConfig::default();
    let traj: Vec<f32> = (0..20 * d).map(|k| (k as f32 * 0.1).cos()).collect();
    let mut planners: Vec<Box<dyn Planner>> = vec![
        Box::new(rw.baseline(&s, OutputLimits::unbounded(d))),
        Box::new(rw.learning(&s, OutputLimits::unbounded(d))),
        Box::new(
            rw.sampling(&s, OutputLimits::unbounded(d), cfg.clone())
                .expect("valid"),
        ),
        Box::new(
            rw.playback(&s, &traj, OutputLimits::unbounded(d), cfg.clone())
                .expect("valid"),
        ),
    ];
    // With a helper thread on a second core (its hand-offs on this thread; the worker runs
    // the same kernels as this thread does).
    let helper_cfg = SamplingConfig {
        samples_per_primitive: 40,
        ..cfg.clone()
    };
    planners.push(Box::new(
        rw.sampling(&s, OutputLimits::unbounded(d), helper_cfg)
            .expect("valid")
            .with_helper(),
    ));
    // The reduced-precision primitive banks run other kernels: they must not allocate either.
    // (Bf16 and Int8 keep an f32 L-to-F; Int8Int16 runs the L-to-F on the integer kernel too.)
    // The integer kernel quantises activations into buffers sized at construction, for the
    // primitive bank and for the 500-row L-to-F batch.
    for precision in [Precision::Bf16, Precision::Int8, Precision::Int8Int16] {
        let cfg = SamplingConfig {
            primitive_precision: precision,
            l_to_f_precision: if precision == Precision::Int8Int16 {
                Precision::Int8Int16
            } else {
                Precision::F32
            },
            ..SamplingConfig::default()
        };
        planners.push(Box::new(
            rw.sampling(&s, OutputLimits::unbounded(d), cfg.clone())
                .expect("valid"),
        ));
        planners.push(Box::new(
            rw.playback(&s, &traj, OutputLimits::unbounded(d), cfg)
                .expect("valid"),
        ));
        planners.push(Box::new(rw.learning_in(
            &s,
            OutputLimits::unbounded(d),
            precision,
        )));
    }
    for p in planners.iter_mut() {
        check(p.as_mut(), d);
    }
}
