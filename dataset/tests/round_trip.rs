//! Recorded values read back bit-exact; stats.json matches the data; the content hash is
//! stable and follows the committed data.

mod common;

use common::{bits, record, spec, temp_dir, tick, ticks};
use dataset::{dataset_hash, Dataset, DatasetError, DatasetWriter, Tick, QUANTILES};

#[test]
fn values_read_back_bit_exact() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    let recorded = [
        record(&mut writer, "right-to-left", "success", 1, 1500),
        record(&mut writer, "pick-place", "failure", 2, 700),
        record(&mut writer, "right-to-left", "success", 3, 1),
    ];
    drop(writer);

    let ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.spec(), &spec());
    assert_eq!(ds.tasks(), ["right-to-left", "pick-place"]);
    assert_eq!(ds.episodes().len(), 3);
    assert_eq!(ds.total_frames(), 1500 + 700 + 1);
    for (i, (index, t)) in recorded.iter().enumerate() {
        assert_eq!(*index, i);
        let e = ds.load(i).unwrap();
        assert_eq!(e.meta.index, i);
        assert_eq!(e.meta.length, t.timestamps.len());
        assert_eq!(
            e.meta.task,
            ["right-to-left", "pick-place", "right-to-left"][i]
        );
        assert_eq!(e.meta.outcome, ["success", "failure", "success"][i]);
        assert_eq!(bits(&e.follower), bits(&t.follower), "episode {i} follower");
        assert_eq!(bits(&e.leader), bits(&t.leader), "episode {i} leader");
        assert_eq!(bits(&e.command), bits(&t.command), "episode {i} command");
        let stored: Vec<f64> = t.timestamps.iter().map(|&s| f64::from(s as f32)).collect();
        assert_eq!(
            e.timestamps, stored,
            "episode {i} timestamps (float32 storage)"
        );
        let worst = t
            .timestamps
            .iter()
            .zip(&e.timestamps)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        println!("episode {i}: worst timestamp rounding {worst:.3e} s (bound 1e-6 s)");
        assert!(worst < 1e-6);
    }
    assert!(matches!(
        ds.load(3),
        Err(DatasetError::NoSuchEpisode {
            episode: 3,
            count: 3
        })
    ));
}

#[test]
fn stats_json_matches_the_data() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    let (_, a) = record(&mut writer, "t", "success", 10, 400);
    let (_, b) = record(&mut writer, "t", "success", 11, 600);
    drop(writer);
    let ds = Dataset::open(dir.path()).unwrap();
    let stats = ds.stats().expect("stats.json current");
    let state = &stats["observation.state"];
    assert_eq!(state.count, 1000);
    let width = 21;
    let mut worst = 0.0f64;
    for d in 0..width {
        let column: Vec<f64> = a
            .follower
            .iter()
            .chain(&b.follower)
            .skip(d)
            .step_by(width)
            .map(|&v| f64::from(v))
            .collect();
        let n = column.len() as f64;
        let mean = column.iter().sum::<f64>() / n;
        let std = (column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        let min = column.iter().copied().fold(f64::INFINITY, f64::min);
        let max = column.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        worst = worst
            .max((state.mean[d] - mean).abs())
            .max((state.std[d] - std).abs());
        assert_eq!((state.min[d], state.max[d]), (min, max), "dim {d}");
    }
    println!("stats: worst |mean|,|std| error vs direct {worst:.3e} (bound 1e-12)");
    assert!(worst < 1e-12);
    let index = &stats["index"];
    assert_eq!(
        (index.min[0], index.max[0], index.count),
        (0.0, 999.0, 1000)
    );
    assert!((index.mean[0] - 499.5).abs() < 1e-9);
    assert_eq!(stats["episode_index"].max[0], 1.0);
    assert_eq!(stats.len(), 8, "features with stats: {:?}", stats.keys());
}

/// The order statistics around the `q` quantile of `values`: the values ranked just below
/// and just above `q·n` (where a histogram estimate must fall, give or take a bin).
fn quantile_bracket(values: &[f64], q: f64) -> (f64, f64) {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    (v[rank.saturating_sub(2)], v[rank.min(v.len() - 1)])
}

#[test]
fn quantiles_per_episode_and_merged_as_lerobot_writes_them() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    let (_, a) = record(&mut writer, "t", "success", 20, 3000);
    let (_, b) = record(&mut writer, "t", "success", 21, 2000);
    let (_, one) = record(&mut writer, "t", "failure", 22, 1);
    drop(writer);
    let ds = Dataset::open(dir.path()).unwrap();
    let width = 21;
    let column = |t: &common::Ticks, d: usize| -> Vec<f64> {
        t.follower
            .iter()
            .skip(d)
            .step_by(width)
            .map(|&v| f64::from(v))
            .collect()
    };
    let mut worst_bins = 0.0f64;
    for (episode, t) in [(0, &a), (1, &b)] {
        let per = ds.episode_stats(episode).expect("episode stats");
        let state = &per["observation.state"];
        assert_eq!(state.count as usize, t.timestamps.len());
        for d in 0..width {
            let values = column(t, d);
            let bin = (state.max[d] - state.min[d]) / 5000.0;
            for (i, (key, q)) in QUANTILES.iter().enumerate() {
                let got = state.quantiles[i][d];
                let (below, above) = quantile_bracket(&values, *q);
                // The histogram estimate lies between the neighbouring order statistics,
                // give or take the bin it interpolates in.
                let off = ((below - got).max(got - above).max(0.0)) / bin;
                worst_bins = worst_bins.max(off);
                assert!(
                    off <= 1.0,
                    "episode {episode} dim {d} {key}: {got} outside [{below}, {above}]"
                );
            }
            let q = &state.quantiles;
            assert!(q[0][d] <= q[1][d] && q[1][d] <= q[2][d] && q[2][d] <= q[3][d]);
            assert!(q[3][d] <= q[4][d], "quantiles ordered");
        }
        let frames = &per["frame_index"];
        assert_eq!(frames.max[0], (t.timestamps.len() - 1) as f64);
        assert_eq!(per["episode_index"].mean[0], episode as f64);
    }
    println!(
        "histogram quantiles: worst {worst_bins:.2} bins outside the order statistics (bound 1)"
    );
    // A single tick: every quantile is the value (LeRobot's basic stats for < 2 samples).
    let single = ds.episode_stats(2).unwrap();
    for q in &single["observation.state"].quantiles {
        assert_eq!(q[4], f64::from(one.follower[4]));
    }
    // Merged: LeRobot's envelope (min over episodes for q <= 0.5, max above).
    let all = &ds.stats().unwrap()["observation.state"];
    let eps: Vec<_> = (0..3).map(|e| ds.episode_stats(e).unwrap()).collect();
    for d in 0..width {
        for (i, (_, q)) in QUANTILES.iter().enumerate() {
            let each = eps.iter().map(|s| s["observation.state"].quantiles[i][d]);
            let want = if *q <= 0.5 {
                each.fold(f64::INFINITY, f64::min)
            } else {
                each.fold(f64::NEG_INFINITY, f64::max)
            };
            assert_eq!(all.quantiles[i][d], want);
        }
    }
    assert_eq!(ds.episode_stats(3), None);
}

#[test]
fn hash_is_stable_and_follows_committed_data() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    record(&mut writer, "t", "success", 5, 200);
    let h1 = dataset_hash(dir.path()).unwrap();
    assert_eq!(h1.len(), 64);
    assert_eq!(
        dataset_hash(dir.path()).unwrap(),
        h1,
        "same folder, same hash"
    );

    // The same recording in another folder hashes the same.
    let other = temp_dir();
    let mut w2 = DatasetWriter::create_or_open(other.path(), &spec()).unwrap();
    record(&mut w2, "t", "success", 5, 200);
    assert_eq!(
        dataset_hash(other.path()).unwrap(),
        h1,
        "same content, other folder"
    );

    // A different outcome label or one more episode changes it.
    let third = temp_dir();
    let mut w3 = DatasetWriter::create_or_open(third.path(), &spec()).unwrap();
    record(&mut w3, "t", "failure", 5, 200);
    assert_ne!(dataset_hash(third.path()).unwrap(), h1);
    record(&mut writer, "t", "success", 6, 10);
    let h2 = dataset_hash(dir.path()).unwrap();
    assert_ne!(h2, h1);
    println!("hash before append {h1}, after {h2}");
}

#[test]
fn bad_ticks_are_refused_and_the_episode_kept() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    let j = 7;
    let t = ticks(9, 3, j, 1000.0);
    let mut episode = writer.begin_episode("t");
    episode.push(&tick(&t, 0, j)).unwrap();

    let short = &t.follower[..20];
    let err = episode
        .push(&Tick {
            follower: short,
            ..tick(&t, 1, j)
        })
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("tick 1") && msg.contains("follower") && msg.contains("20 values"),
        "{msg}"
    );

    let mut nan = t.leader[3 * j..6 * j].to_vec();
    nan[8] = f32::NAN;
    let err = episode
        .push(&Tick {
            leader: &nan,
            ..tick(&t, 1, j)
        })
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("leader[8] (joint2.omega)") && msg.contains("NaN"),
        "{msg}"
    );

    let err = episode
        .push(&Tick {
            timestamp: 0.0,
            ..tick(&t, 1, j)
        })
        .unwrap_err();
    assert!(err.to_string().contains("timestamp"), "{err}");
    let err = episode
        .push(&Tick {
            timestamp: f64::INFINITY,
            ..tick(&t, 1, j)
        })
        .unwrap_err();
    assert!(err.to_string().contains("not finite"), "{err}");

    episode.push(&tick(&t, 1, j)).unwrap();
    assert_eq!(episode.len(), 2, "refused ticks are not recorded");
    assert_eq!(episode.commit("success").unwrap(), 0);

    let empty = writer.begin_episode("t");
    assert!(matches!(
        empty.commit("success"),
        Err(DatasetError::BadEpisode { .. })
    ));
    let mut untitled = writer.begin_episode(" ");
    untitled.push(&tick(&t, 0, j)).unwrap();
    assert!(matches!(
        untitled.commit("success"),
        Err(DatasetError::BadEpisode { .. })
    ));
    let mut discarded = writer.begin_episode("t");
    discarded.push(&tick(&t, 0, j)).unwrap();
    discarded.discard();
    assert_eq!(writer.episode_count(), 1);
    drop(writer);
    assert_eq!(Dataset::open(dir.path()).unwrap().episodes().len(), 1);
}
