//! `meta/stats.json`: per feature and per dimension, LeRobot's `min`, `max`, `mean`, `std`
//! (population) and `count`. Kept as running accumulators (count, mean, M2) merged episode
//! by episode with Chan's parallel-variance formula, so appending never rereads old data.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{json, Map, Value};

use crate::data_file::{Columns, Placement};
use crate::error::DatasetError;
use crate::layout::{
    ACTION, COMMAND, EPISODE_INDEX, FRAME_INDEX, INDEX, STATE, TASK_INDEX, TIMESTAMP,
};

/// Statistics of one feature over all committed ticks, one entry per dimension.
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
}

/// Running moments of one feature.
#[derive(Debug, Clone, PartialEq)]
struct Moments {
    count: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
}

impl Moments {
    fn empty(width: usize) -> Self {
        Self {
            count: 0,
            mean: vec![0.0; width],
            m2: vec![0.0; width],
            min: vec![f64::INFINITY; width],
            max: vec![f64::NEG_INFINITY; width],
        }
    }

    /// Two-pass moments of `rows` rows of `width` values given by `value(row, dim)`.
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
                m.m2[k] += d * d;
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
            self.m2[k] += other.m2[k] + delta * delta * na * nb / n;
            self.min[k] = self.min[k].min(other.min[k]);
            self.max[k] = self.max[k].max(other.max[k]);
        }
        self.count += other.count;
    }

    fn public(&self) -> FeatureStats {
        let n = self.count.max(1) as f64;
        FeatureStats {
            count: self.count,
            mean: self.mean.clone(),
            std: self.m2.iter().map(|m2| (m2 / n).max(0.0).sqrt()).collect(),
            min: self.min.clone(),
            max: self.max.clone(),
        }
    }
}

/// Statistics of every feature of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Stats {
    features: BTreeMap<&'static str, Moments>,
}

/// The features with statistics and their widths for `joints` joints.
fn widths(joints: usize) -> [(&'static str, usize); 8] {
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

    /// Statistics of one episode.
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

    /// `meta/stats.json`'s text (`{}` while empty, as LeRobot writes no stats before data).
    pub fn to_json(&self) -> String {
        let mut root = Map::new();
        if self.count() > 0 {
            for (name, s) in self.public() {
                root.insert(
                    name,
                    json!({ "min": s.min, "max": s.max, "mean": s.mean, "std": s.std,
                            "count": [s.count] }),
                );
            }
        }
        let mut text = serde_json::to_string_pretty(&Value::Object(root)).unwrap_or_default();
        text.push('\n');
        text
    }

    /// Parses `meta/stats.json` written by [`Stats::to_json`] for `joints` joints.
    pub fn from_json(path: &Path, text: &[u8], joints: usize) -> Result<Self, DatasetError> {
        let value: Value = serde_json::from_slice(text).map_err(|source| DatasetError::Json {
            path: path.into(),
            source,
        })?;
        let mut stats = Self::empty(joints);
        let Value::Object(root) = value else {
            return Err(DatasetError::invalid(path, "(top level)", "not an object"));
        };
        if root.is_empty() {
            return Ok(stats);
        }
        for (name, width) in widths(joints) {
            let field = |stat: &str| format!("{name}.{stat}");
            let list = |stat: &str| -> Result<Vec<f64>, DatasetError> {
                let values = root
                    .get(name)
                    .and_then(|f| f.get(stat))
                    .and_then(Value::as_array)
                    .ok_or_else(|| DatasetError::invalid(path, field(stat), "missing list"))?;
                let parsed: Option<Vec<f64>> = values.iter().map(Value::as_f64).collect();
                match parsed {
                    Some(v) if v.len() == width => Ok(v),
                    _ => Err(DatasetError::invalid(
                        path,
                        field(stat),
                        format!(
                            "expected {width} numbers, found {}",
                            Value::Array(values.clone())
                        ),
                    )),
                }
            };
            let count = root
                .get(name)
                .and_then(|f| f.get("count"))
                .and_then(Value::as_array)
                .and_then(|c| c.first())
                .and_then(Value::as_u64)
                .ok_or_else(|| DatasetError::invalid(path, field("count"), "missing [n]"))?;
            let std = list("std")?;
            stats.features.insert(
                name,
                Moments {
                    count,
                    mean: list("mean")?,
                    m2: std.iter().map(|s| s * s * count as f64).collect(),
                    min: list("min")?,
                    max: list("max")?,
                },
            );
        }
        let count = stats.count();
        if let Some((name, m)) = stats.features.iter().find(|(_, m)| m.count != count) {
            return Err(DatasetError::invalid(
                path,
                format!("{name}.count"),
                format!("{} differs from the other features' {count}", m.count),
            ));
        }
        Ok(stats)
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
