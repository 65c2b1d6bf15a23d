//! Time of one upper-LSTM training batch (loss and gradient, no optimiser step): burn's autodiff
//! (the reference, `learn::train::reference`) against the hand-written back-propagation through
//! time (`learn::train::bptt`), for the plain upper LSTM and the learning-based one with its
//! 30 frozen primitives, at the quick and paper sizes. The batch has the two-object task's
//! shape: 16 whole-episode windows of 400 model steps, 21 state channels, horizon 4, the state
//! read every 32 steps and fed back in between, on random weights and inputs. Both are also
//! checked to give the same loss (within 0.1 %). The learning-based loss is also timed on every
//! 4th step (`proportion_stride`; the burn column is every step). Each bptt batch is also timed split
//! into two chunks of windows on two threads (`batch_chunks` 2, [`bptt::chunked_loss`]), whose
//! loss must agree with the whole batch's within 1e-5.
//!
//! Last, a paper-size primitive library trains with its primitives one after another and on
//! every core at once (same library, checked by its content hash): library wall time and
//! primitive training samples per second.
//!
//! Run: `cargo run --release -p hpm-learn --bin train-bench [-- --reps N]` (median of N
//! batches, 5 by default; the paper-size learning-based batch under burn takes seconds).

use burn::tensor::Device;
use learn::bench::{cpu_model, median_p99};
use learn::kernels::Activation;
use learn::synthetic::demonstrations_of_tasks;
use learn::synthetic::RandomWeights;
use learn::train::bptt::{self, Batch, FlatLstm, PrimitiveBank, RunSpec, Steps, Tapes};
use learn::train::library::train_library_on;
use learn::train::nets::{to_vec, Init, LstmNet, MlpNet};
use learn::train::reference;
use learn::train::{Progress, TrainConfig};
use std::time::Instant;

const DIM: usize = 21;
const STEPS: usize = 400;
const WINDOWS: usize = 16;
const HORIZON: usize = 4;
const PRIMITIVES: usize = 30;

struct Size {
    name: &'static str,
    layers: usize,
    hidden: usize,
    /// Primitive MLP widths, input to output.
    primitive: Vec<usize>,
}

fn median_ms(reps: usize, mut f: impl FnMut() -> f64) -> (f64, f64) {
    let mut loss = 0.0;
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let start = Instant::now();
            loss = f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    (median_p99(&mut t).0, loss)
}

fn main() {
    let reps = std::env::args()
        .skip_while(|a| a != "--reps")
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(5usize)
        .max(1);
    let lower_in = DIM * (1 + HORIZON);
    let sizes = [
        Size {
            name: "quick",
            layers: 2,
            hidden: 32,
            primitive: vec![lower_in, 64, 64, DIM],
        },
        Size {
            name: "paper",
            layers: 10,
            hidden: 80,
            primitive: [vec![lower_in], vec![200; 7], vec![DIM]].concat(),
        },
    ];
    let spec = RunSpec {
        dim: DIM,
        horizon: HORIZON,
        every: 32,
        pull: 0.0,
        residual: true,
    };
    let mut random = RandomWeights::new(11);
    let rows = WINDOWS * STEPS;
    let x = random.uniform(rows * DIM, 1.0);
    let yf = random.uniform(rows * DIM * HORIZON, 0.1);
    let yl = random.uniform(rows * DIM, 0.5);
    let batch = Batch {
        x: &x,
        yf: &yf,
        yl: &yl,
        windows: WINDOWS,
        steps: STEPS,
    };
    println!(
        "upper-LSTM training batch ({WINDOWS} windows × {STEPS} steps, {DIM} channels, horizon \
         {HORIZON}), one thread unless chunked, median of {reps}, on {}",
        cpu_model()
    );
    println!(
        "{:<6} {:<22} {:>10} {:>10} {:>9} {:>12} {:>9} {:>14}",
        "size", "network", "burn ms", "bptt ms", "speed-up", "2 chunks ms", "gain", "steps/s then"
    );
    let device = Device::flex().autodiff();
    for size in &sizes {
        let prims: Vec<MlpNet> = (0..PRIMITIVES)
            .map(|k| MlpNet::new(&size.primitive, &mut Init::new(100 + k as u64), &device))
            .collect();
        for learning in [false, true] {
            let outputs = DIM * HORIZON + if learning { PRIMITIVES } else { 0 };
            let net = LstmNet::new(
                DIM,
                size.hidden,
                size.layers,
                outputs,
                &mut Init::new(3),
                &device,
            );
            let (burn_ms, burn_loss) = median_ms(reps, || {
                let l = if learning {
                    reference::learning_loss(&net, &prims, Activation::Relu, &spec, &batch, &device)
                } else {
                    reference::upper_loss(&net, &spec, &batch, &device)
                };
                let _grads = l.backward();
                f64::from(to_vec(l).expect("reads")[0])
            });
            let flat = FlatLstm::from_net(&net).expect("flat weights");
            let bank =
                learning.then(|| PrimitiveBank::new(&prims, Activation::Relu).expect("bank"));
            let mut grad = vec![0.0; flat.params.len()];
            // One batch's loss and gradient on `steps`, whole and in two chunks on two threads.
            let mut time = |steps: Steps| {
                let bank = bank.as_ref().map(|b| (b, steps));
                [1, 2].map(|chunks| {
                    let mut tapes = Tapes::new(chunks);
                    median_ms(reps, || {
                        bptt::chunked_loss(&flat, &spec, bank, &batch, &mut tapes, Some(&mut grad))
                    })
                })
            };
            let [(bptt_ms, bptt_loss), (halves_ms, halves_loss)] = time(Steps::ALL);
            // Random weights fed back on themselves for 32 steps amplify rounding: a loose check.
            assert!(
                (bptt_loss - burn_loss).abs() <= 1e-3 * burn_loss.abs().max(1e-3),
                "{}: loss {bptt_loss} against burn's {burn_loss}",
                size.name
            );
            assert!(
                (halves_loss - bptt_loss).abs() <= 1e-5 * bptt_loss.abs(),
                "{}: loss in two chunks {halves_loss} against {bptt_loss}",
                size.name
            );
            let row = |network: &str, ms: f64, halves_ms: f64| {
                println!(
                    "{:<6} {:<22} {:>10.1} {:>10.1} {:>8.1}× {:>12.1} {:>8.2}× {:>14.0}",
                    size.name,
                    network,
                    burn_ms,
                    ms,
                    burn_ms / ms,
                    halves_ms,
                    ms / halves_ms,
                    (rows as f64) / (halves_ms / 1e3),
                );
            };
            let name = if learning { "learning-based" } else { "upper" };
            row(name, bptt_ms, halves_ms);
            if bank.is_some() {
                // The proportion loss on every 4th step (`proportion_stride`).
                let [(ms, _), (halves_ms, _)] = time(Steps {
                    stride: 4,
                    offset: 1,
                });
                row("learning-based, 1 in 4", ms, halves_ms);
            }
        }
    }
    primitive_library(reps.min(3));
}

/// Wall time of training a paper-size primitive library (20 primitives of 8×200 and the
/// L-to-F MLP, a few epochs each, on synthetic demonstrations) with its primitives one after
/// another and on every core at once; the two libraries must have the same content hash.
fn primitive_library(reps: usize) {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let config = TrainConfig {
        max_epochs: 3,
        max_epochs_unvalidated: 3,
        batches_per_epoch: 50,
        ..TrainConfig::paper()
    };
    let data = demonstrations_of_tasks(&["prim-a", "prim-b"], 20_000);
    let dir = std::env::temp_dir().join(format!("hpm-train-bench-{}", std::process::id()));
    let run = |threads: usize| {
        let mut hash = String::new();
        let mut ltof_s = 0.0;
        let mut epochs = 0;
        let (ms, _) = median_ms(reps, || {
            let lib = train_library_on(&config, &data, &[0, 1], &dir, Progress::Hidden, threads)
                .expect("library trains");
            hash = lib.report.hash.clone();
            ltof_s = lib.curves.last().map_or(0.0, |c| c.seconds);
            epochs = lib
                .curves
                .iter()
                .rev()
                .skip(1)
                .map(|c| c.train.len())
                .sum::<usize>();
            0.0
        });
        (ms / 1e3, ltof_s, epochs, hash)
    };
    let (serial_s, serial_ltof_s, epochs, serial_hash) = run(1);
    let (parallel_s, parallel_ltof_s, _, parallel_hash) = run(cores);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(
        serial_hash, parallel_hash,
        "the same library on any number of threads"
    );
    let samples = (epochs * config.batches_per_epoch * config.batch_size) as f64;
    println!(
        "\nprimitive library, paper sizes (20 primitives of 8×200 and the L-to-F MLP, 3 epochs \
         of 50 batches of 16 each, synthetic demonstrations), median of {reps}, on {}",
        cpu_model()
    );
    println!(
        "{:<26} {:>10} {:>16}",
        "primitives", "library s", "primitive samples/s"
    );
    for (name, s, ltof_s) in [
        ("one after another".to_string(), serial_s, serial_ltof_s),
        (format!("{cores} at once"), parallel_s, parallel_ltof_s),
    ] {
        println!(
            "{name:<26} {s:>10.2} {:>16.0}",
            samples / (s - ltof_s).max(1e-9)
        );
    }
    println!(
        "speed-up {:.2}× (library), same content hash {serial_hash}",
        serial_s / parallel_s
    );
}
