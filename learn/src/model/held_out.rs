//! A network's open-loop error on held-out episodes beside "no change" (persistence), as
//! training measures it ([`crate::train::held_out`]) and a model or library stores it.

use serde::{Deserialize, Serialize};

/// One network's held-out error beside persistence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldOutError {
    /// Network name.
    pub network: String,
    /// Held-out samples (model steps) evaluated.
    pub samples: usize,
    /// Per channel `[θ… ω… τ…]`, the network's MSE (normalised units).
    pub model: Vec<f64>,
    /// Per channel, persistence's MSE.
    pub persistence: Vec<f64>,
}

impl HeldOutError {
    fn part(v: &[f64], which: usize) -> f64 {
        let j = v.len() / 3;
        let s = &v[which * j..(which + 1) * j];
        s.iter().sum::<f64>() / j.max(1) as f64
    }

    /// Mean over joints of `[θ, ω, τ]` MSE: (network, persistence).
    pub fn by_kind(&self) -> [(f64, f64); 3] {
        [0, 1, 2].map(|k| (Self::part(&self.model, k), Self::part(&self.persistence, k)))
    }

    /// Network θ MSE over persistence θ MSE (below 1: it beats "no change").
    pub fn theta_ratio(&self) -> f64 {
        let [(m, p), _, _] = self.by_kind();
        m / p
    }

    /// The sample-weighted mean of `rows` as one row named `name (K with held-out data)`
    /// (`None` if empty).
    pub fn pooled(rows: &[HeldOutError], name: &str) -> Option<HeldOutError> {
        let first = rows.first()?;
        let total: usize = rows.iter().map(|r| r.samples).sum();
        let mean = |f: &dyn Fn(&HeldOutError) -> &Vec<f64>| -> Vec<f64> {
            (0..f(first).len())
                .map(|c| {
                    rows.iter().map(|r| f(r)[c] * r.samples as f64).sum::<f64>()
                        / total.max(1) as f64
                })
                .collect()
        };
        Some(HeldOutError {
            network: format!("{name} ({} with held-out data)", rows.len()),
            samples: total,
            model: mean(&|r| &r.model),
            persistence: mean(&|r| &r.persistence),
        })
    }

    /// Whether it beats persistence on the joint angles.
    pub fn beats_persistence(&self) -> bool {
        self.theta_ratio() < 1.0
    }
}
