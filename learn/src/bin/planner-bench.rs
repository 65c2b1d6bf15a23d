//! Per-update latency of each planner, per storage precision of its primitive bank, at paper
//! sizes on one core, next to the machine's limits measured in the same run (peak f32 FMA rate,
//! read bandwidth for each planner's weights) and the planner's ratio to its roofline bound:
//! the sum over its sequential phases (upper LSTM, primitive bank, L-to-F batch) of
//! `max(weight bytes / bandwidth, FMAs / peak)`. For the MC-MPC planners the median time of
//! every phase of the update is printed next to that phase's own bound.
//!
//! Run: `taskset -c 1 cargo run --release -p hpm-learn --no-default-features --bin planner-bench`
//! (`HPM_ISA=portable|avx2|avx512` forces a kernel; `--updates N` sets the sample count).

use learn::bench::{median_p99, peak_fma_per_second, read_bandwidth};
use learn::kernels::{Isa, Precision};
use learn::planner::{OutputLimits, PhaseTimes, Planner, SamplingConfig, SamplingPlanner};
use learn::synthetic::{RandomWeights, Sizes};
use std::time::Instant;

/// A planner under test: MC-MPC planners also report their phase times.
enum Subject {
    Plain(Box<dyn Planner>),
    MonteCarlo(Box<SamplingPlanner>),
}

impl Subject {
    fn planner(&mut self) -> &mut dyn Planner {
        match self {
            Subject::Plain(p) => p.as_mut(),
            Subject::MonteCarlo(p) => p.as_mut(),
        }
    }
}

struct Case {
    label: &'static str,
    precision: Precision,
    subject: Subject,
    /// Sequential phases `(name, weight bytes, FMAs)`: the bound is Σ max(bytes/BW, FMAs/peak).
    phases: Vec<(&'static str, usize, usize)>,
}

/// Bytes the primitive bank streams per update in `precision`: weights, bias and (int8) one
/// scale per output, with outputs padded to the kernel's 8-wide panels.
fn bank_bytes(layers: &[(usize, usize)], primitives: usize, precision: Precision) -> usize {
    let per: usize = layers
        .iter()
        .map(|&(i, o)| {
            let o = o.div_ceil(8) * 8;
            match precision {
                Precision::F32 => i * o * 4 + o * 4,
                Precision::Bf16 => i * o * 2 + o * 4,
                Precision::Int8 => i * o + 2 * o * 4,
            }
        })
        .sum();
    per * primitives
}

fn main() {
    let mut updates = 300usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--updates" {
            updates = args.next().and_then(|v| v.parse().ok()).unwrap_or(updates);
        }
    }
    let s = Sizes::paper();
    let d = s.dim();
    let cfg = SamplingConfig::default();
    let n = s.primitives * cfg.samples_per_primitive;

    // Sizes of each part, for the roofline.
    let lstm_fma = |outs: usize| {
        let mut f = 0;
        let mut n_in = d;
        for _ in 0..s.upper_layers {
            f += (n_in + s.upper_hidden) * 4 * s.upper_hidden;
            n_in = s.upper_hidden;
        }
        f + s.upper_hidden * outs
    };
    let mlp_layers = |n_in: usize, w: usize, layers: usize, out: usize| {
        let mut v = vec![(n_in, w)];
        v.extend(std::iter::repeat_n((w, w), layers - 2));
        v.push((w, out));
        v
    };
    let fma_of = |l: &[(usize, usize)]| l.iter().map(|&(i, o)| i * o).sum::<usize>();
    let lower_layers = mlp_layers(d + s.horizon * d, s.lower_width, s.lower_layers, d);
    let lower = fma_of(&lower_layers);
    let ltof = fma_of(&mlp_layers(2 * d, s.ltof_width, s.ltof_layers, d));
    let upper = lstm_fma(s.horizon * d);
    let upper_l = lstm_fma(s.horizon * d + s.primitives);
    let bytes = |fma: usize| fma * 4;
    let bank = |p: Precision| bank_bytes(&lower_layers, s.primitives, p);

    let lim = || OutputLimits::unbounded(d);
    let mut rw = RandomWeights::new(42);
    let traj: Vec<f32> = (0..2000 * d).map(|k| (k as f32 * 1e-3).sin()).collect();
    let mut cases: Vec<Case> = vec![Case {
        label: "baseline",
        precision: Precision::F32,
        subject: Subject::Plain(Box::new(rw.baseline(&s, lim()))),
        phases: vec![
            ("upper LSTM", bytes(upper), upper),
            (
                "lower MLP",
                bank_bytes(&lower_layers, 1, Precision::F32),
                lower,
            ),
        ],
    }];
    let precisions = [Precision::F32, Precision::Bf16, Precision::Int8];
    for p in precisions {
        cases.push(Case {
            label: "learning",
            precision: p,
            subject: Subject::Plain(Box::new(rw.learning_in(&s, lim(), p))),
            phases: vec![
                ("upper LSTM", bytes(upper_l), upper_l),
                ("primitive bank", bank(p), s.primitives * lower),
            ],
        });
    }
    for p in precisions {
        let c = SamplingConfig {
            primitive_precision: p,
            ..cfg.clone()
        };
        let planner = rw.sampling(&s, lim(), c).expect("valid sizes");
        cases.push(Case {
            label: "sampling",
            precision: p,
            subject: Subject::MonteCarlo(Box::new(planner)),
            phases: vec![
                ("upper LSTM", bytes(upper), upper),
                ("primitive bank", bank(p), s.primitives * lower),
                ("L-to-F batch", bytes(ltof), n * ltof),
            ],
        });
    }
    for p in precisions {
        let c = SamplingConfig {
            primitive_precision: p,
            ..cfg.clone()
        };
        let planner = rw.playback(&s, &traj, lim(), c).expect("valid sizes");
        cases.push(Case {
            label: "playback",
            precision: p,
            subject: Subject::MonteCarlo(Box::new(planner)),
            phases: vec![
                ("primitive bank", bank(p), s.primitives * lower),
                ("L-to-F batch", bytes(ltof), n * ltof),
            ],
        });
    }

    let peak = peak_fma_per_second();
    println!("kernel ISA: {:?}", Isa::from_env_or_detect());
    println!(
        "peak f32 FMA rate (one core, {:?}): {:.1} GFMA/s",
        Isa::detect(),
        peak / 1e9
    );
    println!(
        "paper sizes: J={} n={} P={} upper LSTM {}x{}, lower MLP {}x{}, L-to-F {}x{}, {} samples",
        s.joints,
        s.horizon,
        s.primitives,
        s.upper_layers,
        s.upper_hidden,
        s.lower_layers,
        s.lower_width,
        s.ltof_layers,
        s.ltof_width,
        n
    );
    println!(
        "{:<9} {:<5} {:>9} {:>9} {:>8} {:>9} {:>7} {:>9} {:>9} {:>9} {:>6}",
        "planner",
        "prec",
        "median",
        "p99",
        "weights",
        "read BW",
        "MFMA",
        "t_mem",
        "t_fma",
        "bound",
        "ratio"
    );
    let mut breakdowns = Vec::new();
    for mut c in cases {
        let weight_bytes: usize = c.phases.iter().map(|p| p.1).sum();
        let fmas: usize = c.phases.iter().map(|p| p.2).sum();
        let bw = read_bandwidth(weight_bytes);
        let mut out = vec![0.0f32; d];
        let mut times = Vec::with_capacity(updates);
        let mut phase_times: Vec<PhaseTimes> = Vec::with_capacity(updates);
        for k in 0..updates + 20 {
            let f: Vec<f32> = (0..d).map(|ch| ((k + ch) as f32 * 0.01).sin()).collect();
            let t = Instant::now();
            let ok = c.subject.planner().update(&f, &mut out).is_ok();
            let dt = t.elapsed().as_secs_f64();
            assert!(ok, "planner rejected a valid input");
            if k >= 20 {
                times.push(dt);
                if let Subject::MonteCarlo(p) = &c.subject {
                    phase_times.push(p.last_phase_times());
                }
            }
        }
        let (med, p99) = median_p99(&mut times);
        let phase_bound = |b: usize, f: usize| (b as f64 / bw).max(f as f64 / peak);
        let bound: f64 = c.phases.iter().map(|&(_, b, f)| phase_bound(b, f)).sum();
        println!(
            "{:<9} {:<5} {:>7.3}ms {:>7.3}ms {:>6.1}MB {:>5.1}GB/s {:>7.1} {:>7.3}ms {:>7.3}ms \
             {:>7.3}ms {:>6.2}",
            c.label,
            format!("{:?}", c.precision).to_lowercase(),
            med * 1e3,
            p99 * 1e3,
            weight_bytes as f64 / 1e6,
            bw / 1e9,
            fmas as f64 / 1e6,
            weight_bytes as f64 / bw * 1e3,
            fmas as f64 / peak * 1e3,
            bound * 1e3,
            med / bound
        );
        if !phase_times.is_empty() {
            let col = |get: fn(&PhaseTimes) -> f64| {
                let mut v: Vec<f64> = phase_times.iter().map(get).collect();
                median_p99(&mut v).0
            };
            let measured = [
                col(|p| p.plan),
                col(|p| p.primitives),
                col(|p| p.noise),
                col(|p| p.l_to_f),
                col(|p| p.weighting),
            ];
            let bound_of = |name: &str| {
                c.phases
                    .iter()
                    .find(|p| p.0 == name)
                    .map(|&(_, b, f)| phase_bound(b, f))
            };
            let bounds = [
                bound_of("upper LSTM"),
                bound_of("primitive bank"),
                None,
                bound_of("L-to-F batch"),
                None,
            ];
            breakdowns.push((c.label, c.precision, measured, bounds));
        }
    }
    println!("phase medians of the MC-MPC updates (measured / roofline bound of that phase):");
    let names = ["plan", "prim. bank", "noise", "L-to-F", "weighting"];
    print!("{:<9} {:<5}", "planner", "prec");
    for n in names {
        print!(" {n:>19}");
    }
    println!();
    for (label, precision, measured, bounds) in breakdowns {
        print!("{label:<9} {:<5}", format!("{precision:?}").to_lowercase());
        for (m, b) in measured.iter().zip(bounds) {
            match b {
                Some(b) => print!(" {:>7.3}/{:.3}ms={:<4.1}", m * 1e3, b * 1e3, m / b),
                None => print!(" {:>7.3}ms{:>10}", m * 1e3, ""),
            }
        }
        println!();
    }
    // The L-to-F batch on its own: compute-bound, so its floor is FMAs / peak.
    let mut rw = RandomWeights::new(7);
    let mut l_to_f = rw.mlp(2 * d, s.ltof_width, s.ltof_layers, d, n);
    let x: Vec<f32> = (0..n * 2 * d).map(|k| (k as f32 * 0.01).sin()).collect();
    let mut y = vec![0.0f32; n * d];
    let mut times = Vec::new();
    for _ in 0..updates.min(200) {
        let t = Instant::now();
        l_to_f.forward(&x, n, &mut y);
        times.push(t.elapsed().as_secs_f64());
    }
    let (med, _) = median_p99(&mut times);
    let fma = l_to_f.fma_per_row() * n;
    println!(
        "part: L-to-F on {n} samples ({:.1} M FMAs, compute-bound floor {:.3} ms at peak): \
         median {:.3} ms, {:.1} GFMA/s = {:.0} % of peak",
        fma as f64 / 1e6,
        fma as f64 / peak * 1e3,
        med * 1e3,
        fma as f64 / med / 1e9,
        100.0 * fma as f64 / med / peak
    );
    for precision in precisions {
        let mut bank: Vec<_> = (0..s.primitives)
            .map(|_| {
                rw.mlp(d + s.horizon * d, s.lower_width, s.lower_layers, d, 1)
                    .with_precision(precision)
            })
            .collect();
        let bytes: usize = bank.iter().map(|m| m.weight_bytes()).sum();
        let bw = read_bandwidth(bytes);
        let xin = vec![0.5f32; d + s.horizon * d];
        let mut out = vec![0.0f32; d];
        let mut times = Vec::new();
        for _ in 0..updates.min(100) {
            let t = Instant::now();
            for m in bank.iter_mut() {
                m.forward(&xin, 1, &mut out);
            }
            times.push(t.elapsed().as_secs_f64());
        }
        let (med, _) = median_p99(&mut times);
        let fma = s.primitives * lower;
        println!(
            "part: primitive bank {precision:?} ({:.1} MB): median {:.3} ms = {:.1} GB/s, \
             {:.1} GFMA/s; read bandwidth for that size {:.1} GB/s",
            bytes as f64 / 1e6,
            med * 1e3,
            bytes as f64 / med / 1e9,
            fma as f64 / med / 1e9,
            bw / 1e9
        );
    }
    println!(
        "bound = Σ over sequential phases (upper LSTM, primitive bank, L-to-F batch) of \
         max(bytes / read BW, FMAs / peak); ratio = median / bound (1.0 = roofline)."
    );
}
