//! One network's training loop: Adam, seeded shuffles, validation each epoch, early stopping
//! on the validation loss or on a caller's selection score (the best model is kept), a
//! progress bar with the losses.

use super::config::TrainConfig;
use crate::error::LearnError;
use crate::prepare::SampleAt;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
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

/// Trains `model` with `loss(model, batch, device, noise)`; `noise` is `Some` in training
/// mode. Returns the model with the best validation loss, or with the best `select` score
/// when there is one and validation data.
#[allow(clippy::too_many_arguments)]
pub fn fit<M, F>(
    mut model: M,
    name: &str,
    cfg: &TrainConfig,
    seed: u64,
    train: &[SampleAt],
    validation: &[SampleAt],
    device: &Device,
    bar: &ProgressBar,
    select: Option<Selection<'_, M>>,
    loss: F,
) -> Result<(M, Curve), LearnError>
where
    M: Module,
    F: Fn(&M, &[SampleAt], &Device, Option<&mut NoiseRng>) -> Tensor<1>,
{
    if train.is_empty() {
        return Err(LearnError::Data(format!("{name}: no training samples")));
    }
    let mut rng = NoiseRng::seed_from_u64(seed);
    let mut optim = AdamConfig::new().init();
    let bs = cfg.batch_size.max(1);
    let mut order: Vec<SampleAt> = train.to_vec();
    let mut val: Vec<SampleAt> = validation.to_vec();
    shuffle(&mut val, &mut rng);
    val.truncate(cfg.validation_batches.max(1) * bs);
    let plain = device.clone().inner();
    let mut curve = Curve {
        name: name.to_string(),
        train: Vec::new(),
        validation: Vec::new(),
        selection: Vec::new(),
        best_epoch: 0,
    };
    let mut best = (f64::INFINITY, model.clone());
    let mut cursor = order.len();
    let mut since_best = 0;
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
            let l = loss(&model, batch, device, Some(&mut rng));
            let value = scalar(l.clone())?;
            if !value.is_finite() {
                return Err(LearnError::Training(format!(
                    "{name}: loss became {value} at epoch {epoch}; lower learning_rate"
                )));
            }
            sum += value;
            let grads = GradientsParams::from_grads(l.backward(), &model);
            model = optim.step(cfg.learning_rate, model, grads);
            bar.inc(1);
        }
        let train_loss = sum / batches_per_epoch as f64;
        let (val_loss, selected) = if val.is_empty() {
            (f64::NAN, None)
        } else {
            let m = model.valid();
            let mut total = 0.0;
            let mut count = 0;
            for chunk in val.chunks(bs) {
                total += scalar(loss(&m, chunk, &plain, None))? * chunk.len() as f64;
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
        if score < best.0 {
            best = (score, model.clone());
            curve.best_epoch = epoch;
            since_best = 0;
        } else {
            since_best += 1;
            if since_best >= cfg.patience.max(1) {
                break;
            }
        }
    }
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

    /// A 1→1 MLP fitted to y = 2 (loss falls every epoch) with `select` in place of the loss.
    fn run(select: Option<Selection<'_, MlpNet>>, cfg: &TrainConfig) -> Curve {
        let device = Device::flex().autodiff();
        let model = MlpNet::new(&[1, 1], &mut Init::new(3), &device);
        let samples: Vec<SampleAt> = (0..8).map(|k| (0, k)).collect();
        let loss = |m: &MlpNet, at: &[SampleAt], dev: &Device, _: Option<&mut NoiseRng>| {
            let x = matrix(vec![1.0; at.len()], at.len(), 1, dev);
            let y = matrix(vec![2.0; at.len()], at.len(), 1, dev);
            (m.forward(x, Activation::Relu) - y).powi_scalar(2).mean()
        };
        let bar = ProgressBar::hidden();
        let (_, curve) = fit(
            model, "net", cfg, 1, &samples, &samples, &device, &bar, select, loss,
        )
        .expect("trains");
        curve
    }

    #[test]
    fn a_selection_score_chooses_the_kept_epoch_and_stops_training() {
        let cfg = TrainConfig {
            batch_size: 4,
            batches_per_epoch: 2,
            max_epochs: 20,
            patience: 3,
            validation_batches: 1,
            ..TrainConfig::quick()
        };
        // The loss alone keeps the last epoch (it falls every epoch) and runs them all.
        let by_loss = run(None, &cfg);
        assert_eq!(by_loss.train.len(), 20);
        assert!(by_loss.selection.is_empty());
        // A score best at the third epoch and worse after keeps that one and stops 3 later.
        let epoch = Cell::new(0usize);
        let score = |_: &MlpNet| {
            let e = epoch.get();
            epoch.set(e + 1);
            Ok([5.0, 4.0, 1.0, 2.0, 3.0, 3.0, 0.5][e.min(6)])
        };
        let chosen = run(Some(&score), &cfg);
        assert_eq!(chosen.best_epoch, 2);
        assert_eq!(chosen.train.len(), 6);
        assert_eq!(chosen.selection, vec![5.0, 4.0, 1.0, 2.0, 3.0, 3.0]);
    }
}
