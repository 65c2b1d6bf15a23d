//! Per-channel z-score normalisation of joint states `[θ…, ω…, τ…]`.

use serde::{Deserialize, Serialize};

/// Mean and standard deviation per channel (3·J channels), physical units.
///
/// Statistics come from the leader data and are applied to leader and follower alike, so a
/// leader and a follower that agree map to the same normalised vector. The std is floored
/// (`std_floor`: 0.05 in both presets, 1 in public lab code) so near-constant channels — a
/// locked joint, a gripper that never moves — are not blown up into pure noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    /// Mean per channel.
    pub mean: Vec<f32>,
    /// Standard deviation per channel, after flooring.
    pub std: Vec<f32>,
}

impl Normaliser {
    /// Identity normalisation for `dim` channels.
    pub fn identity(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Statistics of `rows` (`[n × dim]` row-major) with the std floored at `std_floor`.
    /// Non-finite values are skipped.
    pub fn fit(rows: &[f32], dim: usize, std_floor: f32) -> Self {
        let mut sum = vec![0.0f64; dim];
        let mut sq = vec![0.0f64; dim];
        let mut count = vec![0usize; dim];
        for row in rows.chunks_exact(dim) {
            for (c, v) in row.iter().enumerate() {
                if v.is_finite() {
                    sum[c] += *v as f64;
                    sq[c] += (*v as f64) * (*v as f64);
                    count[c] += 1;
                }
            }
        }
        let mut mean = vec![0.0f32; dim];
        let mut std = vec![std_floor.max(f32::MIN_POSITIVE); dim];
        for c in 0..dim {
            if count[c] > 0 {
                let m = sum[c] / count[c] as f64;
                let var = (sq[c] / count[c] as f64 - m * m).max(0.0);
                mean[c] = m as f32;
                std[c] = (var.sqrt() as f32).max(std_floor).max(f32::MIN_POSITIVE);
            }
        }
        Self { mean, std }
    }

    /// Channels.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// `out = (x − mean) / std`.
    #[inline]
    pub fn normalise(&self, x: &[f32], out: &mut [f32]) {
        for (((o, v), m), s) in out.iter_mut().zip(x).zip(&self.mean).zip(&self.std) {
            *o = (v - m) / s;
        }
    }

    /// Normalises every row of `rows` in place.
    pub fn normalise_rows(&self, rows: &mut [f32]) {
        let dim = self.dim();
        for row in rows.chunks_exact_mut(dim) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = (*v - m) / s;
            }
        }
    }

    /// `out = z · std + mean`.
    #[inline]
    pub fn denormalise(&self, z: &[f32], out: &mut [f32]) {
        for (((o, v), m), s) in out.iter_mut().zip(z).zip(&self.mean).zip(&self.std) {
            *o = v * s + m;
        }
    }

    /// Denormalises every row of `rows` in place.
    pub fn denormalise_rows(&self, rows: &mut [f32]) {
        for row in rows.chunks_exact_mut(self.dim()) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = *v * s + m;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_floor() {
        // Channel 0 varies (std 2), channel 1 is constant (std floored at 1).
        let rows = [1.0, 5.0, 5.0, 5.0, 1.0, 5.0, 5.0, 5.0];
        let n = Normaliser::fit(&rows, 2, 1.0);
        assert!((n.mean[0] - 3.0).abs() < 1e-6, "mean {}", n.mean[0]);
        assert!((n.std[0] - 2.0).abs() < 1e-6, "std {}", n.std[0]);
        assert_eq!(n.std[1], 1.0);
        let mut z = [0.0; 2];
        let mut back = [0.0; 2];
        n.normalise(&[4.0, 6.0], &mut z);
        n.denormalise(&z, &mut back);
        assert!((back[0] - 4.0).abs() < 1e-6 && (back[1] - 6.0).abs() < 1e-6);
    }
}
