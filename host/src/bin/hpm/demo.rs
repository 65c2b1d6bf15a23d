//! `hpm demo` (part of the `hpm` binary): the paper's experiment end to end on the emulated
//! rig — record the five primitive demonstrations and the validation-task demonstrations with
//! the scripted operator, train every model per validation task, evaluate the four planners
//! on both validation tasks with their execution objects, and write a report (Markdown table
//! in the paper's form with Wilson 95 % intervals, trajectory, proportion and success-rate
//! PNGs, every JSON report).

use crate::eval::{eval, EvalJob};
use crate::record::record;
use crate::train::{train, train_config};
use anyhow::{Context, Result};
use clap::Args;
use host::report::{markdown_table, plot_proportions, plot_rates, Cell, Table};
use host::wiring::RigArgs;
use learn::model::PlannerKind;
use learn::train::Progress;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

/// The primitive demonstrations (DESIGN §1: five pick-and-place primitives).
const PRIMITIVE_TASKS: [&str; 5] = [
    "pick-place-left-to-right",
    "pick-place-right-to-left",
    "pick-place-front-to-back",
    "pick-place-right-bottom-to-left-upper",
    "pick-place-right-upper-to-left-bottom",
];
/// The validation tasks, in the paper's column order, with their short column names.
const TARGET_TASKS: [(&str, &str); 2] = [
    ("validation-right-to-left", "right-to-left"),
    ("validation-two-object", "two-object"),
];
/// The planners evaluated, in the paper's row order; `replay` (no model: the stored
/// demonstration's leader replayed) is the ceiling of what the rig allows with that
/// demonstration.
const PLANNERS: [PlannerKind; 5] = PlannerKind::ALL;

/// Options of `hpm demo`.
#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// Output folder: dataset, models, evaluation trials, report.
    #[arg(long, default_value = "demo-out")]
    out: PathBuf,
    /// Model sizes: `quick` (small networks) or `paper` (the paper's sizes; hours).
    #[arg(long, default_value = "quick", value_parser = host::setup::preset_parser())]
    preset: String,
    /// Tiny networks, one demonstration per task, two trials per cell and the ideal current
    /// loop: checks that the whole pipeline is wired (CI), says nothing about the method.
    #[arg(long)]
    smoke: bool,
    /// Trials per planner and task (default 20; 2 with --smoke).
    #[arg(long, value_parser = host::setup::count)]
    trials: Option<usize>,
    /// Demonstrations recorded per primitive task.
    #[arg(long, default_value_t = 1, value_parser = host::setup::count)]
    primitive_demos: usize,
    /// Demonstrations recorded per validation task (default 8; 1 with --smoke). With 3 the
    /// quick preset succeeded in no cell (session-4 note), with 8 in some.
    #[arg(long, value_parser = host::setup::count)]
    target_demos: Option<usize>,
    /// Seed of everything (recording, training, trials).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Rig: skip the 20 kHz FOC emulation (torque = iq·kt·gear). Faster; the report says so.
    #[arg(long)]
    ideal_current_loop: bool,
    /// Robot description file.
    #[arg(long, default_value = "robots/crane-x7.toml")]
    robot: PathBuf,
    /// Models trained per validation task, with training seeds `--seed`, `--seed` + 1, …:
    /// each cell pools their trials (Wilson interval over N × trials) and the report lists
    /// every seed's rate.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=100))]
    training_seeds: u64,
    /// Trainings and evaluation cells run at once (default: the machine's cores). The
    /// results do not depend on it.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    jobs: Option<u64>,
}

/// One model the demo trained.
struct Trained {
    /// Index into [`TARGET_TASKS`].
    task: usize,
    /// Training seed.
    seed: u64,
    /// Model folder.
    dir: PathBuf,
    /// Its open-loop errors on the held-out episodes.
    held_out: Vec<learn::model::HeldOutError>,
}

/// What a demo job finished.
enum Done {
    Trained(Trained),
    Evaluated(Box<Evaluated>),
}

/// One evaluated cell of one model.
struct Evaluated {
    /// The model's training seed.
    seed: u64,
    report: host::eval::EvalReport,
    /// The first trial's proportions.
    trace: host::eval::ProportionTrace,
}

/// The sub-folder of a model and of its trials when several training seeds run (`seed-S`),
/// else none.
fn seed_tag(seed: u64, several: bool) -> String {
    if several {
        format!("seed-{seed}")
    } else {
        String::new()
    }
}

/// Where the model of `task` trained with `seed` goes: `models/<task>`, or
/// `models/<task>/seed-<seed>` when several training seeds run.
fn model_dir(out: &Path, task: &str, seed: u64, several: bool) -> PathBuf {
    let dir = out.join("models").join(task);
    if several {
        dir.join(seed_tag(seed, several))
    } else {
        dir
    }
}

/// The training configuration of the demo's preset for `task` (`None`: the primitive
/// library) and `seed`; `--smoke` shrinks every network to a few units and batches.
fn demo_config(
    args: &DemoArgs,
    task: Option<&str>,
    seed: u64,
) -> Result<learn::train::TrainConfig> {
    let mut cfg = train_config(
        &args.preset,
        None,
        task.map(str::to_string),
        Some(&PRIMITIVE_TASKS.join(",")),
        "success",
    )?;
    cfg.seed = seed;
    if args.smoke {
        cfg.max_epochs = 1;
        cfg.batches_per_epoch = 2;
        cfg.validation_batches = 1;
        cfg.upper.layers = 1;
        cfg.upper.hidden = 8;
        cfg.lower.layers = 2;
        cfg.lower.width = 8;
        cfg.l_to_f.layers = 2;
        cfg.l_to_f.width = 8;
    }
    Ok(cfg)
}

/// Folder name, under `models/`, of the primitive libraries.
const LIBRARY_DIR: &str = "primitives";

/// Runs the whole experiment (see the module docs).
pub async fn run(args: DemoArgs) -> Result<()> {
    let started = Instant::now();
    let trials = args.trials.unwrap_or(if args.smoke { 2 } else { 20 });
    let target_demos = args.target_demos.unwrap_or(if args.smoke { 1 } else { 8 });
    let mut args = args;
    args.ideal_current_loop |= args.smoke;
    let out = args.out.clone();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let dataset = out.join("dataset");
    let rig_text = if args.ideal_current_loop {
        "IDEAL current loop (torque = iq·kt·gear, no 20 kHz FOC emulation)"
    } else {
        "full electrical emulation (20 kHz FOC on the emulated PMSM + inverter)"
    };
    println!(
        "hpm demo: preset {}{}, {trials} trials per cell, rig: {rig_text}; output {}",
        args.preset,
        if args.smoke { " (smoke)" } else { "" },
        out.display()
    );

    // 1. Demonstrations (skipped when the dataset already holds them: re-running resumes).
    let t_record = Instant::now();
    let have = existing_episodes(&dataset);
    let mut plan: Vec<(String, usize)> = PRIMITIVE_TASKS
        .iter()
        .map(|t| (t.to_string(), args.primitive_demos))
        .collect();
    plan.extend(TARGET_TASKS.iter().map(|t| (t.0.to_string(), target_demos)));
    for (k, (task, n)) in plan.iter().enumerate() {
        let missing = n.saturating_sub(have.iter().filter(|t| *t == task).count());
        if missing == 0 {
            continue;
        }
        println!("[1/4] recording {missing} demonstration(s) of {task}");
        let seed = args.seed.wrapping_mul(1000).wrapping_add(100 * k as u64);
        let rig = RigArgs::on_the_rig(args.robot.clone(), seed, args.ideal_current_loop);
        record(
            rig,
            PathBuf::from(format!("tasks/{task}.toml")),
            missing,
            dataset.clone(),
            None,
        )
        .await
        .with_context(|| format!("recording {task}"))?;
    }
    let record_s = t_record.elapsed().as_secs_f64();

    // 2–3. Models, one per validation task and training seed, and their closed-loop trials:
    // `jobs` at a time, a model's cells queued as soon as it is trained (behind the
    // trainings still waiting). Every model runs the same trial seeds; `replay` uses no
    // trained network, so it runs once per task.
    let t_train = Instant::now();
    let several = args.training_seeds > 1;
    let seeds: Vec<u64> = (0..args.training_seeds)
        .map(|i| args.seed.wrapping_add(i))
        .collect();
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |j| j as usize,
    );
    let limit = Arc::new(Semaphore::new(jobs));
    let progress = if jobs == 1 {
        Progress::Bars
    } else {
        Progress::Hidden
    };
    // One primitive library per training seed, shared by both validation tasks' models.
    let t_library = Instant::now();
    let mut libraries = Vec::new();
    for &seed in &seeds {
        let cfg = demo_config(&args, None, seed)?;
        // Beside the task models, as if a task: `models/primitives[/seed-N]`.
        let dir = model_dir(&out, LIBRARY_DIR, seed, several);
        println!("[2/4] training the primitive library (training seed {seed})");
        let report =
            crate::primitives::train_library(cfg, dataset.clone(), dir.clone(), progress).await?;
        libraries.push((seed, dir, report.seconds));
    }
    let library_s = t_library.elapsed().as_secs_f64();
    let mut set: JoinSet<Result<Done>> = JoinSet::new();
    for (t, (task, _)) in TARGET_TASKS.iter().enumerate() {
        for (seed, lib, _) in libraries.iter().cloned() {
            let cfg = demo_config(&args, Some(task), seed)?;
            let dir = model_dir(&out, task, seed, several);
            let (dataset, limit) = (dataset.clone(), limit.clone());
            set.spawn(async move {
                let _turn = limit.acquire_owned().await?;
                println!("[2/4] training the models for {task} (training seed {seed})");
                let report = train(cfg, dataset, Some(lib), dir.clone(), progress).await?;
                Ok(Done::Trained(Trained {
                    task: t,
                    seed,
                    dir,
                    held_out: report.held_out,
                }))
            });
        }
    }
    let (mut models, mut evaluated) = (Vec::new(), Vec::new());
    let mut train_s = 0.0;
    while let Some(done) = set.join_next().await {
        let m = match done.context("demo task")?? {
            Done::Evaluated(e) => {
                evaluated.push(*e);
                continue;
            }
            Done::Trained(m) => m,
        };
        let task = TARGET_TASKS[m.task].0;
        for kind in PLANNERS {
            if kind == PlannerKind::Replay && m.seed != args.seed {
                continue;
            }
            let planner = kind.name();
            let tag = seed_tag(m.seed, several);
            let job = EvalJob {
                robot: args.robot.clone(),
                task: PathBuf::from(format!("tasks/{task}.toml")),
                variant: Some("execution".into()),
                model: m.dir.clone(),
                primitives: None,
                planner: kind,
                trials,
                seed: args.seed.wrapping_mul(1_000_003).wrapping_add(7),
                ideal_current_loop: args.ideal_current_loop,
                record: Some(out.join("eval").join(task).join(&tag).join(planner)),
                sampling: learn::planner::SamplingConfig::default(),
                hold: host::command_ramp::Hold::Step,
                bar: jobs == 1,
                // The demo records every trial and already runs `jobs` cells at once.
                jobs: 1,
            };
            let name = if several {
                format!("{task}-{planner}-{tag}.json")
            } else {
                format!("{task}-{planner}.json")
            };
            let json = out.join("eval").join(name);
            let (limit, seed) = (limit.clone(), m.seed);
            set.spawn(async move {
                let _turn = limit.acquire_owned().await?;
                println!(
                    "[3/4] evaluating {planner} on {task} (training seed {seed}): {trials} trials"
                );
                let (report, trace) = eval(&job, Some(json)).await?;
                Ok(Done::Evaluated(Box::new(Evaluated {
                    seed,
                    report,
                    trace,
                })))
            });
        }
        models.push(m);
        if models.len() == TARGET_TASKS.len() * seeds.len() {
            train_s = t_train.elapsed().as_secs_f64();
        }
    }
    models.sort_by_key(|m| (m.task, m.seed));
    let order = |e: &Evaluated| {
        let task = TARGET_TASKS.iter().position(|t| t.0 == e.report.task);
        let planner = PLANNERS.iter().position(|p| p.name() == e.report.planner);
        (task, e.seed, planner)
    };
    evaluated.sort_by_key(order);
    let eval_s = t_train.elapsed().as_secs_f64() - train_s;

    // 4. Report.
    println!("[4/4] writing the report");
    let columns: Vec<String> = TARGET_TASKS.iter().map(|t| t.1.to_string()).collect();
    let cells = |kind: &PlannerKind, task: &str| {
        evaluated
            .iter()
            .filter(|e| e.report.planner == kind.name() && e.report.task == task)
            .collect::<Vec<_>>()
    };
    let table: Table = PLANNERS
        .iter()
        .map(|kind| {
            let row = TARGET_TASKS
                .iter()
                .map(|(task, _)| {
                    let runs = cells(kind, task);
                    let successes = runs.iter().map(|e| e.report.successes).sum();
                    let n = runs.iter().map(|e| e.report.trials).sum();
                    (n > 0).then(|| Cell {
                        successes,
                        trials: n,
                        wilson95: host::eval::wilson95(successes, n),
                    })
                })
                .collect();
            (kind.name().to_string(), row)
        })
        .collect();
    let md_table = markdown_table(&columns, &table);
    println!("\n{md_table}");
    let per_seed = several.then(|| {
        let mut t = format!("| planner | {} |\n|---|", columns.join(" | "));
        t += &"---|".repeat(columns.len());
        for kind in PLANNERS {
            let _ = write!(t, "\n| {} |", kind.name());
            for (task, _) in TARGET_TASKS {
                let runs: Vec<String> = cells(&kind, task)
                    .iter()
                    .map(|e| format!("{}/{}", e.report.successes, e.report.trials))
                    .collect();
                let _ = write!(t, " {} |", runs.join(" · "));
            }
        }
        t
    });
    let figures = out.join("figures");
    std::fs::create_dir_all(&figures).with_context(|| format!("creating {}", figures.display()))?;
    let mut images = Vec::new();
    let rates = figures.join("success-rates.png");
    match plot_rates(&rates, &columns, &table) {
        Ok(()) => images.push(("Success rates", rates)),
        Err(e) => tracing::warn!("{}: {e}", rates.display()),
    }
    for e in evaluated.iter().filter(|e| e.seed == args.seed) {
        let (task, planner) = (&e.report.task, &e.report.planner);
        if planner == "baseline" || !task.ends_with("two-object") {
            continue;
        }
        let file = figures.join(format!("proportions-{task}-{planner}.png"));
        match plot_proportions(&file, &format!("{planner} on {task}, trial 0"), &e.trace) {
            Ok(()) => images.push(("Proportions", file)),
            Err(e) => tracing::warn!("{}: {e}", file.display()),
        }
    }
    let trial_dir = out
        .join("eval")
        .join("validation-two-object")
        .join(seed_tag(args.seed, several))
        .join("sampling");
    match host::plot::plot_episode(&trial_dir, 0, &figures) {
        Ok(files) => images.extend(
            files
                .into_iter()
                .map(|f| ("Trial 0 of sampling on two-object", f)),
        ),
        Err(e) => tracing::warn!("trajectory plots: {e}"),
    }
    let held_out: Vec<(String, Vec<learn::model::HeldOutError>)> = models
        .into_iter()
        .map(|m| {
            let task = TARGET_TASKS[m.task].0;
            let label = if several {
                format!("{task}, training seed {}", m.seed)
            } else {
                task.to_string()
            };
            (label, m.held_out)
        })
        .collect();
    let reports: Vec<host::eval::EvalReport> = evaluated.into_iter().map(|e| e.report).collect();
    let total_s = started.elapsed().as_secs_f64();
    let md = report_markdown(
        &args,
        trials,
        target_demos,
        rig_text,
        &md_table,
        per_seed.as_deref(),
        &held_out,
        &library_section(&out, &libraries, library_s, several)?,
        &reports,
        &images,
        &out,
        jobs,
        [record_s, train_s, eval_s, total_s],
    );
    let path = out.join("report.md");
    learn::model::store::write_atomic(&path, md.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    println!(
        "report {} (record {record_s:.0} s, until the last model was trained {train_s:.0} s, evaluation after that {eval_s:.0} s, total {total_s:.0} s)",
        path.display()
    );
    Ok(())
}

/// The report's section on the primitive libraries: where each is, what it cost, and the
/// first one's primitives.
fn library_section(
    out: &Path,
    libraries: &[(u64, PathBuf, f64)],
    library_s: f64,
    several: bool,
) -> Result<String> {
    let mut s = String::from(
        "## Primitive library

",
    );
    let shown = |dir: &Path| dir.strip_prefix(out).unwrap_or(dir).display().to_string();
    let _ = writeln!(
        s,
        "One library per training seed ({library_s:.0} s in all), trained once from the \
         primitive demonstrations and shared by both validation tasks' models, which train \
         only their task's networks on it (`hpm train --primitives`). A library per model \
         (what `hpm train` without `--primitives` does) would cost its time once per model:\n"
    );
    for (seed, dir, secs) in libraries {
        let _ = writeln!(
            s,
            "- `{}` (training seed {seed}): {secs:.1} s, shared by {} models",
            shown(dir),
            TARGET_TASKS.len()
        );
    }
    if let Some((seed, dir, _)) = libraries.first() {
        let lib = learn::model::Library::load(dir, &learn::model::Expectation::default())
            .with_context(|| format!("loading {}", dir.display()))?;
        let _ = writeln!(
            s,
            "\nThe primitives{} (`hpm primitives list {}`):\n\n```text\n{}```\n",
            if several {
                format!(" of training seed {seed}")
            } else {
                String::new()
            },
            shown(dir),
            crate::primitives::table(&lib).replace(&out.display().to_string(), ".")
        );
    }
    Ok(s)
}

/// Each object's mean end offset from its zone centre over `trials`, as
/// `name (+x, +y)` in m, objects in the task's order.
fn mean_zone_offsets(trials: &[host::eval::TrialResult]) -> String {
    let mut sums: Vec<(&str, f64, f64, usize)> = Vec::new();
    for o in trials.iter().flat_map(|t| &t.zone_offsets) {
        match sums.iter_mut().find(|s| s.0 == o.object) {
            Some(s) => {
                s.1 += o.dx_m;
                s.2 += o.dy_m;
                s.3 += 1;
            }
            None => sums.push((&o.object, o.dx_m, o.dy_m, 1)),
        }
    }
    let parts: Vec<String> = sums
        .iter()
        .map(|(name, x, y, n)| format!("{name} ({:+.3}, {:+.3})", x / *n as f64, y / *n as f64))
        .collect();
    parts.join("; ")
}

/// The arm joint that followed its command least closely over `trials` (largest mean RMS of
/// follower angle less commanded angle), as `name 0.000` in rad.
fn worst_tracking(trials: &[host::eval::TrialResult]) -> String {
    let mut sums: Vec<(&str, f64, usize)> = Vec::new();
    for j in trials.iter().flat_map(|t| &t.tracking) {
        match sums.iter_mut().find(|s| s.0 == j.joint) {
            Some(s) => {
                s.1 += j.rms_rad;
                s.2 += 1;
            }
            None => sums.push((&j.joint, j.rms_rad, 1)),
        }
    }
    sums.iter()
        .map(|(name, sum, n)| (*name, sum / *n as f64))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map_or_else(String::new, |(name, rms)| format!("{name} {rms:.3}"))
}

/// Task names of the episodes a dataset folder already holds (none if it does not exist).
fn existing_episodes(dir: &Path) -> Vec<String> {
    match dataset::Dataset::open(dir) {
        Ok(ds) => ds.episodes().iter().map(|e| e.task.clone()).collect(),
        Err(_) => Vec::new(),
    }
}

#[allow(clippy::too_many_arguments)]
fn report_markdown(
    args: &DemoArgs,
    trials: usize,
    target_demos: usize,
    rig_text: &str,
    table: &str,
    per_seed: Option<&str>,
    held_out: &[(String, Vec<learn::model::HeldOutError>)],
    library: &str,
    reports: &[host::eval::EvalReport],
    images: &[(&str, PathBuf)],
    out: &Path,
    jobs: usize,
    seconds: [f64; 4],
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# HPM demo report\n");
    let _ =
        writeln!(
        s,
        "Command: `hpm demo --preset {}{} --seed {}{}{}` · {trials} closed-loop trials per cell \
         and model in lockstep with the tasks' execution objects (different shape and stiffness from the \
         demonstrations) · rig: {rig_text} · demonstrations: {} per primitive task, \
         {target_demos} per validation task (scripted operator, seeded) · wall time, {jobs} \
         job(s) at once, a model's trials beside the trainings still running: record {:.0} s, \
         until the last model was trained {:.0} s, evaluation after that {:.0} s, total \
         {:.0} s.\n",
        args.preset,
        if args.smoke { " --smoke" } else { "" },
        args.seed,
        if args.ideal_current_loop { " --ideal-current-loop" } else { "" },
        if args.training_seeds > 1 {
            format!(" --training-seeds {}", args.training_seeds)
        } else {
            String::new()
        },
        args.primitive_demos,
        seconds[0],
        seconds[1],
        seconds[2],
        seconds[3]
    );
    let _ = writeln!(s, "## Success rates\n\n{table}");
    if let Some(per_seed) = per_seed {
        let _ = writeln!(
            s,
            "Each cell pools the trials of the {} models trained per task with training seeds \
             {}–{} (the same trial seeds for every model; `replay` uses no trained network and \
             runs once). Per training seed, in that order:\n\n{per_seed}\n",
            args.training_seeds,
            args.seed,
            args.seed + args.training_seeds - 1
        );
    }
    let _ = writeln!(
        s,
        "## Do the networks beat \"no change\"?\n\nOpen-loop error on the held-out \
         demonstrations (whole episodes never trained on), mean squared error in normalised \
         units, beside persistence (the present follower state as the prediction). A network \
         whose θ error is not below persistence's is not trained. The row `upper (free-run \
         1 s)` feeds the upper LSTM its own predictions for a second at a time, beside \
         standing still for that second; the rows `(as run)` run an upper LSTM the way it runs \
         in closed loop (from each episode's first state on its own predictions, reading the \
         follower only at the run anchors) beside standing still at the first state. The kept \
         epoch of an upper LSTM is chosen by its plan's arm-pose error at the held-out \
         episodes' gripper events (`upper_selection = \"grasp_pose\"`; `hpm train` prints \
         it per run), or with `\"as_run\"` by that row's error.\n"
    );
    for (task, rows) in held_out {
        let _ = writeln!(
            s,
            "**{task}**\n\n| network | samples | θ | θ none | ω | ω none | τ | τ none | beats none on θ |\n|---|---|---|---|---|---|---|---|---|"
        );
        for r in rows {
            let _ = writeln!(s, "{}", r.markdown_row());
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(s, "{library}");
    let _ = writeln!(
        s,
        "Paper: 10 real-robot trials per cell. Measured: emulated rig, numbers exactly as \
         measured by this run. Every trial is seeded: the same command with the same seed \
         gives the same trials (`hpm eval --task T --model M --planner P --seed S` re-runs a \
         cell).\n"
    );
    let _ = writeln!(s, "## Failure modes\n");
    let _ = writeln!(
        s,
        "| task | planner | outcomes | mean placement error (m) | mean end offset from the zone centre (x, y; m) | follower tracking, worst arm joint (mean RMS, rad) | mean planner update (µs) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    for r in reports {
        let mut counts: Vec<(String, usize)> = Vec::new();
        for t in &r.results {
            match counts.iter_mut().find(|c| c.0 == t.outcome) {
                Some(c) => c.1 += 1,
                None => counts.push((t.outcome.clone(), 1)),
            }
        }
        let outcomes: Vec<String> = counts.iter().map(|(o, n)| format!("{o} {n}")).collect();
        let n = r.results.len().max(1) as f64;
        let err: f64 = r.results.iter().map(|t| t.placement_error_m).sum::<f64>() / n;
        let plan: f64 = r.results.iter().map(|t| t.plan_mean_us).sum::<f64>() / n;
        let offsets = mean_zone_offsets(&r.results);
        let tracking = worst_tracking(&r.results);
        let model = Path::new(&r.model)
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .filter(|f| f.starts_with("seed-"))
            .map(|f| format!(" ({f})"))
            .unwrap_or_default();
        let _ = writeln!(
            s,
            "| {} | {}{model} | {} | {err:.3} | {offsets} | {tracking} | {plan:.0} |",
            r.task,
            r.planner,
            outcomes.join(", ")
        );
    }
    let _ = writeln!(s, "\n## Figures\n");
    for (caption, file) in images {
        let rel = file.strip_prefix(out).unwrap_or(file);
        let _ = writeln!(
            s,
            "{caption}: `{}`\n\n![{caption}]({})\n",
            rel.display(),
            rel.display()
        );
    }
    let (trials_dir, models_dir) = if args.training_seeds > 1 {
        ("<task>/seed-<S>/<planner>", "models/<task>/seed-<S>/")
    } else {
        ("<task>/<planner>", "models/")
    };
    let _ = writeln!(
        s,
        "Every trial is recorded under `eval/{trials_dir}/` (LeRobotDataset v3: the virtual \
         leader the planner predicted, the follower, the follower's commands; `hpm plot N \
         --dataset …`), each cell's JSON report under `eval/`, the models under `{models_dir}`."
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use host::eval::{JointTracking, TrialResult, ZoneOffset};

    fn trial(offsets: &[(&str, f64, f64)]) -> TrialResult {
        TrialResult {
            zone_offsets: offsets
                .iter()
                .map(|&(object, dx_m, dy_m)| ZoneOffset {
                    object: object.into(),
                    dx_m,
                    dy_m,
                })
                .collect(),
            ..TrialResult::pending(0, 0)
        }
    }

    #[test]
    fn zone_offsets_are_averaged_per_object_in_the_task_order() {
        let trials = [
            trial(&[("block-a", 0.01, -0.04), ("block-b", 0.0, 0.02)]),
            trial(&[("block-a", 0.03, -0.02), ("block-b", 0.002, 0.0)]),
        ];
        assert_eq!(
            mean_zone_offsets(&trials),
            "block-a (+0.020, -0.030); block-b (+0.001, +0.010)"
        );
        assert_eq!(mean_zone_offsets(&[]), "");
    }

    #[test]
    fn the_worst_tracked_joint_has_the_largest_mean_rms() {
        let tracked = |rms: [f64; 2]| TrialResult {
            tracking: ["joint1", "joint2"]
                .iter()
                .zip(rms)
                .map(|(joint, rms_rad)| JointTracking {
                    joint: joint.to_string(),
                    rms_rad,
                    max_rad: 2.0 * rms_rad,
                })
                .collect(),
            ..TrialResult::pending(0, 0)
        };
        // joint2 is worse in one trial, joint1 on average.
        let trials = [tracked([0.05, 0.01]), tracked([0.01, 0.02])];
        assert_eq!(worst_tracking(&trials), "joint1 0.030");
        assert_eq!(worst_tracking(&[]), "");
    }
}
