//! The learner of the upper LSTMs (the plain one and the learning-based one with its proportion
//! head): whole-window batches of the prepared episodes with input noise, gradients by
//! [`super::bptt`], Adam, and the weight average of [`TrainConfig::weight_average_batches`].

use super::bptt::{self, Adam, Batch, FlatLstm, PrimitiveBank, RunSpec, Steps, Tapes};
use super::config::TrainConfig;
use super::fit::{Learner, NoiseRng};
use super::nets::LstmNet;
use crate::error::LearnError;
use crate::prepare::{Prepared, SampleAt};
use burn::tensor::Device;
use rand_core::Rng;

/// An upper LSTM in training (see the module doc).
pub struct UpperLearner<'a> {
    data: &'a Prepared,
    cfg: &'a TrainConfig,
    bank: Option<PrimitiveBank>,
    net: FlatLstm,
    adam: Adam,
    /// Running average of the weights and the updates folded into it.
    average: (Vec<f32>, usize),
    tapes: Tapes,
    grad: Vec<f32>,
    buffers: Buffers,
    device: Device,
}

impl<'a> UpperLearner<'a> {
    /// Trains `net` (initial weights, on the autodiff `device`) on `data`'s windows the way
    /// `cfg` runs it; with `bank` the learning-based loss over those frozen primitives.
    pub fn new(
        net: &LstmNet,
        data: &'a Prepared,
        cfg: &'a TrainConfig,
        bank: Option<PrimitiveBank>,
        device: &Device,
    ) -> Result<Self, LearnError> {
        let net = FlatLstm::from_net(net)?;
        Ok(Self {
            data,
            cfg,
            bank,
            grad: vec![0.0; net.params.len()],
            net,
            adam: Adam::default(),
            average: (Vec::new(), 0),
            tapes: Tapes::new(cfg.batch_chunks),
            buffers: Default::default(),
            device: device.clone(),
        })
    }
}

/// Buffers of one batch: inputs, plan targets, leader targets.
type Buffers = (Vec<f32>, Vec<f32>, Vec<f32>);

/// The loss of the windows `at` under `net` the way `cfg` runs it (input noise from `rng` in
/// training), with `grad` its gradient.
#[allow(clippy::too_many_arguments)]
fn batch_loss(
    data: &Prepared,
    cfg: &TrainConfig,
    bank: Option<&PrimitiveBank>,
    net: &FlatLstm,
    at: &[SampleAt],
    mut rng: Option<&mut NoiseRng>,
    (tapes, buffers): (&mut Tapes, &mut Buffers),
    grad: Option<&mut [f32]>,
) -> f64 {
    // The offset is drawn only where there is a proportion loss to stride, so the plain
    // upper LSTM's noise is the same at every stride.
    let steps = match rng.as_deref_mut() {
        Some(rng) if cfg.proportion_stride > 1 && bank.is_some() => Steps {
            stride: cfg.proportion_stride,
            offset: (rng.next_u64() % cfg.proportion_stride as u64) as usize,
        },
        _ => Steps {
            stride: cfg.proportion_stride.max(1),
            offset: 0,
        },
    };
    let (x, yf, yl) = buffers;
    data.window_batch(at, x, yf, yl);
    let d = data.dim;
    let row = d * cfg.rollout_steps.max(1);
    *x = super::noisy(std::mem::take(x), cfg.input_noise, rng, row, d);
    let batch = Batch {
        x,
        yf,
        yl,
        windows: at.len(),
        steps: data.sequence_length,
    };
    let bank = bank.map(|b| (b, steps));
    bptt::chunked_loss(net, &run_spec(data, cfg), bank, &batch, tapes, grad)
}

/// How `cfg` runs an upper LSTM on `data`.
pub fn run_spec(data: &Prepared, cfg: &TrainConfig) -> RunSpec {
    RunSpec::of(data, cfg.rollout_steps, cfg.rollout_pull)
}

impl Learner for UpperLearner<'_> {
    type Model = LstmNet;

    fn step(&mut self, batch: &[SampleAt], rng: &mut NoiseRng) -> Result<f64, LearnError> {
        let value = batch_loss(
            self.data,
            self.cfg,
            self.bank.as_ref(),
            &self.net,
            batch,
            Some(rng),
            (&mut self.tapes, &mut self.buffers),
            Some(&mut self.grad),
        );
        if value.is_finite() {
            self.adam.step(
                &mut self.net.params,
                &self.grad,
                self.cfg.learning_rate as f32,
            );
            let span = self.cfg.weight_average_batches;
            if span > 0 {
                let (avg, updates) = &mut self.average;
                let fresh = super::average::fresh_weight(*updates, span);
                if avg.len() == self.net.params.len() {
                    for (a, p) in avg.iter_mut().zip(&self.net.params) {
                        *a = *a * (1.0 - fresh) + p * fresh;
                    }
                } else {
                    avg.clone_from(&self.net.params);
                }
                *updates += 1;
            }
        }
        Ok(value)
    }

    fn model(&self) -> LstmNet {
        let (avg, _) = &self.average;
        if avg.is_empty() {
            self.net.to_net(&self.device)
        } else {
            FlatLstm {
                params: avg.clone(),
                ..self.net.clone()
            }
            .to_net(&self.device)
        }
    }

    fn loss(&self, model: &LstmNet, batch: &[SampleAt]) -> Result<f64, LearnError> {
        let net = FlatLstm::from_net(model)?;
        let (mut tapes, mut buffers) = (Tapes::new(self.cfg.batch_chunks), Buffers::default());
        Ok(batch_loss(
            self.data,
            self.cfg,
            self.bank.as_ref(),
            &net,
            batch,
            None,
            (&mut tapes, &mut buffers),
            None,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::Activation;
    use crate::prepare::prepare;
    use crate::train::nets::{to_vec, Init, MlpNet};
    use crate::train::{prepare_config, reference};
    use burn::tensor::Tensor;

    /// Burn's gradient of `loss` for `net`, in [`FlatLstm`]'s layout.
    fn burn_grad(net: &LstmNet, loss: &Tensor<1>) -> Vec<f32> {
        let grads = loss.backward();
        let g = |t: Tensor<2>| to_vec(t.grad(&grads).expect("a gradient")).expect("reads");
        let g1 = |t: Tensor<1>| to_vec(t.grad(&grads).expect("a gradient")).expect("reads");
        let mut flat = Vec::new();
        for l in &net.layers {
            flat.extend(g(l.input.weight.val()));
            flat.extend(g(l.recurrent.weight.val()));
            flat.extend(g1(l.input.bias.as_ref().expect("bias").val()));
        }
        flat.extend(g(net.head.weight.val()));
        flat.extend(g1(net.head.bias.as_ref().expect("bias").val()));
        flat
    }

    fn assert_close(what: &str, mine: f64, burn: f64, grad: &[f32], burn_grad: &[f32]) {
        assert!(
            (mine - burn).abs() <= 1e-5 * burn.abs().max(1e-3),
            "{what}: loss {mine} against burn's {burn}"
        );
        assert_eq!(grad.len(), burn_grad.len(), "{what}: gradient length");
        let scale = burn_grad.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let worst = grad
            .iter()
            .zip(burn_grad)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(scale > 0.0, "{what}: burn's gradient is zero");
        assert!(
            worst <= 2e-4 * scale,
            "{what}: gradient off by {worst} (largest component {scale})"
        );
    }

    #[test]
    fn loss_and_gradient_match_burns_autodiff_in_every_way_the_lstm_runs() {
        let data = crate::synthetic::demonstrations(4, 700);
        let roles = crate::roles::assign(&data, "", &[]).expect("roles");
        for (every, pull, residual, activation) in [
            (1, 0.0, true, Activation::Relu),
            (4, 0.0, true, Activation::Relu),
            (4, 0.2, true, Activation::Tanh),
            (3, 0.0, false, Activation::Relu),
        ] {
            let cfg = TrainConfig {
                horizon: 2,
                rollout_steps: every,
                rollout_pull: pull,
                residual,
                activation,
                // burn's reference scores every step.
                proportion_stride: 1,
                ..TrainConfig::quick()
            };
            let what = format!("every {every}, pull {pull}, residual {residual}");
            let prepared = prepare(&data, &roles, &prepare_config(&cfg, 20)).expect("prepares");
            let (d, nd) = (prepared.dim, prepared.dim * prepared.horizon);
            let device = Device::flex().autodiff();
            let at = &prepared.windows.0[..3];
            assert!(
                prepared.sequence_length > 2 * every,
                "{what}: windows too short"
            );
            let mut init = Init::new(5);
            let lower = [d + nd, 8, 8, d];
            let prims: Vec<MlpNet> = (0..3)
                .map(|_| MlpNet::new(&lower, &mut init, &device))
                .collect();
            for bank in [None, Some(&prims)] {
                let outputs = nd + bank.map_or(0, |p| p.len());
                let net = LstmNet::new(d, 6, 2, outputs, &mut init, &device);
                let (mut x, mut yf, mut yl) = (Vec::new(), Vec::new(), Vec::new());
                prepared.window_batch(at, &mut x, &mut yf, &mut yl);
                let batch = Batch {
                    x: &x,
                    yf: &yf,
                    yl: &yl,
                    windows: at.len(),
                    steps: prepared.sequence_length,
                };
                let spec = run_spec(&prepared, &cfg);
                let reference = match bank {
                    None => reference::upper_loss(&net, &spec, &batch, &device),
                    Some(p) => {
                        reference::learning_loss(&net, p, activation, &spec, &batch, &device)
                    }
                };
                let want = to_vec(reference.clone()).expect("reads")[0] as f64;
                let want_grad = burn_grad(&net, &reference);
                let flat = FlatLstm::from_net(&net).expect("flat");
                assert_eq!(flat.to_net(&device).layers.len(), 2);
                assert_eq!(
                    FlatLstm::from_net(&flat.to_net(&device)).expect("flat"),
                    flat,
                    "{what}: the flat layout round-trips"
                );
                let bank = bank.map(|p| PrimitiveBank::new(p, activation).expect("bank"));
                // The 3 windows whole, split 2 + 1, and in 4 chunks (one of them empty).
                for chunks in [1, 2, 4] {
                    let mut grad = vec![0.0; flat.params.len()];
                    let (mut tapes, mut buffers) = (Tapes::new(chunks), Buffers::default());
                    let got = batch_loss(
                        &prepared,
                        &cfg,
                        bank.as_ref(),
                        &flat,
                        at,
                        None,
                        (&mut tapes, &mut buffers),
                        Some(&mut grad),
                    );
                    let what = format!("{what}, primitives {}, chunks {chunks}", bank.is_some());
                    assert_close(&what, got, want, &grad, &want_grad);
                }
            }
        }
    }

    #[test]
    fn the_proportion_stride_leaves_the_plain_upper_lstm_alone() {
        use rand_core::SeedableRng;
        let data = crate::synthetic::demonstrations(4, 700);
        let roles = crate::roles::assign(&data, "", &[]).expect("roles");
        let device = Device::flex().autodiff();
        let trained = |stride: usize| {
            let cfg = TrainConfig {
                horizon: 2,
                proportion_stride: stride,
                ..TrainConfig::quick()
            };
            let prepared = prepare(&data, &roles, &prepare_config(&cfg, 20)).expect("prepares");
            let net = LstmNet::new(
                prepared.dim,
                6,
                2,
                prepared.dim * prepared.horizon,
                &mut Init::new(5),
                &device,
            );
            let mut learner =
                UpperLearner::new(&net, &prepared, &cfg, None, &device).expect("learner");
            let mut rng = NoiseRng::seed_from_u64(3);
            for _ in 0..3 {
                learner
                    .step(&prepared.windows.0[..2], &mut rng)
                    .expect("steps");
            }
            learner.net.params.clone()
        };
        assert_eq!(trained(1), trained(4));
    }

    #[test]
    fn the_kept_weights_are_the_running_average_of_the_steps() {
        use rand_core::SeedableRng;
        let data = crate::synthetic::demonstrations(4, 700);
        let roles = crate::roles::assign(&data, "", &[]).expect("roles");
        let device = Device::flex().autodiff();
        let cfg = TrainConfig {
            horizon: 2,
            weight_average_batches: 2,
            ..TrainConfig::quick()
        };
        let prepared = prepare(&data, &roles, &prepare_config(&cfg, 20)).expect("prepares");
        let (d, n) = (prepared.dim, prepared.horizon);
        let net = LstmNet::new(d, 6, 2, n * d, &mut Init::new(5), &device);
        let mut learner = UpperLearner::new(&net, &prepared, &cfg, None, &device).expect("learner");
        let mut rng = NoiseRng::seed_from_u64(3);
        let mut seen = Vec::new();
        for _ in 0..3 {
            learner
                .step(&prepared.windows.0[..2], &mut rng)
                .expect("steps");
            seen.push(learner.net.params.clone());
        }
        // Weights 1, then 1/2, then 1/2 (the span): ((p1 + p2) / 2 + p3) / 2.
        let kept = FlatLstm::from_net(&learner.model()).expect("flat");
        for (k, got) in kept.params.iter().enumerate() {
            let want = ((seen[0][k] + seen[1][k]) / 2.0 + seen[2][k]) / 2.0;
            assert!(
                (got - want).abs() <= 1e-6 * want.abs().max(1.0),
                "weight {k}: {got} vs {want}"
            );
        }
        assert_ne!(kept.params, seen[2], "the average is not the last step");
    }
}
