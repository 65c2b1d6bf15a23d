//! Exponential moving average of a network's weights over its training batches (Polyak
//! averaging): what [`super::fit::fit`] scores, keeps and returns when
//! [`super::TrainConfig::weight_average_batches`] is set.
//!
//! At the quick preset's learning rate one epoch of an upper LSTM (a dozen batches) moves its
//! weights far enough that the plan it runs on its own predictions ends anywhere from on the
//! object to centimetres off: the selection score swings 0.1–1 from one epoch to the next. The
//! average over the last few dozen batches sits in the middle of that wandering.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::Tensor;

/// The running average of every float parameter of a module, flattened, in visiting order.
pub struct WeightAverage {
    /// Batches the average spans (its time constant); 0: no averaging.
    batches: usize,
    /// Updates so far.
    updates: usize,
    /// One flattened, detached tensor per float parameter.
    values: Vec<Tensor<1>>,
}

impl WeightAverage {
    /// An empty average over about `batches` batches (0: [`Self::apply`] returns the model
    /// unchanged).
    pub fn new(batches: usize) -> Self {
        Self {
            batches,
            updates: 0,
            values: Vec::new(),
        }
    }

    /// Folds in the weights of `model` after a batch. The weight of the new value is
    /// `max(1/(t+1), 1/batches)` at the t-th update (t from 0): a plain mean while fewer than
    /// `batches` updates were made, so the start-up weights fade as fast as possible.
    pub fn update<M: Module>(&mut self, model: &M) {
        if self.batches == 0 {
            return;
        }
        let mut read = Read(Vec::new());
        model.visit(&mut read);
        let fresh = fresh_weight(self.updates, self.batches);
        if self.values.len() != read.0.len() {
            self.values = read.0;
        } else {
            for (avg, new) in self.values.iter_mut().zip(read.0) {
                *avg = (avg.clone().mul_scalar(1.0 - fresh) + new.mul_scalar(fresh)).detach();
            }
        }
        self.updates += 1;
    }

    /// `model` with its float parameters replaced by the average (unchanged when averaging
    /// is off or nothing was folded in yet).
    pub fn apply<M: Module>(&self, model: M) -> M {
        if self.batches == 0 || self.values.is_empty() {
            return model;
        }
        model.map(&mut Write {
            values: &self.values,
            next: 0,
        })
    }
}

/// The weight of the newest value at the `updates`-th update (from 0) of an average over about
/// `batches` batches: `max(1/(updates+1), 1/batches)`, a plain mean while fewer than `batches`
/// updates were made, so the start-up weights fade as fast as possible.
pub fn fresh_weight(updates: usize, batches: usize) -> f32 {
    1.0 / (updates + 1).min(batches.max(1)) as f32
}

/// Collects every float parameter, flattened and detached.
struct Read(Vec<Tensor<1>>);

impl ModuleVisitor for Read {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val().detach();
        let n = t.shape().num_elements();
        self.0.push(t.reshape([n]));
    }
}

/// Puts the averaged values back in visiting order, keeping each parameter's shape.
struct Write<'a> {
    values: &'a [Tensor<1>],
    next: usize,
}

impl ModuleMapper for Write<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(avg) = self.values.get(self.next) else {
            return param;
        };
        self.next += 1;
        // `Param::map` restores the parameter's gradient requirement on the new leaf.
        param.map(|t| avg.clone().reshape(t.dims()).detach())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::nets::{to_vec, Init, MlpNet};
    use burn::tensor::Device;

    fn weights(m: &MlpNet) -> Vec<f32> {
        let mut read = Read(Vec::new());
        m.visit(&mut read);
        read.0
            .into_iter()
            .flat_map(|t| to_vec(t).expect("reads"))
            .collect()
    }

    #[test]
    fn the_average_is_a_mean_then_an_exponential_average_of_the_updates() {
        let device = Device::flex().autodiff();
        let nets: Vec<MlpNet> = (0..4)
            .map(|s| MlpNet::new(&[2, 3, 1], &mut Init::new(s), &device))
            .collect();
        let w: Vec<Vec<f32>> = nets.iter().map(weights).collect();
        let mut avg = WeightAverage::new(2);
        for n in &nets {
            avg.update(n);
        }
        // Updates 1 and 2 average plainly; 3 and 4 weigh the new value 1/2.
        let expect: Vec<f32> = (0..w[0].len())
            .map(|i| {
                let mean = (w[0][i] + w[1][i]) / 2.0;
                let third = (mean + w[2][i]) / 2.0;
                (third + w[3][i]) / 2.0
            })
            .collect();
        let got = weights(&avg.apply(nets[0].clone()));
        assert_eq!(got.len(), expect.len());
        for (g, e) in got.iter().zip(&expect) {
            assert!((g - e).abs() < 1e-6, "{g} vs {e}");
        }
        // Off: the model comes back as it was.
        let mut off = WeightAverage::new(0);
        off.update(&nets[1]);
        assert_eq!(weights(&off.apply(nets[2].clone())), w[2]);
    }
}
