//! Behaviour of the four planners on seeded random networks: finite, in-limit commands,
//! proportions that sum to 1, determinism per seed, playback alignment and the MC-MPC choice.

use learn::planner::{OutputLimits, Planner, SamplingConfig, Temperature, WeightOutcome};
use learn::synthetic::{RandomWeights, Sizes};
use learn::PlanError;

fn follower(k: usize, d: usize) -> Vec<f32> {
    (0..d)
        .map(|c| ((k * 3 + c) as f32 * 0.41).sin() * 2.0)
        .collect()
}

fn tight_limits(d: usize) -> OutputLimits {
    OutputLimits {
        lower: vec![-0.05; d],
        upper: vec![0.05; d],
    }
}

fn all_planners(seed: u64, limits: &OutputLimits) -> Vec<Box<dyn Planner>> {
    let s = Sizes::tiny();
    let d = s.dim();
    let mut rw = RandomWeights::new(seed);
    let cfg = SamplingConfig {
        seed,
        ..SamplingConfig::default()
    };
    let traj: Vec<f32> = (0..30 * d).map(|k| (k as f32 * 0.05).cos()).collect();
    vec![
        Box::new(rw.baseline(&s, limits.clone())),
        Box::new(rw.learning(&s, limits.clone())),
        Box::new(rw.sampling(&s, limits.clone(), cfg.clone()).expect("valid")),
        Box::new(rw.playback(&s, &traj, limits.clone(), cfg).expect("valid")),
    ]
}

#[test]
fn commands_are_finite_in_limits_and_proportions_sum_to_one() {
    let d = Sizes::tiny().dim();
    let limits = tight_limits(d);
    for mut p in all_planners(7, &limits) {
        let mut out = vec![0.0; d];
        for k in 0..40 {
            let props = p.update(&follower(k, d), &mut out).expect("valid input");
            let props = props.primitives.to_vec();
            assert!(out.iter().all(|v| v.is_finite()), "{}: {out:?}", p.name());
            for (c, v) in out.iter().enumerate() {
                assert!(
                    *v >= limits.lower[c] && *v <= limits.upper[c],
                    "{}: channel {c} = {v} outside [{}, {}]",
                    p.name(),
                    limits.lower[c],
                    limits.upper[c]
                );
            }
            if p.primitive_count() > 0 {
                assert_eq!(props.len(), p.primitive_count());
                let sum: f32 = props.iter().sum();
                assert!(
                    (sum - 1.0).abs() < 1e-4,
                    "{}: proportions sum {sum}",
                    p.name()
                );
                assert!(props.iter().all(|w| *w >= 0.0));
            } else {
                assert!(props.is_empty());
            }
        }
        let st = p.stats();
        assert_eq!(st.updates, 40, "{}", p.name());
        println!(
            "{}: {} updates, {} clamped",
            p.name(),
            st.updates,
            st.clamped
        );
    }
}

#[test]
fn bad_inputs_are_rejected_and_the_last_command_held() {
    let d = Sizes::tiny().dim();
    for mut p in all_planners(2, &OutputLimits::unbounded(d)) {
        let mut out = vec![0.0; d];
        p.update(&follower(0, d), &mut out).expect("valid");
        let held = out.clone();
        let mut nan_in = follower(1, d);
        nan_in[0] = f32::NAN;
        assert_eq!(p.update(&nan_in, &mut out), Err(PlanError::NonFiniteInput));
        assert_eq!(out, held, "{} must hold its last command", p.name());
        assert_eq!(
            p.update(&follower(1, d)[..d - 1], &mut out),
            Err(PlanError::WrongLength {
                expected: d,
                found: d - 1
            })
        );
        assert_eq!(p.stats().rejected_inputs, 2);
    }
}

fn run(mut p: Box<dyn Planner>, steps: usize) -> Vec<f32> {
    let d = p.state_dim();
    let mut out = vec![0.0; d];
    let mut all = Vec::new();
    for k in 0..steps {
        let props = p.update(&follower(k, d), &mut out).expect("valid");
        all.extend_from_slice(props.primitives);
        all.extend_from_slice(&out);
    }
    all
}

#[test]
fn same_seed_same_commands_other_seed_other_noise() {
    let d = Sizes::tiny().dim();
    let lim = OutputLimits::unbounded(d);
    let a: Vec<Vec<f32>> = all_planners(11, &lim)
        .into_iter()
        .map(|p| run(p, 15))
        .collect();
    let b: Vec<Vec<f32>> = all_planners(11, &lim)
        .into_iter()
        .map(|p| run(p, 15))
        .collect();
    assert_eq!(a, b, "same seed must give bit-identical runs");
    // Same networks, different noise seed: the MC-MPC planners must differ.
    let s = Sizes::tiny();
    let mk = |seed| {
        let mut rw = RandomWeights::new(11);
        let cfg = SamplingConfig {
            seed,
            ..SamplingConfig::default()
        };
        Box::new(rw.sampling(&s, lim.clone(), cfg).expect("valid")) as Box<dyn Planner>
    };
    assert_ne!(run(mk(1), 15), run(mk(2), 15));
}

#[test]
fn top_one_without_noise_picks_the_cheapest_primitive() {
    let s = Sizes::tiny();
    let d = s.dim();
    let cfg = SamplingConfig {
        noise_std: 0.0,
        samples_per_primitive: 1,
        top_m: 1,
        temperature: Temperature::Absolute(1.0),
        ..SamplingConfig::default()
    };
    let mut p = RandomWeights::new(5)
        .sampling(&s, OutputLimits::unbounded(d), cfg)
        .expect("valid");
    let mut out = vec![0.0; d];
    for k in 0..5 {
        let props = p
            .update(&follower(k, d), &mut out)
            .expect("valid")
            .primitives
            .to_vec();
        let costs = p.sample_costs();
        let best = (0..costs.len())
            .min_by(|a, b| costs[*a].total_cmp(&costs[*b]))
            .expect("non-empty");
        assert_eq!(p.last_outcome(), WeightOutcome::Weighted { nonzero: 1 });
        for (k, w) in props.iter().enumerate() {
            assert_eq!(
                *w,
                if k == best { 1.0 } else { 0.0 },
                "{props:?} costs {costs:?}"
            );
        }
    }
}

#[test]
fn playback_follows_the_recording_by_time_index_and_resets() {
    let s = Sizes::tiny();
    let d = s.dim();
    let traj: Vec<f32> = (0..10 * d).map(|k| (k as f32 * 0.2).sin()).collect();
    let cfg = SamplingConfig::default();
    let mut p = RandomWeights::new(9)
        .playback(&s, &traj, OutputLimits::unbounded(d), cfg)
        .expect("valid");
    assert_eq!(p.name(), "playback");
    let mut first = Vec::new();
    let mut out = vec![0.0; d];
    for k in 0..3 {
        p.update(&follower(k, d), &mut out).expect("valid");
        first.push(p.sample_costs().to_vec());
    }
    // Past the end the target stays on the last row: the run goes on without error.
    for k in 3..25 {
        p.update(&follower(k, d), &mut out).expect("valid");
    }
    p.reset();
    p.update(&follower(0, d), &mut out).expect("valid");
    // After a reset step 0 targets row 1 again: same inputs, same plan, so the costs of the
    // noise-free samples (sample 0 of every primitive) repeat exactly.
    let s_per = p.config().samples_per_primitive;
    for prim in 0..s.primitives {
        assert_eq!(p.sample_costs()[prim * s_per], first[0][prim * s_per]);
    }
    assert!(
        RandomWeights::new(9)
            .playback(
                &s,
                &traj[..d - 1],
                OutputLimits::unbounded(d),
                SamplingConfig::default()
            )
            .is_err(),
        "a trajectory that is not whole states is rejected"
    );
}

#[test]
fn invalid_sampling_config_is_rejected_naming_the_field() {
    let s = Sizes::tiny();
    let cfg = SamplingConfig {
        top_m: 0,
        ..SamplingConfig::default()
    };
    let err = RandomWeights::new(1)
        .sampling(&s, OutputLimits::unbounded(s.dim()), cfg)
        .expect_err("top_m = 0 is invalid");
    assert!(err.to_string().contains("top_m"), "{err}");
}

/// The MC-MPC planners with a bf16, int8 or integer-kernel (int8 × int16) primitive bank, and
/// with the L-to-F MLP on the integer kernel too: every command finite and inside limits that
/// are not binding all the time, proportions summing to 1, and the command within the noise std
/// (0.1) of the f32 planner's with the same seed (same noise stream).
#[test]
fn reduced_precision_banks_give_finite_in_limit_commands() {
    use learn::kernels::Precision;
    let s = Sizes::tiny();
    let d = s.dim();
    let limits = OutputLimits {
        lower: vec![-1.5; d],
        upper: vec![1.5; d],
    };
    let traj: Vec<f32> = (0..30 * d).map(|k| (k as f32 * 0.05).cos()).collect();
    let build = |(bank, l_to_f): (Precision, Precision), playback: bool| -> Box<dyn Planner> {
        let mut rw = RandomWeights::new(5);
        let cfg = SamplingConfig {
            seed: 9,
            primitive_precision: bank,
            l_to_f_precision: l_to_f,
            ..SamplingConfig::default()
        };
        if playback {
            Box::new(rw.playback(&s, &traj, limits.clone(), cfg).expect("valid"))
        } else {
            Box::new(rw.sampling(&s, limits.clone(), cfg).expect("valid"))
        }
    };
    for playback in [false, true] {
        for precision in [
            (Precision::Bf16, Precision::F32),
            (Precision::Int8, Precision::F32),
            (Precision::Int8Int16, Precision::F32),
            (Precision::Int8Int16, Precision::Int8Int16),
        ] {
            let mut p = build(precision, playback);
            let mut reference = build((Precision::F32, Precision::F32), playback);
            let (mut out, mut want) = (vec![0.0; d], vec![0.0; d]);
            let mut worst = 0.0f32;
            for k in 0..40 {
                let f = follower(k, d);
                let sum: f32 = p
                    .update(&f, &mut out)
                    .expect("valid")
                    .primitives
                    .iter()
                    .sum();
                assert!((sum - 1.0).abs() < 1e-4, "proportions sum {sum}");
                reference.update(&f, &mut want).expect("valid");
                for (c, v) in out.iter().enumerate() {
                    assert!(v.is_finite(), "{} {precision:?}: {out:?}", p.name());
                    assert!(
                        *v >= limits.lower[c] && *v <= limits.upper[c],
                        "{} {precision:?}: channel {c} = {v} outside the limits",
                        p.name()
                    );
                }
                for (a, b) in out.iter().zip(&want) {
                    worst = worst.max((a - b).abs());
                }
            }
            let st = p.stats();
            println!(
                "{} {precision:?}: 40 updates, {} clamped, max |command − f32 command| \
                 {worst:.3} (bound 0.1, the noise std; identity normalisation)",
                p.name(),
                st.clamped
            );
            assert!(st.clamped < 40, "limits bound every update: test too weak");
            assert!(worst <= 0.1);
        }
    }
}

#[test]
fn a_helper_thread_gives_bit_identical_commands() {
    use learn::kernels::Precision;
    // Odd counts: 13 primitives (7 here, 6 on the helper), 221 L-to-F rows (64 here).
    let s = Sizes {
        primitives: 13,
        ..Sizes::tiny()
    };
    let d = s.dim();
    let limits = OutputLimits::unbounded(d);
    let traj: Vec<f32> = (0..30 * d).map(|k| (k as f32 * 0.05).cos()).collect();
    for precision in [Precision::F32, Precision::Int8Int16] {
        for playback in [false, true] {
            let build = || {
                let mut rw = RandomWeights::new(21);
                let cfg = SamplingConfig {
                    seed: 4,
                    samples_per_primitive: 17,
                    primitive_precision: precision,
                    l_to_f_precision: precision,
                    ..SamplingConfig::default()
                };
                if playback {
                    rw.playback(&s, &traj, limits.clone(), cfg).expect("valid")
                } else {
                    rw.sampling(&s, limits.clone(), cfg).expect("valid")
                }
            };
            let one = run(Box::new(build()), 25);
            let helped = build().with_helper();
            let copy = helped.clone();
            assert_eq!(
                run(Box::new(helped), 25),
                one,
                "{precision:?}, playback {playback}"
            );
            assert_eq!(run(Box::new(copy), 25), one, "a clone's own helper");
        }
    }
}
