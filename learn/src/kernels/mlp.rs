//! Multilayer perceptron inference: dense layers with an activation between them, run in
//! buffers sized once at construction (no allocation per forward pass).

use super::dense::{Dense, Precision};
use super::integer::QuantScratch;
use super::isa::Isa;
use crate::error::LearnError;
use serde::{Deserialize, Serialize};

/// Activation applied after every hidden layer (never after the output layer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `max(x, 0)`.
    #[default]
    Relu,
    /// Hyperbolic tangent.
    Tanh,
}

impl Activation {
    /// Applies the activation in place.
    #[inline]
    pub fn apply(self, v: &mut [f32]) {
        match self {
            Activation::Relu => {
                for x in v {
                    *x = if *x > 0.0 { *x } else { 0.0 };
                }
            }
            Activation::Tanh => {
                for x in v {
                    *x = x.tanh();
                }
            }
        }
    }
}

/// An MLP ready for inference on up to `max_batch` rows per call.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Dense>,
    activation: Activation,
    max_batch: usize,
    ping: Vec<f32>,
    pong: Vec<f32>,
    /// Quantised activations for integer-kernel layers, sized for `max_batch` rows.
    scratch: QuantScratch,
}

impl Mlp {
    /// Chains `layers` (each layer's outputs must equal the next one's inputs) and allocates
    /// scratch for `max_batch` rows.
    pub fn new(
        layers: Vec<Dense>,
        activation: Activation,
        max_batch: usize,
    ) -> Result<Self, LearnError> {
        if layers.is_empty() {
            return Err(LearnError::Shape {
                what: "MLP layer count".into(),
                expected: 1,
                found: 0,
            });
        }
        for (k, pair) in layers.windows(2).enumerate() {
            if pair[0].outputs() != pair[1].inputs() {
                return Err(LearnError::Shape {
                    what: format!("MLP layer {} inputs", k + 1),
                    expected: pair[0].outputs(),
                    found: pair[1].inputs(),
                });
            }
        }
        let widest = layers.iter().map(Dense::outputs).max().unwrap_or(0);
        let widest_in = layers.iter().map(Dense::inputs).max().unwrap_or(0);
        let max_batch = max_batch.max(1);
        Ok(Self {
            layers,
            activation,
            max_batch,
            ping: vec![0.0; widest * max_batch],
            pong: vec![0.0; widest * max_batch],
            scratch: QuantScratch::new(max_batch, widest_in),
        })
    }

    /// Stores every layer's weights in `precision`.
    pub fn with_precision(mut self, precision: Precision) -> Self {
        self.layers = self
            .layers
            .into_iter()
            .map(|l| l.with_precision(precision))
            .collect();
        self
    }

    /// Runs every layer with instruction set `isa` (or the best this CPU has below it).
    pub fn with_isa(mut self, isa: Isa) -> Self {
        self.layers = self.layers.into_iter().map(|l| l.with_isa(isa)).collect();
        self
    }

    /// Inputs per row.
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs()
    }

    /// Outputs per row.
    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs()
    }

    /// Largest batch one call accepts.
    pub fn max_batch(&self) -> usize {
        self.max_batch
    }

    /// The layers, input first.
    pub fn layers(&self) -> &[Dense] {
        &self.layers
    }

    /// The hidden-layer activation.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// Bytes of weights one forward pass reads.
    pub fn weight_bytes(&self) -> usize {
        self.layers.iter().map(Dense::weight_bytes).sum()
    }

    /// Multiply-adds per row.
    pub fn fma_per_row(&self) -> usize {
        self.layers.iter().map(|l| l.inputs() * l.outputs()).sum()
    }

    /// Runs `batch` rows of `x` (`[batch × inputs]`) and writes `[batch × outputs]` to `y`.
    ///
    /// # Panics
    /// If `batch > max_batch` or a slice is too short (buffer sizing is the caller's job and is
    /// done once, at construction).
    pub fn forward(&mut self, x: &[f32], batch: usize, y: &mut [f32]) {
        assert!(
            batch <= self.max_batch,
            "batch {batch} > {}",
            self.max_batch
        );
        let last = self.layers.len() - 1;
        let scratch = &mut self.scratch;
        if last == 0 {
            self.layers[0].forward_with(x, batch, y, scratch);
            return;
        }
        self.layers[0].forward_with(x, batch, &mut self.ping, scratch);
        self.activation
            .apply(&mut self.ping[..batch * self.layers[0].outputs()]);
        for k in 1..last {
            let layer = &self.layers[k];
            layer.forward_with(&self.ping, batch, &mut self.pong, scratch);
            self.activation
                .apply(&mut self.pong[..batch * layer.outputs()]);
            std::mem::swap(&mut self.ping, &mut self.pong);
        }
        self.layers[last].forward_with(&self.ping, batch, y, scratch);
    }
}
