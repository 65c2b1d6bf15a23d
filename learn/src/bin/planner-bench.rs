//! Per-update latency of each planner, per precision of its primitive bank (and, for the MC-MPC
//! planners, of its L-to-F MLP), at paper sizes on one core, next to the machine's limits
//! measured in the same run (peak f32 FMA rate, peak int16 multiply-accumulate rate of the
//! integer kernel, read bandwidth for each planner's weights) and the planner's ratio to its
//! roofline bound: the sum over its sequential phases (upper LSTM, primitive bank, L-to-F batch)
//! of `max(weight bytes / bandwidth, MACs / peak)`, the peak being the integer one for phases
//! computed in integers (`i8i16`). For the MC-MPC planners the median time of every phase of
//! the update is printed next to that phase's own bound.
//!
//! Rows `+h` run the MC-MPC planner with its helper thread on a second core
//! (`SamplingPlanner::with_helper`); their roofline bound is still one core's.
//!
//! Run: `taskset -c 1 cargo run --release -p hpm-learn --no-default-features --bin planner-bench`
//! (`taskset -c 0,1` for the `+h` rows to get their second core)
//! (`HPM_ISA=portable|avx2|avx512` forces a kernel; `--updates N` sets the sample count).
//!
//! Every row ends with a fingerprint of the planner's outputs over its updates. With
//! `--flush-subnormals` (x86-64) the whole run, helper threads included, flushes subnormal
//! numbers to zero (FTZ and DAZ): fingerprints equal to a plain run's show that no subnormal
//! arose in the planners' arithmetic, so it cannot be what a CPU with slow subnormals spends
//! its time on.
//!
//! `--primitive-sweep 30,50,60,80,100` prints only the sampling-based update per primitive
//! count (what a library edited by `hpm primitives add|remove` costs per update), in f32 and
//! in the integer kernels, beside the first count's as the ratio's baseline.

use learn::bench::{median_p99, peak_fma_per_second, peak_int_mac_per_second, read_bandwidth};
use learn::kernels::{Isa, Mlp, Precision};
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

/// One sequential phase of an update, for the roofline.
#[derive(Clone, Copy)]
struct Phase {
    name: &'static str,
    /// Weight bytes streamed.
    bytes: usize,
    /// Multiply-adds.
    macs: usize,
    /// Computed in integers (bounded by the integer peak) rather than f32 FMAs.
    integer: bool,
}

impl Phase {
    fn new(name: &'static str, bytes: usize, macs: usize, precision: Precision) -> Self {
        Self {
            name,
            bytes,
            macs,
            integer: precision == Precision::Int8Int16,
        }
    }
}

struct Case {
    label: &'static str,
    /// Precision of the primitive bank (or the baseline's lower MLP).
    bank: Precision,
    /// Precision of the L-to-F MLP (MC-MPC planners only).
    l_to_f: Option<Precision>,
    subject: Subject,
    phases: Vec<Phase>,
}

/// Short column name of a precision.
fn short(p: Precision) -> &'static str {
    match p {
        Precision::F32 => "f32",
        Precision::Bf16 => "bf16",
        Precision::Int8 => "int8",
        Precision::Int8Int16 => "i8i16",
    }
}

/// Bytes `copies` MLPs with these `(inputs, outputs)` layers stream per forward pass in
/// `precision`: weights, bias and (int8) one scale per output, outputs padded to the kernels'
/// 8-wide panels (and inputs to pairs for the integer kernel).
fn mlp_bytes(layers: &[(usize, usize)], copies: usize, precision: Precision) -> usize {
    let per: usize = layers
        .iter()
        .map(|&(i, o)| {
            let o = o.div_ceil(8) * 8;
            match precision {
                Precision::F32 => i * o * 4 + o * 4,
                Precision::Bf16 => i * o * 2 + o * 4,
                Precision::Int8 => i * o + 2 * o * 4,
                Precision::Int8Int16 => i.div_ceil(2) * 2 * o + 2 * o * 4,
            }
        })
        .sum();
    per * copies
}

/// Peak rates measured in this run, per second.
struct Peaks {
    fma: f64,
    int_mac: f64,
}

impl Peaks {
    /// `max(bytes / bw, macs / peak)` of one phase, seconds.
    fn bound(&self, p: &Phase, bw: f64) -> f64 {
        let peak = if p.integer { self.int_mac } else { self.fma };
        (p.bytes as f64 / bw).max(p.macs as f64 / peak)
    }
}

/// Median and p99 of the sampling-based update at paper sizes with `p` primitives, s.
fn sampling_update(p: usize, precision: Precision, updates: usize) -> (f64, f64) {
    let s = Sizes {
        primitives: p,
        ..Sizes::paper()
    };
    let d = s.dim();
    let c = SamplingConfig {
        primitive_precision: precision,
        l_to_f_precision: precision,
        ..SamplingConfig::default()
    };
    let mut planner = RandomWeights::new(42)
        .sampling(&s, OutputLimits::unbounded(d), c)
        .expect("valid sizes");
    let mut out = vec![0.0f32; d];
    let mut times = Vec::with_capacity(updates);
    for k in 0..updates + 20 {
        let f: Vec<f32> = (0..d).map(|ch| ((k + ch) as f32 * 0.01).sin()).collect();
        let t = Instant::now();
        planner.update(&f, &mut out).expect("valid input");
        if k >= 20 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    median_p99(&mut times)
}

/// `--primitive-sweep`: the sampling-based update per primitive count.
fn primitive_sweep(counts: &[usize], updates: usize) {
    println!("CPU: {}", learn::bench::cpu_model());
    println!("kernel ISA: {:?}", Isa::from_env_or_detect());
    if learn::bench::flushes_subnormals() {
        println!("subnormals flushed to zero (FTZ, DAZ)");
    }
    println!(
        "sampling-based update at paper sizes per primitive count ({} samples per primitive), \
         {updates} updates each; ratio to {} primitives",
        SamplingConfig::default().samples_per_primitive,
        counts.first().copied().unwrap_or(0)
    );
    println!(
        "{:>10} {:<5} {:>9} {:>9} {:>6}",
        "primitives", "prec", "median", "p99", "ratio"
    );
    for precision in [Precision::F32, Precision::Int8Int16] {
        let mut base = None;
        for &p in counts {
            let (med, p99) = sampling_update(p, precision, updates);
            let b = *base.get_or_insert(med);
            println!(
                "{p:>10} {:<5} {:>7.3}ms {:>7.3}ms {:>6.2}",
                short(precision),
                med * 1e3,
                p99 * 1e3,
                med / b
            );
        }
    }
}

fn main() {
    if std::env::args().any(|a| a == "--flush-subnormals") {
        learn::bench::with_subnormals_flushed(run)
            .expect("--flush-subnormals: no SSE control register to set on this CPU");
    } else {
        run();
    }
}

fn run() {
    let mut updates = 300usize;
    let mut sweep: Option<Vec<usize>> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--updates" {
            updates = args.next().and_then(|v| v.parse().ok()).unwrap_or(updates);
        } else if a == "--primitive-sweep" {
            let counts = args.next().unwrap_or_default();
            sweep = Some(
                counts
                    .split(',')
                    .filter_map(|c| c.trim().parse().ok())
                    .filter(|&c| c > 0)
                    .collect(),
            );
        }
    }
    if let Some(counts) = sweep {
        primitive_sweep(&counts, updates);
        return;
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
    let ltof_layers = mlp_layers(2 * d, s.ltof_width, s.ltof_layers, d);
    let lower = fma_of(&lower_layers);
    let ltof = fma_of(&ltof_layers);
    let upper = lstm_fma(s.horizon * d);
    let upper_l = lstm_fma(s.horizon * d + s.primitives);
    let f32_bytes = |fma: usize| fma * 4;
    let upper_phase = |macs: usize| Phase::new("upper LSTM", f32_bytes(macs), macs, Precision::F32);
    let bank_phase = |p: Precision| {
        Phase::new(
            "primitive bank",
            mlp_bytes(&lower_layers, s.primitives, p),
            s.primitives * lower,
            p,
        )
    };
    let ltof_phase =
        |p: Precision| Phase::new("L-to-F batch", mlp_bytes(&ltof_layers, 1, p), n * ltof, p);

    let lim = || OutputLimits::unbounded(d);
    let mut rw = RandomWeights::new(42);
    let traj: Vec<f32> = (0..2000 * d).map(|k| (k as f32 * 1e-3).sin()).collect();
    let mut cases: Vec<Case> = vec![Case {
        label: "baseline",
        bank: Precision::F32,
        l_to_f: None,
        subject: Subject::Plain(Box::new(rw.baseline(&s, lim()))),
        phases: vec![
            upper_phase(upper),
            Phase::new(
                "lower MLP",
                mlp_bytes(&lower_layers, 1, Precision::F32),
                lower,
                Precision::F32,
            ),
        ],
    }];
    let precisions = [
        Precision::F32,
        Precision::Bf16,
        Precision::Int8,
        Precision::Int8Int16,
    ];
    for p in precisions {
        cases.push(Case {
            label: "learning",
            bank: p,
            l_to_f: None,
            subject: Subject::Plain(Box::new(rw.learning_in(&s, lim(), p))),
            phases: vec![upper_phase(upper_l), bank_phase(p)],
        });
    }
    // (bank, L-to-F) precisions of the MC-MPC planners.
    let mut combos: Vec<(Precision, Precision)> =
        precisions.iter().map(|&p| (p, Precision::F32)).collect();
    combos.push((Precision::Int8Int16, Precision::Int8Int16));
    for playback in [false, true] {
        for &(bank, l_to_f) in &combos {
            let c = SamplingConfig {
                primitive_precision: bank,
                l_to_f_precision: l_to_f,
                ..cfg.clone()
            };
            let (label, planner, mut phases) = if playback {
                let planner = rw.playback(&s, &traj, lim(), c).expect("valid sizes");
                ("playback", planner, vec![])
            } else {
                let planner = rw.sampling(&s, lim(), c).expect("valid sizes");
                ("sampling", planner, vec![upper_phase(upper)])
            };
            phases.push(bank_phase(bank));
            phases.push(ltof_phase(l_to_f));
            cases.push(Case {
                label,
                bank,
                l_to_f: Some(l_to_f),
                subject: Subject::MonteCarlo(Box::new(planner.clone())),
                phases: phases.clone(),
            });
            // The same planner with a helper thread on a second core (full and integer
            // precision only).
            if bank == l_to_f {
                cases.push(Case {
                    label: if playback { "playback+h" } else { "sampling+h" },
                    bank,
                    l_to_f: Some(l_to_f),
                    subject: Subject::MonteCarlo(Box::new(planner.with_helper())),
                    phases,
                });
            }
        }
    }

    let peaks = Peaks {
        fma: peak_fma_per_second(),
        int_mac: peak_int_mac_per_second(),
    };
    println!("CPU: {}", learn::bench::cpu_model());
    println!("kernel ISA: {:?}", Isa::from_env_or_detect());
    if learn::bench::flushes_subnormals() {
        println!("subnormals flushed to zero (FTZ, DAZ)");
    }
    println!(
        "peak f32 FMA rate (one core, {:?}): {:.1} GFMA/s; peak int16 MAC rate (vpmaddwd): \
         {:.1} GMAC/s",
        Isa::detect(),
        peaks.fma / 1e9,
        peaks.int_mac / 1e9
    );
    // The probe checked against the hardware: a core with one or two FMA units does 8–32
    // f32 FMAs per cycle with AVX2 or AVX-512 (turbo clocks run above the nominal one).
    if let Some(hz) = learn::bench::nominal_clock_hz() {
        let per_cycle = peaks.fma / hz;
        println!(
            "  = {per_cycle:.1} f32 FMA per cycle at the nominal {:.2} GHz",
            hz / 1e9
        );
        if matches!(Isa::detect(), Isa::Avx512 | Isa::Avx2Fma) && per_cycle < 4.0 {
            println!(
                "  WARNING: far below what the CPU can do (8-32 per cycle): the f32 ratios to \
                 that peak below are not meaningful"
            );
        }
    }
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
        "{:<9} {:<5} {:<5} {:>9} {:>9} {:>8} {:>9} {:>7} {:>9} {:>9} {:>9} {:>6} {:>16}",
        "planner",
        "bank",
        "LtoF",
        "median",
        "p99",
        "weights",
        "read BW",
        "MMAC",
        "t_mem",
        "t_mac",
        "bound",
        "ratio",
        "outputs"
    );
    let mut breakdowns = Vec::new();
    for mut c in cases {
        let weight_bytes: usize = c.phases.iter().map(|p| p.bytes).sum();
        let macs: usize = c.phases.iter().map(|p| p.macs).sum();
        let t_mac: f64 = c
            .phases
            .iter()
            .map(|p| p.macs as f64 / if p.integer { peaks.int_mac } else { peaks.fma })
            .sum();
        let bw = read_bandwidth(weight_bytes);
        let mut out = vec![0.0f32; d];
        let mut times = Vec::with_capacity(updates);
        let mut phase_times: Vec<PhaseTimes> = Vec::with_capacity(updates);
        let mut fingerprint = learn::bench::FNV_START;
        for k in 0..updates + 20 {
            let f: Vec<f32> = (0..d).map(|ch| ((k + ch) as f32 * 0.01).sin()).collect();
            let t = Instant::now();
            let ok = c.subject.planner().update(&f, &mut out).is_ok();
            let dt = t.elapsed().as_secs_f64();
            assert!(ok, "planner rejected a valid input");
            for v in &out {
                fingerprint = learn::bench::fnv1a(fingerprint, &v.to_le_bytes());
            }
            if k >= 20 {
                times.push(dt);
                if let Subject::MonteCarlo(p) = &c.subject {
                    phase_times.push(p.last_phase_times());
                }
            }
        }
        let (med, p99) = median_p99(&mut times);
        let bound: f64 = c.phases.iter().map(|p| peaks.bound(p, bw)).sum();
        println!(
            "{:<9} {:<5} {:<5} {:>7.3}ms {:>7.3}ms {:>6.1}MB {:>5.1}GB/s {:>7.1} {:>7.3}ms \
             {:>7.3}ms {:>7.3}ms {:>6.2} {fingerprint:016x}",
            c.label,
            short(c.bank),
            c.l_to_f.map_or("-", short),
            med * 1e3,
            p99 * 1e3,
            weight_bytes as f64 / 1e6,
            bw / 1e9,
            macs as f64 / 1e6,
            weight_bytes as f64 / bw * 1e3,
            t_mac * 1e3,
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
                    .find(|p| p.name == name)
                    .map(|p| peaks.bound(p, bw))
            };
            let bounds = [
                bound_of("upper LSTM"),
                bound_of("primitive bank"),
                None,
                bound_of("L-to-F batch"),
                None,
            ];
            breakdowns.push((c.label, c.bank, c.l_to_f, measured, bounds));
        }
    }
    println!("phase medians of the MC-MPC updates (measured / roofline bound of that phase):");
    let names = ["plan", "prim. bank", "noise", "L-to-F", "weighting"];
    print!("{:<9} {:<5} {:<5}", "planner", "bank", "LtoF");
    for n in names {
        print!(" {n:>19}");
    }
    println!();
    for (label, bank, l_to_f, measured, bounds) in breakdowns {
        print!(
            "{label:<9} {:<5} {:<5}",
            short(bank),
            l_to_f.map_or("-", short)
        );
        for (m, b) in measured.iter().zip(bounds) {
            match b {
                Some(b) => print!(" {:>7.3}/{:.3}ms={:<4.1}", m * 1e3, b * 1e3, m / b),
                None => print!(" {:>7.3}ms{:>10}", m * 1e3, ""),
            }
        }
        println!();
    }
    // The L-to-F batch on its own: compute-bound, so its floor is MACs / peak of its kind.
    let x: Vec<f32> = (0..n * 2 * d).map(|k| (k as f32 * 0.01).sin()).collect();
    let mut y = vec![0.0f32; n * d];
    for precision in [Precision::F32, Precision::Int8Int16] {
        let mut rw = RandomWeights::new(7);
        let mut l_to_f = rw
            .mlp(2 * d, s.ltof_width, s.ltof_layers, d, n)
            .with_precision(precision);
        let med = time_median(updates.min(200), || l_to_f.forward(&x, n, &mut y));
        let mac = l_to_f.fma_per_row() * n;
        let (peak, unit) = if precision == Precision::Int8Int16 {
            (peaks.int_mac, "integer")
        } else {
            (peaks.fma, "f32")
        };
        println!(
            "part: L-to-F {} on {n} samples ({:.1} M MACs, compute-bound floor {:.3} ms at the \
             {unit} peak): median {:.3} ms, {:.1} GMAC/s = {:.0} % of that peak",
            short(precision),
            mac as f64 / 1e6,
            mac as f64 / peak * 1e3,
            med * 1e3,
            mac as f64 / med / 1e9,
            100.0 * mac as f64 / med / peak
        );
    }
    for precision in precisions {
        let mut bank: Vec<Mlp> = (0..s.primitives)
            .map(|_| {
                rw.mlp(d + s.horizon * d, s.lower_width, s.lower_layers, d, 1)
                    .with_precision(precision)
            })
            .collect();
        let bytes: usize = bank.iter().map(|m| m.weight_bytes()).sum();
        let bw = read_bandwidth(bytes);
        let xin = vec![0.5f32; d + s.horizon * d];
        let mut out = vec![0.0f32; d];
        let med = time_median(updates.min(100), || {
            for m in bank.iter_mut() {
                m.forward(&xin, 1, &mut out);
            }
        });
        let fma = s.primitives * lower;
        println!(
            "part: primitive bank {} ({:.1} MB): median {:.3} ms = {:.1} GB/s, {:.1} GMAC/s; \
             read bandwidth for that size {:.1} GB/s (floor {:.3} ms)",
            short(precision),
            bytes as f64 / 1e6,
            med * 1e3,
            bytes as f64 / med / 1e9,
            fma as f64 / med / 1e9,
            bw / 1e9,
            bytes as f64 / bw * 1e3
        );
    }
    println!(
        "bound = Σ over sequential phases (upper LSTM, primitive bank, L-to-F batch) of \
         max(bytes / read BW, MACs / peak), the integer peak for i8i16 phases; \
         ratio = median / bound (1.0 = roofline)."
    );
}

/// Median wall time of `runs` calls of `f`, seconds.
fn time_median(runs: usize, mut f: impl FnMut()) -> f64 {
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = Instant::now();
        f();
        times.push(t.elapsed().as_secs_f64());
    }
    median_p99(&mut times).0
}
