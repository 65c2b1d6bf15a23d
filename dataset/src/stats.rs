//! `meta/stats.json` and the per-episode `stats/<feature>/<stat>` columns of the episodes
//! table: per feature and per dimension, LeRobot v3's `min`, `max`, `mean`, `std`
//! (population), `count` and the quantiles `q01`, `q10`, `q50`, `q90`, `q99`.
//!
//! Per episode, quantiles are estimated as LeRobot's `RunningQuantileStats` does: a 5000-bin
//! histogram over [min − 1e-10, max + 1e-10], interpolated linearly within the bin that
//! reaches `q · count` (an episode of one tick takes the mean). Across episodes, moments are
//! merged with Chan's parallel-variance formula (what LeRobot's `aggregate_stats` computes),
//! and quantiles as LeRobot merges them: the minimum over episodes for q ≤ 0.5, the maximum
//! for q > 0.5 (a conservative envelope, not a global quantile). Appending never rereads
//! old data.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{json, Map, Value};

use crate::data_file::{Columns, Placement};
use crate::error::DatasetError;
use crate::layout::{
    ACTION, COMMAND, EPISODE_INDEX, FRAME_INDEX, INDEX, STATE, TASK_INDEX, TIMESTAMP,
};

/// The quantiles every feature's statistics carry: LeRobot's key and the probability.
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// Histogram bins of the per-episode quantile estimate (LeRobot's `num_quantile_bins`).
const QUANTILE_BINS: usize = 5000;

/// Statistics of one feature over a set of ticks, one entry per dimension.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureStats {
    /// Number of ticks the statistics cover.
    pub count: u64,
    /// Mean per dimension (feature units).
    pub mean: Vec<f64>,
    /// Population standard deviation per dimension (feature units).
    pub std: Vec<f64>,
    /// Minimum per dimension.
    pub min: Vec<f64>,
    /// Maximum per dimension.
    pub max: Vec<f64>,
    /// Per dimension, the quantiles of [`QUANTILES`], in that order (`quantiles[2]` is q50).
    pub quantiles: [Vec<f64>; 5],
}

/// Running moments of one feature.
#[derive(Debug, Clone, PartialEq)]
struct Moments {
    count: u64,
    mean: Vec<f64>,
    /// Population variance per dimension. Stored as the variance (not the sum of squared
    /// deviations) so that publishing and reading back is exact: `sqrt(s²) == s`, hence
    /// an episode's moments rebuilt from its published statistics are bit-identical.
    var: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
    quantiles: [Vec<f64>; 5],
}

impl Moments {
    fn empty(width: usize) -> Self {
        Self {
            count: 0,
            mean: vec![0.0; width],
            var: vec![0.0; width],
            min: vec![f64::INFINITY; width],
            max: vec![f64::NEG_INFINITY; width],
            quantiles: std::array::from_fn(|_| vec![0.0; width]),
        }
    }

    /// Two-pass moments and histogram quantiles of `rows` rows of `width` values given by `value(row, dim)`.
    fn of(rows: usize, width: usize, value: impl Fn(usize, usize) -> f64) -> Self {
        let mut m = Self::empty(width);
        m.count = rows as u64;
        for r in 0..rows {
            for k in 0..width {
                let v = value(r, k);
                m.mean[k] += v;
                m.min[k] = m.min[k].min(v);
                m.max[k] = m.max[k].max(v);
            }
        }
        for k in 0..width {
            m.mean[k] /= rows.max(1) as f64;
        }
        for r in 0..rows {
            for k in 0..width {
                let d = value(r, k) - m.mean[k];
                m.var[k] += d * d;
            }
        }
        for v in &mut m.var {
            *v /= rows.max(1) as f64;
        }
        let mut histogram = Vec::new();
        for k in 0..width {
            let q = if rows < 2 {
                [m.mean[k]; 5]
            } else {
                histogram_quantiles(rows, |r| value(r, k), m.min[k], m.max[k], &mut histogram)
            };
            for (i, v) in q.into_iter().enumerate() {
                m.quantiles[i][k] = v;
            }
        }
        m
    }

    /// Chan et al.'s merge of two disjoint sets' moments.
    fn merge(&mut self, other: &Moments) {
        if other.count == 0 {
            return;
        }
        if self.count == 0 {
            *self = other.clone();
            return;
        }
        let (na, nb) = (self.count as f64, other.count as f64);
        let n = na + nb;
        for k in 0..self.mean.len() {
            let delta = other.mean[k] - self.mean[k];
            self.mean[k] += delta * nb / n;
            let m2 = self.var[k] * na + other.var[k] * nb + delta * delta * na * nb / n;
            self.var[k] = m2 / n;
            self.min[k] = self.min[k].min(other.min[k]);
            self.max[k] = self.max[k].max(other.max[k]);
            for (i, (_, p)) in QUANTILES.iter().enumerate() {
                let (a, b) = (self.quantiles[i][k], other.quantiles[i][k]);
                self.quantiles[i][k] = if *p <= 0.5 { a.min(b) } else { a.max(b) };
            }
        }
        self.count += other.count;
    }

    fn public(&self) -> FeatureStats {
        FeatureStats {
            count: self.count,
            mean: self.mean.clone(),
            std: self.var.iter().map(|v| v.max(0.0).sqrt()).collect(),
            min: self.min.clone(),
            max: self.max.clone(),
            quantiles: self.quantiles.clone(),
        }
    }

    /// The moments behind published statistics (variance from the population std).
    fn from_public(s: &FeatureStats) -> Self {
        Self {
            count: s.count,
            mean: s.mean.clone(),
            var: s.std.iter().map(|d| d * d).collect(),
            min: s.min.clone(),
            max: s.max.clone(),
            quantiles: s.quantiles.clone(),
        }
    }
}

/// LeRobot's histogram quantile estimate of the `rows` values `value(r)` spanning
/// [`min`, `max`] (`histogram` is scratch space), for each of [`QUANTILES`].
fn histogram_quantiles(
    rows: usize,
    value: impl Fn(usize) -> f64,
    min: f64,
    max: f64,
    histogram: &mut Vec<u64>,
) -> [f64; 5] {
    let (lo, hi) = (min - 1e-10, max + 1e-10);
    let step = (hi - lo) / QUANTILE_BINS as f64;
    let edge = |i: usize| {
        if i >= QUANTILE_BINS {
            hi
        } else {
            lo + i as f64 * step
        }
    };
    histogram.clear();
    histogram.resize(QUANTILE_BINS, 0);
    for r in 0..rows {
        let v = value(r);
        // Bins are [edge(b), edge(b+1)), the last one closed, as numpy's histogram.
        let mut b = (((v - lo) / step) as usize).min(QUANTILE_BINS - 1);
        if b > 0 && v < edge(b) {
            b -= 1;
        } else if b + 1 < QUANTILE_BINS && v >= edge(b + 1) {
            b += 1;
        }
        histogram[b] += 1;
    }
    let mut cumulative = 0u64;
    for h in histogram.iter_mut() {
        cumulative += *h;
        *h = cumulative;
    }
    QUANTILES.map(|(_, q)| {
        let target = q * rows as f64;
        // First bin whose cumulative count reaches the target (numpy's searchsorted, left).
        let idx = histogram.partition_point(|&c| (c as f64) < target);
        if idx == 0 {
            return edge(0);
        }
        if idx >= QUANTILE_BINS {
            return edge(QUANTILE_BINS);
        }
        let before = histogram[idx - 1] as f64;
        let in_bin = histogram[idx] as f64 - before;
        if in_bin == 0.0 {
            return edge(idx);
        }
        edge(idx) + (target - before) / in_bin * (edge(idx + 1) - edge(idx))
    })
}

/// Statistics of every feature of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Stats {
    features: BTreeMap<&'static str, Moments>,
}

/// The list-valued statistics of every feature, in the order LeRobot writes them (`count`,
/// a one-element list of the tick count, goes after `std`).
pub(crate) const LIST_STATS: [&str; 9] = [
    "min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99",
];

/// The features with statistics and their widths for `joints` joints.
pub(crate) fn widths(joints: usize) -> [(&'static str, usize); 8] {
    [
        (STATE, 3 * joints),
        (ACTION, 3 * joints),
        (COMMAND, 4 * joints),
        (TIMESTAMP, 1),
        (FRAME_INDEX, 1),
        (EPISODE_INDEX, 1),
        (INDEX, 1),
        (TASK_INDEX, 1),
    ]
}

impl Stats {
    /// No tick yet.
    pub fn empty(joints: usize) -> Self {
        Self {
            features: widths(joints)
                .into_iter()
                .map(|(name, w)| (name, Moments::empty(w)))
                .collect(),
        }
    }

    /// Statistics of one episode (in their published form).
    pub fn of_episode(joints: usize, columns: &Columns, placement: Placement) -> Self {
        let n = columns.len();
        let block = |data: &[f32], w: usize| Moments::of(n, w, |r, k| f64::from(data[r * w + k]));
        let scalar = |f: &dyn Fn(usize) -> f64| Moments::of(n, 1, |r, _| f(r));
        let mut features = BTreeMap::new();
        features.insert(STATE, block(&columns.follower, 3 * joints));
        features.insert(ACTION, block(&columns.leader, 3 * joints));
        features.insert(COMMAND, block(&columns.command, 4 * joints));
        features.insert(TIMESTAMP, block(&columns.timestamps, 1));
        features.insert(FRAME_INDEX, scalar(&|r| r as f64));
        features.insert(EPISODE_INDEX, scalar(&|_| placement.episode as f64));
        features.insert(INDEX, scalar(&|r| (placement.from_index + r) as f64));
        features.insert(TASK_INDEX, scalar(&|_| placement.task_index as f64));
        // As published (variance = std²): merging these or the copies read back from the
        // episodes table gives the same bits, so a rebuilt stats.json equals the original.
        for m in features.values_mut() {
            *m = Moments::from_public(&m.public());
        }
        Self { features }
    }

    /// Adds another set of ticks (e.g. a new episode).
    pub fn merge(&mut self, other: &Stats) {
        for (name, m) in &mut self.features {
            if let Some(o) = other.features.get(name) {
                m.merge(o);
            }
        }
    }

    /// Ticks covered (the same for every feature).
    pub fn count(&self) -> u64 {
        self.features.values().next().map_or(0, |m| m.count)
    }

    /// Public per-feature view.
    pub fn public(&self) -> BTreeMap<String, FeatureStats> {
        self.features
            .iter()
            .map(|(name, m)| (name.to_string(), m.public()))
            .collect()
    }

    /// The values of list statistic `stat` (one of [`LIST_STATS`]) of `feature`.
    pub fn list(&self, feature: &str, stat: &str) -> Option<Vec<f64>> {
        let m = self.features.get(feature)?.public();
        Some(match stat {
            "min" => m.min,
            "max" => m.max,
            "mean" => m.mean,
            "std" => m.std,
            q => {
                let i = QUANTILES.iter().position(|(k, _)| *k == q)?;
                m.quantiles[i].clone()
            }
        })
    }

    /// Builds statistics for `joints` joints from lookups: `list(feature, stat, width)`
    /// gives the `width` values of a list statistic ([`LIST_STATS`]), `count(feature)` its
    /// tick count. `mismatch(field, problem)` reports features whose counts differ.
    pub fn from_lookup(
        joints: usize,
        mut list: impl FnMut(&'static str, &'static str, usize) -> Result<Vec<f64>, DatasetError>,
        mut count: impl FnMut(&'static str) -> Result<u64, DatasetError>,
        mismatch: impl Fn(String, String) -> DatasetError,
    ) -> Result<Self, DatasetError> {
        let mut stats = Self::empty(joints);
        for (name, width) in widths(joints) {
            let mut get = |stat| list(name, stat, width);
            let public = FeatureStats {
                min: get("min")?,
                max: get("max")?,
                mean: get("mean")?,
                std: get("std")?,
                quantiles: [
                    get("q01")?,
                    get("q10")?,
                    get("q50")?,
                    get("q90")?,
                    get("q99")?,
                ],
                count: count(name)?,
            };
            stats.features.insert(name, Moments::from_public(&public));
        }
        let n = stats.count();
        if let Some((name, m)) = stats.features.iter().find(|(_, m)| m.count != n) {
            return Err(mismatch(
                format!("{name}.count"),
                format!("{} differs from the other features' {n}", m.count),
            ));
        }
        Ok(stats)
    }

    /// `meta/stats.json`'s text (`{}` while empty, as LeRobot writes no stats before data).
    pub fn to_json(&self) -> String {
        let mut root = Map::new();
        if self.count() > 0 {
            for name in self.features.keys() {
                let mut feature = Map::new();
                for stat in LIST_STATS {
                    feature.insert(stat.into(), json!(self.list(name, stat)));
                    if stat == "std" {
                        feature.insert("count".into(), json!([self.features[name].count]));
                    }
                }
                root.insert(name.to_string(), Value::Object(feature));
            }
        }
        let mut text = serde_json::to_string_pretty(&Value::Object(root)).unwrap_or_default();
        text.push('\n');
        text
    }

    /// Parses `meta/stats.json` written by [`Stats::to_json`] for `joints` joints (a file
    /// without quantiles, from before they were written, is refused: the writer rebuilds it).
    pub fn from_json(path: &Path, text: &[u8], joints: usize) -> Result<Self, DatasetError> {
        let value: Value = serde_json::from_slice(text).map_err(|source| DatasetError::Json {
            path: path.into(),
            source,
        })?;
        let Value::Object(root) = value else {
            return Err(DatasetError::invalid(path, "(top level)", "not an object"));
        };
        if root.is_empty() {
            return Ok(Self::empty(joints));
        }
        let list = |name: &str, stat: &str, width: usize| -> Result<Vec<f64>, DatasetError> {
            let field = format!("{name}.{stat}");
            let values = root
                .get(name)
                .and_then(|f| f.get(stat))
                .and_then(Value::as_array)
                .ok_or_else(|| DatasetError::invalid(path, &field, "missing list"))?;
            let parsed: Option<Vec<f64>> = values.iter().map(Value::as_f64).collect();
            match parsed {
                Some(v) if v.len() == width => Ok(v),
                _ => Err(DatasetError::invalid(
                    path,
                    field,
                    format!(
                        "expected {width} numbers, found {}",
                        Value::Array(values.clone())
                    ),
                )),
            }
        };
        let count = |name: &str| {
            root.get(name)
                .and_then(|f| f.get("count"))
                .and_then(Value::as_array)
                .and_then(|c| c.first())
                .and_then(Value::as_u64)
                .ok_or_else(|| DatasetError::invalid(path, format!("{name}.count"), "missing [n]"))
        };
        Self::from_lookup(joints, list, count, |field, problem| {
            DatasetError::invalid(path, field, problem)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_moments_equal_moments_of_the_union() {
        let data: Vec<f64> = (0..37)
            .map(|i| ((i * 7919) % 101) as f64 * 0.37 - 5.0)
            .collect();
        let whole = Moments::of(data.len(), 1, |r, _| data[r]);
        let mut merged = Moments::of(10, 1, |r, _| data[r]);
        merged.merge(&Moments::of(27, 1, |r, _| data[10 + r]));
        assert_eq!(merged.count, whole.count);
        let (a, b) = (merged.public(), whole.public());
        assert!(
            (a.mean[0] - b.mean[0]).abs() < 1e-12,
            "{} vs {}",
            a.mean[0],
            b.mean[0]
        );
        assert!(
            (a.std[0] - b.std[0]).abs() < 1e-12,
            "{} vs {}",
            a.std[0],
            b.std[0]
        );
        assert_eq!((a.min, a.max), (b.min, b.max));
    }
}
