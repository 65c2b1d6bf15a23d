//! One network's training loop: Adam, seeded shuffles, optional weight averaging, validation
//! each epoch, the kept epoch chosen by the validation loss or by a caller's selection score,
//! early stopping, a progress bar with the losses.

use super::average::WeightAverage;
use super::config::TrainConfig;
use crate::error::LearnError;
use crate::prepare::SampleAt;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use indicatif::ProgressBar;
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

/// Loss history of one network.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Curve {
    /// Network name.
    pub name: String,
    /// Mean training loss per epoch.
    pub train: Vec<f64>,
    /// Validation loss per epoch (NaN when there is no validation data).
    pub validation: Vec<f64>,
    /// Selection score per epoch when the kept epoch is chosen by one other than the
    /// validation loss (empty otherwise); lower is better.
    pub selection: Vec<f64>,
    /// Epoch (0-based) of the kept model.
    pub best_epoch: usize,
    /// Wall time spent training it, selection scores included, s.
    pub seconds: f64,
}

/// Score of a network's weights after an epoch (lower is better), computed on the held-out
/// data by the caller: what chooses the kept epoch and stops training early in place of the
/// validation loss.
pub type Selection<'a, M> = &'a dyn Fn(&M) -> Result<f64, LearnError>;

/// Noise source handed to the loss in training mode.
pub type NoiseRng = Xoshiro256PlusPlus;

/// Fisher–Yates shuffle with a seeded generator.
pub fn shuffle<T>(v: &mut [T], rng: &mut impl Rng) {
    for i in (1..v.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
}

/// A network with its optimiser: what [`fit`] steps, scores and keeps.
pub trait Learner {
    /// The network as burn holds it (on the training device).
    type Model: Module;
    /// The loss of `batch` with input noise from `rng` (before the step), then one optimiser
    /// step on it.
    fn step(&mut self, batch: &[SampleAt], rng: &mut NoiseRng) -> Result<f64, LearnError>;
    /// The weights to score and keep now (averaged when weight averaging is on).
    fn model(&self) -> Self::Model;
    /// The loss of `batch` without noise under `model` (a [`Self::model`] moved to the plain
    /// device by `valid()`).
    fn loss(&self, model: &Self::Model, batch: &[SampleAt]) -> Result<f64, LearnError>;
}

/// A burn module trained by burn's autodiff and Adam on the loss
/// `loss(model, batch, device, noise)` (`noise` is `Some` in training mode).
pub struct BurnLearner<M, F> {
    model: M,
    optim: ModuleOptimizer,
    average: WeightAverage,
    learning_rate: f64,
    device: Device,
    loss: F,
}

impl<M, F> BurnLearner<M, F>
where
    M: Module,
    F: Fn(&M, &[SampleAt], &Device, Option<&mut NoiseRng>) -> Tensor<1>,
{
    /// `model` on the autodiff `device`, at `cfg`'s learning rate and weight averaging.
    pub fn new(model: M, cfg: &TrainConfig, device: &Device, loss: F) -> Self {
        Self {
            model,
            optim: AdamConfig::new().init(),
            average: WeightAverage::new(cfg.weight_average_batches),
            learning_rate: cfg.learning_rate,
            device: device.clone(),
            loss,
        }
    }
}

impl<M, F> Learner for BurnLearner<M, F>
where
    M: Module,
    F: Fn(&M, &[SampleAt], &Device, Option<&mut NoiseRng>) -> Tensor<1>,
{
    type Model = M;

    fn step(&mut self, batch: &[SampleAt], rng: &mut NoiseRng) -> Result<f64, LearnError> {
        let l = (self.loss)(&self.model, batch, &self.device, Some(rng));
        let value = scalar(l.clone())?;
        if value.is_finite() {
            let grads = GradientsParams::from_grads(l.backward(), &self.model);
            self.model = self
                .optim
                .step(self.learning_rate, self.model.clone(), grads);
            self.average.update(&self.model);
        }
        Ok(value)
    }

    fn model(&self) -> M {
        self.average.apply(self.model.clone())
    }

    fn loss(&self, model: &M, batch: &[SampleAt]) -> Result<f64, LearnError> {
        scalar((self.loss)(
            model,
            batch,
            &self.device.clone().inner(),
            None,
        ))
    }
}

/// Trains `learner`'s network. Returns the weights with the best validation loss, or with
/// the best `select` score when there is one and validation data; then training stops only
/// once neither the score nor the validation loss improved for `patience` epochs.
#[allow(clippy::too_many_arguments)]
pub fn fit<L: Learner>(
    mut learner: L,
    name: &str,
    cfg: &TrainConfig,
    seed: u64,
    train: &[SampleAt],
    validation: &[SampleAt],
    bar: &ProgressBar,
    select: Option<Selection<'_, L::Model>>,
) -> Result<(L::Model, Curve), LearnError> {
    if train.is_empty() {
        return Err(LearnError::Data(format!("{name}: no training samples")));
    }
    let mut rng = NoiseRng::seed_from_u64(seed);
    let bs = cfg.batch_size.max(1);
    let mut order: Vec<SampleAt> = train.to_vec();
    let mut val: Vec<SampleAt> = validation.to_vec();
    shuffle(&mut val, &mut rng);
    val.truncate(cfg.validation_batches.max(1) * bs);
    let mut curve = Curve {
        name: name.to_string(),
        train: Vec::new(),
        validation: Vec::new(),
        selection: Vec::new(),
        best_epoch: 0,
        seconds: 0.0,
    };
    let started = std::time::Instant::now();
    let mut best = (f64::INFINITY, learner.model());
    let mut cursor = order.len();
    let mut since_best = 0;
    // Lowest validation loss so far: with a selection score, training also goes on while this
    // still falls (the score is noisy; an early lucky epoch must not end training).
    let mut best_loss = f64::INFINITY;
    // An epoch is at most one pass over the training samples (whole-episode LSTM windows
    // are few but long).
    let batches_per_epoch = cfg.batches_per_epoch.min(order.len().div_ceil(bs)).max(1);
    let max_epochs = if val.is_empty() {
        cfg.max_epochs.min(cfg.max_epochs_unvalidated.max(1))
    } else {
        cfg.max_epochs
    };
    bar.set_length((max_epochs * batches_per_epoch) as u64);
    bar.set_position(0);
    bar.set_message(name.to_string());
    for epoch in 0..max_epochs {
        let mut sum = 0.0;
        for _ in 0..batches_per_epoch {
            if cursor + bs > order.len() {
                shuffle(&mut order, &mut rng);
                cursor = 0;
            }
            let end = (cursor + bs).min(order.len());
            let batch = &order[cursor..end];
            cursor = end;
            let value = learner.step(batch, &mut rng)?;
            if !value.is_finite() {
                return Err(LearnError::Training(format!(
                    "{name}: loss became {value} at epoch {epoch}; lower learning_rate"
                )));
            }
            sum += value;
            bar.inc(1);
        }
        let train_loss = sum / batches_per_epoch as f64;
        // What is scored and kept: the averaged weights (the raw ones without averaging).
        let kept = learner.model();
        let (val_loss, selected) = if val.is_empty() {
            (f64::NAN, None)
        } else {
            let m = kept.valid();
            let mut total = 0.0;
            let mut count = 0;
            for chunk in val.chunks(bs) {
                total += learner.loss(&m, chunk)? * chunk.len() as f64;
                count += chunk.len();
            }
            let selected = select.map(|f| f(&m)).transpose()?;
            (total / count as f64, selected)
        };
        curve.train.push(train_loss);
        curve.validation.push(val_loss);
        if let Some(v) = selected {
            curve.selection.push(v);
        }
        let score = match selected {
            Some(v) if v.is_finite() => v,
            Some(_) => f64::INFINITY,
            None if val_loss.is_nan() => train_loss,
            None => val_loss,
        };
        bar.set_message(match selected {
            Some(v) => format!("{name} loss {train_loss:.4} val {val_loss:.4} select {v:.4}"),
            None => format!("{name} loss {train_loss:.4} val {val_loss:.4}"),
        });
        let loss_fell = selected.is_some() && val_loss < best_loss;
        best_loss = best_loss.min(val_loss);
        if score < best.0 {
            best = (score, kept);
            curve.best_epoch = epoch;
            since_best = 0;
        } else if loss_fell {
            since_best = 0;
        } else {
            since_best += 1;
            if since_best >= cfg.patience.max(1) {
                break;
            }
        }
    }
    curve.seconds = started.elapsed().as_secs_f64();
    Ok((best.1, curve))
}

fn scalar(t: Tensor<1>) -> Result<f64, LearnError> {
    let v = super::nets::to_vec(t)?;
    v.first()
        .map(|x| *x as f64)
        .ok_or_else(|| LearnError::Training("empty loss tensor".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::Activation;
    use crate::train::nets::{matrix, Init, MlpNet};
    use std::cell::Cell;

    /// A 1→1 MLP fitted to y = 2 with `select` in place of the loss; `target` 2 makes the loss
    /// fall every epoch, `None` makes it constant (`0 · output + 1`).
    fn run(select: Option<Selection<'_, MlpNet>>, cfg: &TrainConfig, target: Option<f32>) -> Curve {
        let device = Device::flex().autodiff();
        let model = MlpNet::new(&[1, 1], &mut Init::new(3), &device);
        let samples: Vec<SampleAt> = (0..8).map(|k| (0, k)).collect();
        let loss = |m: &MlpNet, at: &[SampleAt], dev: &Device, _: Option<&mut NoiseRng>| {
            let x = matrix(vec![1.0; at.len()], at.len(), 1, dev);
            let out = m.forward(x, Activation::Relu);
            match target {
                Some(t) => {
                    let y = matrix(vec![t; at.len()], at.len(), 1, dev);
                    (out - y).powi_scalar(2).mean()
                }
                None => (out.mul_scalar(0.0).add_scalar(1.0)).mean(),
            }
        };
        let bar = ProgressBar::hidden();
        let learner = BurnLearner::new(model, cfg, &device, loss);
        let (_, curve) =
            fit(learner, "net", cfg, 1, &samples, &samples, &bar, select).expect("trains");
        curve
    }

    #[test]
    fn a_selection_score_chooses_the_kept_epoch_and_stops_training_once_the_loss_stalls() {
        let cfg = TrainConfig {
            batch_size: 4,
            batches_per_epoch: 2,
            max_epochs: 20,
            patience: 3,
            validation_batches: 1,
            ..TrainConfig::quick()
        };
        // The loss alone keeps the last epoch (it falls every epoch) and runs them all.
        let by_loss = run(None, &cfg, Some(2.0));
        assert_eq!(by_loss.train.len(), 20);
        assert_eq!(by_loss.best_epoch, 19);
        assert!(by_loss.selection.is_empty());
        // A score best at the third epoch and worse after keeps that one ...
        let scores = [5.0, 4.0, 1.0, 2.0, 3.0, 3.0];
        let epoch = Cell::new(0usize);
        let score = |_: &MlpNet| {
            let e = epoch.get();
            epoch.set(e + 1);
            Ok(*scores.get(e).unwrap_or(&3.0))
        };
        // ... and, with a loss that no longer falls, stops 3 epochs later;
        let stalled = run(Some(&score), &cfg, None);
        assert_eq!(stalled.best_epoch, 2);
        assert_eq!(stalled.train.len(), 6);
        assert_eq!(stalled.selection, scores.to_vec());
        // while the loss still falls, training goes on (an early lucky score does not end it).
        epoch.set(0);
        let falling = run(Some(&score), &cfg, Some(2.0));
        assert_eq!(falling.best_epoch, 2);
        assert_eq!(falling.train.len(), 20);
    }
}
