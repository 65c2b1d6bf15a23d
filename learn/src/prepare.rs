//! Training data preparation: normalisation, decimation with every phase offset, validation
//! on held-out episodes, and motion-primitive segmentation, each table drawn from the
//! demonstrations of its [`Roles`] role.
//!
//! Validation holds out whole episodes, never episode tails: of every task with at least two
//! episodes, the last `round(validation_fraction × count)` (at least one, never all) validate
//! every network whose role includes them, so the end of every task is trained and early
//! stopping scores what execution meets: a new episode. A task with one episode trains only.
//!
//! All arrays here are at the servo rate. A "sample at tick `t`" uses the model-period grid
//! through `t`: `F(t), F(t+D), …` with `D` the decimation, so taking every servo tick as a
//! sample start is exactly "decimate by `D` and use all `D` phase offsets as augmentation".

use crate::error::LearnError;
use crate::lower_target::LowerTarget;
use crate::model::PrimitiveSegment;
use crate::normalise::Normaliser;
use crate::roles::Roles;
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// One recorded demonstration at the servo rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Demo {
    /// Episode index in the dataset.
    pub episode: usize,
    /// Task the episode demonstrates (the dataset's task name, e.g. `pick-place-red`).
    pub task: String,
    /// Follower states `F`, `[T × 3J]` row-major, physical units.
    pub follower: Vec<f32>,
    /// Leader states `L`, `[T × 3J]` row-major, physical units.
    pub leader: Vec<f32>,
}

/// The demonstrations a model is trained on, with what the manifest records about them.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstrations {
    /// Robot name (from the dataset).
    pub robot: String,
    /// Joint names in state order (J entries).
    pub joint_names: Vec<String>,
    /// Servo (recording) rate, Hz.
    pub servo_rate_hz: f64,
    /// Content hash of the dataset, recorded in the manifest.
    pub dataset_hash: String,
    /// The demonstrations.
    pub demos: Vec<Demo>,
}

impl Demonstrations {
    /// State channels 3·J.
    pub fn dim(&self) -> usize {
        3 * self.joint_names.len()
    }
}

/// Where samples start: (demo position in [`Prepared::follower`], servo tick).
pub type SampleAt = (u32, u32);

/// Normalised data and sample tables for every network.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// State channels 3·J.
    pub dim: usize,
    /// Servo ticks per model step.
    pub decimation: usize,
    /// Upper-layer horizon n.
    pub horizon: usize,
    /// Upper LSTM training window length (model steps); with whole-episode windows the
    /// longest target episode's (shorter ones are padded by holding their last state).
    pub sequence_length: usize,
    /// Whether the windows are whole episodes from their first tick (one per decimation
    /// phase): the LSTM is then trained from its zero state exactly as it runs.
    pub whole_episodes: bool,
    /// Upper-LSTM targets are changes from `F(t)` ([`crate::model::Manifest::residual`]).
    pub residual: bool,
    /// L-to-F targets are changes from `F(t)` ([`crate::model::Manifest::residual_l_to_f`]).
    pub residual_l_to_f: bool,
    /// What the lower-MLP (leader) targets are ([`crate::model::Manifest::lower_target`]).
    pub lower_target: LowerTarget,
    /// Demo positions held out for validation.
    pub held_out: Vec<usize>,
    /// Normalisation (leader statistics).
    pub norm: Normaliser,
    /// Normalised follower states per demo.
    pub follower: Vec<Vec<f32>>,
    /// Normalised leader states per demo.
    pub leader: Vec<Vec<f32>>,
    /// Baseline lower-MLP samples over the target demos: (train, validation).
    pub target_steps: (Vec<SampleAt>, Vec<SampleAt>),
    /// L-to-F samples over every demo: (train, validation).
    pub all_steps: (Vec<SampleAt>, Vec<SampleAt>),
    /// LSTM windows over the target demos: (train, validation).
    pub windows: (Vec<SampleAt>, Vec<SampleAt>),
    /// Primitive table (segments of the primitive demos only).
    pub segments: Vec<PrimitiveSegment>,
    /// Per-primitive samples: (train, validation).
    pub primitive_samples: Vec<(Vec<SampleAt>, Vec<SampleAt>)>,
    /// Per-channel command limits (lower, upper), physical units.
    pub limits: (Vec<f32>, Vec<f32>),
}

/// Settings of [`prepare`].
#[derive(Debug, Clone, PartialEq)]
pub struct PrepareConfig {
    /// Servo ticks per model step (≥ 1).
    pub decimation: usize,
    /// Upper-layer horizon n (model steps, ≥ 1).
    pub horizon: usize,
    /// LSTM window length, model steps; 0: whole episodes from their first tick.
    pub sequence_length: usize,
    /// Upper-LSTM targets as changes from `F(t)`.
    pub residual: bool,
    /// L-to-F targets as changes from `F(t)`.
    pub residual_l_to_f: bool,
    /// What the lower-MLP targets are.
    pub lower_target: LowerTarget,
    /// Std floor of the normalisation.
    pub std_floor: f32,
    /// Fraction of each task's episodes held out for validation, in [0, 0.9].
    pub validation_fraction: f64,
    /// Segments per demonstration.
    pub primitives_per_demo: usize,
    /// Segment length jitter: each segment is `(1 ± jitter)·(1 + overlap) / primitives_per_demo`
    /// long.
    pub segment_jitter: f64,
    /// Fraction by which segments are lengthened beyond their `T/K` slot so that neighbours
    /// overlap (with `overlap > jitter / (1 − jitter)` every tick lies in a segment).
    pub segment_overlap: f64,
    /// Command limits extend the leader data's range by this fraction on each side.
    pub limit_margin: f32,
    /// Seed of the segment lengths.
    pub seed: u64,
    /// A fixed normalisation (a primitive library's) instead of statistics of these
    /// demonstrations; `None`: fitted to every demo's leader data.
    pub normaliser: Option<Normaliser>,
}

/// Normalises the data (statistics and limits over every demo, or a library's normaliser),
/// builds the sample tables (upper-layer windows and baseline samples from `roles.target`,
/// L-to-F samples from every demo) and cuts the primitives from `roles.primitive`. Either
/// role may be empty (a primitive library has no target, a task model on a library no
/// primitive demonstrations), not both.
pub fn prepare(
    data: &Demonstrations,
    roles: &Roles,
    cfg: &PrepareConfig,
) -> Result<Prepared, LearnError> {
    let d = data.dim();
    if d == 0 {
        return Err(LearnError::Data("the robot has no joints".into()));
    }
    if data.demos.is_empty() {
        return Err(LearnError::Data("no demonstrations".into()));
    }
    let n_demos = data.demos.len();
    if let Some(&p) = roles
        .target
        .iter()
        .chain(&roles.primitive)
        .find(|&&p| p >= n_demos)
    {
        return Err(LearnError::Shape {
            what: format!("role position {p}"),
            expected: n_demos,
            found: p,
        });
    }
    if roles.target.is_empty() && roles.primitive.is_empty() {
        return Err(LearnError::Data(
            "no target and no primitive demonstration: nothing to train".into(),
        ));
    }
    let dec = cfg.decimation.max(1);
    let n = cfg.horizon.max(1);
    let vf = cfg.validation_fraction.clamp(0.0, 0.9);
    for demo in &data.demos {
        for (what, v) in [("follower", &demo.follower), ("leader", &demo.leader)] {
            if v.len() % d != 0 || v.len() != demo.follower.len() {
                return Err(LearnError::Data(format!(
                    "episode {}: {what} has {} values, not a whole number of {d}-channel rows \
                     matching the other stream",
                    demo.episode,
                    v.len()
                )));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(LearnError::Data(format!(
                    "episode {}: {what} contains non-finite values",
                    demo.episode
                )));
            }
        }
    }
    let all_leader: Vec<f32> = data
        .demos
        .iter()
        .flat_map(|e| e.leader.iter().copied())
        .collect();
    let norm = match &cfg.normaliser {
        Some(n) if n.mean.len() == d && n.std.len() == d => n.clone(),
        Some(n) => {
            return Err(LearnError::Shape {
                what: "normaliser channels".into(),
                expected: d,
                found: n.mean.len(),
            })
        }
        None => Normaliser::fit(&all_leader, d, cfg.std_floor),
    };
    let mut lo = vec![f32::INFINITY; d];
    let mut hi = vec![f32::NEG_INFINITY; d];
    for row in all_leader.chunks_exact(d) {
        for c in 0..d {
            lo[c] = lo[c].min(row[c]);
            hi[c] = hi[c].max(row[c]);
        }
    }
    for c in 0..d {
        let pad = cfg.limit_margin * (hi[c] - lo[c]) + 1e-3;
        lo[c] -= pad;
        hi[c] += pad;
    }

    let held_out = held_out_episodes(data, vf);
    let is_held = |pos: usize| held_out.contains(&pos);
    let mut follower = Vec::new();
    let mut leader = Vec::new();
    let mut target_steps = (Vec::new(), Vec::new());
    let mut all_steps = (Vec::new(), Vec::new());
    let mut windows = (Vec::new(), Vec::new());
    let mut segments = Vec::new();
    let mut primitive_samples = Vec::new();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(cfg.seed);
    let step_span = n * dec; // a step sample reads ticks t ..= t + n·D
    let whole = cfg.sequence_length == 0;
    let ticks = |pos: usize| data.demos[pos].follower.len() / d;
    // Whole-episode windows are as long as the longest target episode (in model steps).
    let seq = if whole {
        roles
            .target
            .iter()
            .map(|&p| ticks(p).saturating_sub(step_span) / dec)
            .max()
            .unwrap_or(1)
            .max(1)
    } else {
        cfg.sequence_length
    };
    let window_span = (seq - 1 + n) * dec;
    for (pos, demo) in data.demos.iter().enumerate() {
        let t_len = ticks(pos);
        let mut f = demo.follower.clone();
        let mut l = demo.leader.clone();
        norm.normalise_rows(&mut f);
        norm.normalise_rows(&mut l);
        follower.push(f);
        leader.push(l);
        let p = pos as u32;
        let validation = is_held(pos);
        let is_target = roles.target.contains(&pos);
        for t in 0..t_len.saturating_sub(step_span) {
            push(&mut all_steps, validation, (p, t as u32));
            if is_target {
                push(&mut target_steps, validation, (p, t as u32));
            }
        }
        if is_target {
            if whole {
                for phase in 0..dec.min(t_len.saturating_sub(step_span)) {
                    push(&mut windows, validation, (p, phase as u32));
                }
            } else {
                for t in 0..t_len.saturating_sub(window_span) {
                    push(&mut windows, validation, (p, t as u32));
                }
            }
        }
        if !roles.primitive.contains(&pos) || validation {
            continue;
        }
        // Primitive segments: centred on `(i + ½)·T/K`, each `(1 ± jitter)(1 + overlap)·T/K`
        // long; validated on the same share of the task's held-out episodes.
        let k = cfg.primitives_per_demo.max(1);
        let base = t_len as f64 / k as f64;
        for i in 0..k {
            let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
            let len =
                base * (1.0 + cfg.segment_jitter * (2.0 * u - 1.0)) * (1.0 + cfg.segment_overlap);
            let centre = (i as f64 + 0.5) * base;
            let start = (centre - len / 2.0).max(0.0).floor() as usize;
            let end = ((centre + len / 2.0).ceil() as usize).min(t_len);
            let usable_end = end.min(t_len.saturating_sub(step_span));
            if usable_end <= start + 1 {
                return Err(LearnError::Data(format!(
                    "episode {}: {t_len} ticks are too few for {k} primitives with a horizon of \
                     {n} × {dec} ticks",
                    demo.episode
                )));
            }
            let train = (start..usable_end).map(|t| (p, t as u32)).collect();
            let mut val = Vec::new();
            for &h in held_out
                .iter()
                .filter(|&&h| data.demos[h].task == demo.task)
            {
                let h_len = ticks(h);
                let scale = h_len as f64 / t_len as f64;
                let a = (start as f64 * scale).floor() as usize;
                let b = ((usable_end as f64 * scale).ceil() as usize)
                    .min(h_len.saturating_sub(step_span));
                val.extend((a..b).map(|t| (h as u32, t as u32)));
            }
            segments.push(PrimitiveSegment {
                index: segments.len(),
                episode: demo.episode,
                start,
                end,
            });
            primitive_samples.push((train, val));
        }
    }
    if !roles.target.is_empty() && (target_steps.0.is_empty() || windows.0.is_empty()) {
        return Err(LearnError::Data(format!(
            "target demonstrations are too short: a window needs {} ticks after the validation \
             split",
            window_span + 1
        )));
    }
    Ok(Prepared {
        dim: d,
        decimation: dec,
        horizon: n,
        sequence_length: seq,
        whole_episodes: whole,
        residual: cfg.residual,
        residual_l_to_f: cfg.residual_l_to_f,
        lower_target: cfg.lower_target,
        held_out,
        norm,
        follower,
        leader,
        target_steps,
        all_steps,
        windows,
        segments,
        primitive_samples,
        limits: (lo, hi),
    })
}

/// Demo positions held out for validation: of every task with ≥ 2 episodes, the last
/// `round(fraction × count)` (at least 1, at most `count − 1`).
pub fn held_out_episodes(data: &Demonstrations, fraction: f64) -> Vec<usize> {
    let mut tasks: Vec<&str> = data.demos.iter().map(|d| d.task.as_str()).collect();
    tasks.sort_unstable();
    tasks.dedup();
    let mut out = Vec::new();
    for task in tasks {
        let of: Vec<usize> = (0..data.demos.len())
            .filter(|&p| data.demos[p].task == task)
            .collect();
        if of.len() < 2 || fraction <= 0.0 {
            continue;
        }
        let k = ((fraction * of.len() as f64).round() as usize).clamp(1, of.len() - 1);
        out.extend_from_slice(&of[of.len() - k..]);
    }
    out.sort_unstable();
    out
}

/// Appends `sample` to the training (`validation` false) or validation side of `table`.
fn push(table: &mut (Vec<SampleAt>, Vec<SampleAt>), validation: bool, sample: SampleAt) {
    if validation {
        table.1.push(sample);
    } else {
        table.0.push(sample);
    }
}

impl Prepared {
    /// Row `t` of demo `p` (past the end: the last row, as a demonstration that ended holds
    /// its last state).
    fn row<'a>(&self, v: &'a [Vec<f32>], p: u32, t: usize) -> &'a [f32] {
        let rows = &v[p as usize];
        let t = t.min(rows.len() / self.dim - 1);
        &rows[t * self.dim..(t + 1) * self.dim]
    }

    /// Appends `target`, or `target − base` if `residual`.
    fn push_target(residual: bool, out: &mut Vec<f32>, target: &[f32], base: &[f32]) {
        if residual {
            out.extend(target.iter().zip(base).map(|(y, x)| y - x));
        } else {
            out.extend_from_slice(target);
        }
    }

    /// Appends the lower-MLP target for the leader state `l` = `L(t+D)` of demo `p`: `l`
    /// itself, or its lead over the mirror of `F(t)` or of `F(t+D)` ([`LowerTarget`]).
    fn push_lower_target(&self, out: &mut Vec<f32>, l: &[f32], p: u32, t: usize) {
        let f = self.row(&self.follower, p, t);
        let next = self.row(&self.follower, p, t + self.decimation);
        self.lower_target.push_target(out, l, f, next);
    }

    /// Model steps of demo `p` a whole-episode window covers before padding.
    pub fn steps_of(&self, p: u32) -> usize {
        (self.follower[p as usize].len() / self.dim).saturating_sub(self.horizon * self.decimation)
            / self.decimation
    }

    /// Lower-MLP batch: inputs `[F(t), F(t+D), …, F(t+nD)]` (`[B × (1+n)·dim]`), targets
    /// `L(t+D)` (`[B × dim]`).
    pub fn lower_batch(&self, at: &[SampleAt], x: &mut Vec<f32>, y: &mut Vec<f32>) {
        x.clear();
        y.clear();
        for &(p, t) in at {
            let t = t as usize;
            for s in 0..=self.horizon {
                x.extend_from_slice(self.row(&self.follower, p, t + s * self.decimation));
            }
            let l = self.row(&self.leader, p, t + self.decimation);
            self.push_lower_target(y, l, p, t);
        }
    }

    /// L-to-F batch: inputs `[F(t), L(t+D)]` (`[B × 2·dim]`), targets `F(t+D)`.
    pub fn ltof_batch(&self, at: &[SampleAt], x: &mut Vec<f32>, y: &mut Vec<f32>) {
        x.clear();
        y.clear();
        for &(p, t) in at {
            let t = t as usize;
            let f = self.row(&self.follower, p, t);
            x.extend_from_slice(f);
            x.extend_from_slice(self.row(&self.leader, p, t + self.decimation));
            let next = self.row(&self.follower, p, t + self.decimation);
            Self::push_target(self.residual_l_to_f, y, next, f);
        }
    }

    /// LSTM batch of windows: inputs `F(t0 + kD)` (`[B × S × dim]`), follower targets
    /// `F(t0+(k+1)D … t0+(k+n)D)` (`[B × S × n·dim]`), leader targets `L(t0+(k+1)D)`
    /// (`[B × S × dim]`).
    pub fn window_batch(
        &self,
        at: &[SampleAt],
        x: &mut Vec<f32>,
        yf: &mut Vec<f32>,
        yl: &mut Vec<f32>,
    ) {
        x.clear();
        yf.clear();
        yl.clear();
        let dec = self.decimation;
        for &(p, t0) in at {
            for k in 0..self.sequence_length {
                let t = t0 as usize + k * dec;
                let f = self.row(&self.follower, p, t);
                x.extend_from_slice(f);
                for s in 1..=self.horizon {
                    let ahead = self.row(&self.follower, p, t + s * dec);
                    Self::push_target(self.residual, yf, ahead, f);
                }
                let l = self.row(&self.leader, p, t + dec);
                self.push_lower_target(yl, l, p, t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demos(lengths: &[usize], joints: usize) -> Demonstrations {
        let d = 3 * joints;
        Demonstrations {
            robot: "test-arm".into(),
            joint_names: (0..joints).map(|j| format!("j{j}")).collect(),
            servo_rate_hz: 1000.0,
            dataset_hash: "h".into(),
            demos: lengths
                .iter()
                .enumerate()
                .map(|(e, &t)| Demo {
                    episode: e,
                    task: format!("task-{}", e % 2),
                    follower: (0..t * d).map(|k| (k as f32 * 0.01).sin()).collect(),
                    leader: (0..t * d).map(|k| (k as f32 * 0.01).cos() * 3.0).collect(),
                })
                .collect(),
        }
    }

    fn cfg() -> PrepareConfig {
        PrepareConfig {
            decimation: 10,
            horizon: 2,
            sequence_length: 5,
            residual: false,
            residual_l_to_f: false,
            lower_target: LowerTarget::Leader,
            std_floor: 1.0,
            validation_fraction: 0.2,
            primitives_per_demo: 10,
            segment_jitter: 0.1,
            segment_overlap: 0.25,
            limit_margin: 0.1,
            seed: 4,
            normaliser: None,
        }
    }

    #[test]
    fn segments_overlap_cover_every_tick_and_have_jittered_lengths() {
        let data = demos(&[2000, 3000], 1);
        let p = prepare(&data, &Roles::every(data.demos.len()), &cfg()).expect("valid data");
        assert_eq!(p.segments.len(), 20);
        for s in &p.segments {
            let t = if s.episode == 0 { 2000.0 } else { 3000.0 };
            if s.start == 0 || s.end as f64 == t {
                continue; // the first and last are clipped at the episode's ends
            }
            let frac = (s.end - s.start) as f64 / (t / 10.0);
            assert!(
                (0.89 * 1.25..=1.11 * 1.25).contains(&frac),
                "segment {s:?}: {frac:.3} of T/10 (bound 0.9–1.1 × 1.25)"
            );
        }
        // Every tick of every demonstration lies in some segment, and neighbours overlap.
        for (e, t_len) in [(0usize, 2000usize), (1, 3000)] {
            let of: Vec<_> = p.segments.iter().filter(|s| s.episode == e).collect();
            assert!((0..t_len).all(|t| of.iter().any(|s| s.start <= t && t < s.end)));
            assert!(of.windows(2).all(|w| w[1].start < w[0].end), "{of:?}");
        }
        // Every training tick of a segment trains it (no held-out tail).
        for (seg, (train, _)) in p.segments.iter().zip(&p.primitive_samples) {
            assert_eq!(train.first().map(|s| s.1 as usize), Some(seg.start));
        }
        // Same seed ⇒ same table; another seed ⇒ another table.
        let again = prepare(&data, &Roles::every(data.demos.len()), &cfg()).expect("valid data");
        assert_eq!(p.segments, again.segments);
        let other =
            prepare(&data, &Roles::every(2), &PrepareConfig { seed: 5, ..cfg() }).expect("valid");
        assert_ne!(p.segments, other.segments);
    }

    #[test]
    fn validation_holds_out_whole_episodes_and_every_phase_is_used() {
        // Tasks alternate: task-0 has episodes 0 and 2, task-1 only episode 1.
        let data = demos(&[1000, 1000, 1000], 1);
        let p = prepare(&data, &Roles::every(data.demos.len()), &cfg()).expect("valid data");
        assert_eq!(
            p.held_out,
            vec![2],
            "the last task-0 episode; task-1 has one only"
        );
        let (train, val) = &p.target_steps;
        // Every servo tick starts a sample (all 10 phase offsets of the decimation).
        let phases: std::collections::BTreeSet<u32> = train.iter().map(|s| s.1 % 10).collect();
        assert_eq!(phases.len(), 10);
        // Training uses whole episodes 0 and 1 (their ends too), validation all of episode 2.
        assert!(train.iter().all(|s| s.0 != 2) && val.iter().all(|s| s.0 == 2));
        assert!(train.iter().any(|s| s.0 == 0 && s.1 as usize + 21 == 1000));
        assert_eq!(val.len(), 1000 - 20);
        // No segment is cut from a held-out episode; primitives of task-0 validate on it.
        assert!(p.segments.iter().all(|s| s.episode != 2));
        for (seg, (_, v)) in p.segments.iter().zip(&p.primitive_samples) {
            assert_eq!(!v.is_empty(), seg.episode == 0, "{seg:?}");
        }
        let mut x = Vec::new();
        let mut y = Vec::new();
        p.lower_batch(&train[..3], &mut x, &mut y);
        assert_eq!(x.len(), 3 * 3 * 3);
        assert_eq!(y.len(), 3 * 3);
        // Target is L(t + D), normalised.
        let t = train[2].1 as usize;
        assert_eq!(y[6..9], p.leader[0][(t + 10) * 3..(t + 11) * 3]);
        // Relative targets are leads over the mirror of F(t), or of F(t + D) (the plan's next
        // state): one joint's [θ, ω, τ], mirrored as [θ, ω, −τ].
        for (target, ahead) in [(LowerTarget::FromFollower, 0), (LowerTarget::FromPlan, 10)] {
            let r = prepare(
                &data,
                &Roles::every(data.demos.len()),
                &PrepareConfig {
                    lower_target: target,
                    ..cfg()
                },
            )
            .expect("valid data");
            r.lower_batch(&train[..3], &mut x, &mut y);
            for c in 0..3 {
                let mirror = if c == 2 { -1.0 } else { 1.0 };
                let want =
                    r.leader[0][(t + 10) * 3 + c] - mirror * r.follower[0][(t + ahead) * 3 + c];
                assert_eq!(y[6 + c], want, "{target:?}");
            }
        }
    }

    #[test]
    fn whole_episode_windows_start_at_every_phase_and_hold_the_last_state() {
        let data = demos(&[1000, 1500, 800], 1);
        let cfg = PrepareConfig {
            sequence_length: 0,
            ..cfg()
        };
        let p = prepare(&data, &Roles::every(3), &cfg).expect("valid data");
        // The longest episode (1500 ticks, horizon 2 × 10) sets the window: 148 steps.
        assert_eq!(p.sequence_length, (1500 - 20) / 10);
        assert!(p.whole_episodes);
        let starts: Vec<SampleAt> = p.windows.0.iter().copied().filter(|s| s.0 == 0).collect();
        assert_eq!(starts, (0..10).map(|ph| (0, ph)).collect::<Vec<_>>());
        let (mut x, mut yf, mut yl) = (Vec::new(), Vec::new(), Vec::new());
        p.window_batch(&[(0, 0)], &mut x, &mut yf, &mut yl);
        // Past the 1000-tick episode's end the input holds its last row.
        let last = &p.follower[0][999 * 3..1000 * 3];
        assert_eq!(&x[x.len() - 3..], last);
    }

    #[test]
    fn too_short_or_broken_data_is_rejected() {
        assert!(prepare(&demos(&[30], 1), &Roles::every(1), &cfg()).is_err());
        let mut bad = demos(&[1000], 1);
        bad.demos[0].leader[5] = f32::NAN;
        let err = prepare(&bad, &Roles::every(1), &cfg()).expect_err("NaN in leader");
        assert!(err.to_string().contains("non-finite"), "{err}");
    }

    #[test]
    fn each_table_draws_from_its_role() {
        let data = demos(&[1000, 1200, 1400], 1);
        let roles = Roles {
            target: vec![1],
            primitive: vec![0, 2],
        };
        let p = prepare(&data, &roles, &cfg()).expect("valid data");
        let demos_of = |t: &(Vec<SampleAt>, Vec<SampleAt>)| -> std::collections::BTreeSet<u32> {
            t.0.iter().chain(&t.1).map(|s| s.0).collect()
        };
        assert_eq!(demos_of(&p.windows), [1].into());
        assert_eq!(demos_of(&p.target_steps), [1].into());
        assert_eq!(demos_of(&p.all_steps), [0, 1, 2].into());
        // Episode 2 (task-0, like episode 0) is held out: primitives are cut from episode 0
        // and validated on episode 2.
        let cut: std::collections::BTreeSet<usize> = p.segments.iter().map(|s| s.episode).collect();
        assert_eq!(cut, [0].into());
        assert_eq!(p.segments.len(), 10);
        for (seg, (train, val)) in p.segments.iter().zip(&p.primitive_samples) {
            assert!(train.iter().all(|s| s.0 == 0), "{seg:?}");
            assert!(!val.is_empty() && val.iter().all(|s| s.0 == 2), "{seg:?}");
        }
        // The normalisation covers every demo, not only the target one.
        let all = Normaliser::fit(
            &data
                .demos
                .iter()
                .flat_map(|d| d.leader.clone())
                .collect::<Vec<_>>(),
            3,
            1.0,
        );
        assert_eq!(p.norm, all);
        // A primitive library has no target role, a task model on one no primitive role.
        let library = Roles {
            target: vec![],
            primitive: vec![0],
        };
        let p = prepare(&data, &library, &cfg()).expect("no target role");
        assert!(p.windows.0.is_empty() && p.target_steps.0.is_empty());
        assert!(!p.segments.is_empty());
        let empty = Roles {
            target: vec![],
            primitive: vec![],
        };
        assert!(prepare(&data, &empty, &cfg()).is_err());
    }
}
