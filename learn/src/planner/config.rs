//! Settings of the MC-MPC planners (sampling- and playback-based).

use super::weighting::Temperature;
use crate::kernels::Precision;
use serde::{Deserialize, Serialize};

/// MC-MPC settings. Costs and noise are in normalised units (z-scores of the leader data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SamplingConfig {
    /// Std of the Gaussian noise added to each primitive's `L̂(k+1)`, normalised units.
    pub noise_std: f32,
    /// Samples drawn per primitive (the paper: 10, so 50 primitives give 500 samples).
    pub samples_per_primitive: usize,
    /// Keep the first sample of every primitive noise-free (the primitive's own output).
    pub include_noise_free: bool,
    /// Only the `top_m` cheapest samples get a weight.
    pub top_m: usize,
    /// Temperature ρ of `exp(−(L − L_min)/ρ)`.
    pub temperature: Temperature,
    /// Weight α of the joint-angle MSE.
    pub alpha: f32,
    /// Weight β of the joint-velocity MSE.
    pub beta: f32,
    /// Weight γ of the joint-torque MSE.
    pub gamma: f32,
    /// Seed of the noise stream; same seed and inputs ⇒ same commands.
    pub seed: u64,
    /// Storage precision of the primitive bank's weights: `f32` (default, equal to burn),
    /// `bf16` (half the bytes streamed per update, ~3 significant digits per weight) or `int8`
    /// (a quarter, one scale per output channel), `int8-int16` (the same int8 weights computed
    /// in integers against int16-quantised activations, see `kernels::integer`). Noise is still
    /// added after the network.
    pub primitive_precision: Precision,
    /// Storage and compute precision of the L-to-F MLP run over all `P·S` samples: `f32`
    /// (default, equal to burn) or any of the primitive bank's precisions.
    pub l_to_f_precision: Precision,
    /// Run the second half of the primitive bank and of the L-to-F batch on a persistent
    /// helper thread (a second core): the same commands, bit for bit, in less time
    /// (`planner-bench`'s `+h` rows). Off by default; `hpm run` turns it on where the machine
    /// has a core for it besides the servo cycle and the planner.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub helper_thread: bool,
}

impl Default for SamplingConfig {
    fn default() -> Self {
        Self {
            noise_std: 0.1,
            samples_per_primitive: 10,
            include_noise_free: true,
            top_m: 50,
            // Scale-free, as in Nakatani's MC-MPC: MPPI's fixed λ is very sensitive to the
            // cost scale, which changes with the task and the normalisation.
            temperature: Temperature::RelativeToWorstElite(0.2),
            // Velocity and torque weigh less than angle. The cost looks one model period
            // ahead: against a target at rest, every sample that starts the follower towards
            // a position gap scores a velocity error, and the execution objects' weight and
            // stiffness make the demonstrated torques unreachable. At equal weights the
            // playback planner held the follower 0.06 rad short of the grasp pose and placed
            // the object in 1 of 10 right-to-left trials, at 0.1 / 0.3 in 9 of 10 (trials
            // seeded apart from the demo's; 40 ms model period).
            alpha: 1.0,
            beta: 0.1,
            gamma: 0.3,
            seed: 0,
            primitive_precision: Precision::F32,
            l_to_f_precision: Precision::F32,
            helper_thread: false,
        }
    }
}

impl SamplingConfig {
    /// Rejects values the planner cannot run with, naming the field.
    pub fn validate(&self) -> Result<(), crate::error::LearnError> {
        use crate::error::LearnError::Config;
        if !(self.noise_std >= 0.0 && self.noise_std.is_finite()) {
            return Err(Config {
                field: "noise_std",
                value: self.noise_std.to_string(),
                reason: "must be finite and ≥ 0",
            });
        }
        if self.samples_per_primitive == 0 {
            return Err(Config {
                field: "samples_per_primitive",
                value: "0".into(),
                reason: "must be ≥ 1",
            });
        }
        if self.top_m == 0 {
            return Err(Config {
                field: "top_m",
                value: "0".into(),
                reason: "must be ≥ 1",
            });
        }
        let rho = match self.temperature {
            Temperature::Absolute(r) | Temperature::RelativeToWorstElite(r) => r,
        };
        if !(rho > 0.0 && rho.is_finite()) {
            return Err(Config {
                field: "temperature",
                value: rho.to_string(),
                reason: "must be finite and > 0",
            });
        }
        for (field, v) in [
            ("alpha", self.alpha),
            ("beta", self.beta),
            ("gamma", self.gamma),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(Config {
                    field,
                    value: v.to_string(),
                    reason: "must be finite and ≥ 0",
                });
            }
        }
        Ok(())
    }
}
