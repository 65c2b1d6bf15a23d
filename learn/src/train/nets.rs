//! The networks in burn, laid out so their weights export 1:1 to the inference kernels.

use crate::error::LearnError;
use crate::kernels::Activation;
use crate::model::{NetworkEntry, NetworkShape, TensorStore};
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::{relu, sigmoid, tanh};
use burn::tensor::{Device, Tensor, TensorData};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Seeded weight initialisation, independent of the backend's global random state (so two
/// trainings with the same seed give the same weights even when run concurrently).
pub struct Init {
    rng: Xoshiro256PlusPlus,
}

impl Init {
    /// Same seed ⇒ same initial weights.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
        }
    }

    fn uniform(&mut self, n: usize, bound: f32) -> Vec<f32> {
        (0..n)
            .map(|_| {
                let u = (self.rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32;
                (2.0 * u - 1.0) * bound
            })
            .collect()
    }

    /// A `Linear` (row layout, `[inputs, outputs]`) with weights and bias uniform in
    /// `±bound` (burn's and PyTorch's default is `1/√inputs`).
    pub fn linear(
        &mut self,
        inputs: usize,
        outputs: usize,
        bound: f32,
        bias: bool,
        device: &Device,
    ) -> Linear {
        let w = self.uniform(inputs * outputs, bound);
        let weight = Param::from_data(TensorData::new(w, [inputs, outputs]), device);
        let bias = bias.then(|| {
            let b = self.uniform(outputs, bound);
            Param::from_data(TensorData::new(b, [outputs]), device)
        });
        Linear { weight, bias }
    }
}

/// An MLP: dense layers with `activation` between them (none after the last).
#[derive(Module, Debug)]
pub struct MlpNet {
    /// Dense layers, input first.
    pub layers: Vec<Linear>,
}

impl MlpNet {
    /// `sizes[0] → sizes[1] → … → sizes[last]` on `device`.
    pub fn new(sizes: &[usize], init: &mut Init, device: &Device) -> Self {
        let layers = sizes
            .windows(2)
            .map(|w| init.linear(w[0], w[1], 1.0 / (w[0] as f32).sqrt(), true, device))
            .collect();
        Self { layers }
    }

    /// Forward pass over the last dimension.
    pub fn forward<const D: usize>(&self, mut x: Tensor<D>, act: Activation) -> Tensor<D> {
        let last = self.layers.len().saturating_sub(1);
        for (k, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if k < last {
                x = match act {
                    Activation::Relu => relu(x),
                    Activation::Tanh => tanh(x),
                };
            }
        }
        x
    }

    /// Layer widths from input to output.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s = Vec::new();
        for (k, l) in self.layers.iter().enumerate() {
            let [i, o] = l.weight.dims();
            if k == 0 {
                s.push(i);
            }
            s.push(o);
        }
        s
    }

    /// Writes `{name}.{k}.weight` / `.bias` into `store` and returns the manifest entry.
    pub fn export(&self, name: &str, store: &mut TensorStore) -> Result<NetworkEntry, LearnError> {
        for (k, l) in self.layers.iter().enumerate() {
            let [i, o] = l.weight.dims();
            store.insert(
                format!("{name}.{k}.weight"),
                vec![i, o],
                to_vec(l.weight.val())?,
            )?;
            let b = match &l.bias {
                Some(b) => to_vec(b.val())?,
                None => vec![0.0; o],
            };
            store.insert(format!("{name}.{k}.bias"), vec![o], b)?;
        }
        Ok(NetworkEntry {
            name: name.to_string(),
            shape: NetworkShape::Mlp {
                sizes: self.sizes(),
            },
        })
    }
}

/// One LSTM layer with fused gates (`input: in → 4H` with bias, `recurrent: H → 4H` without),
/// gate order input, forget, cell, output — the kernel's layout.
#[derive(Module, Debug)]
pub struct LstmLayerNet {
    /// `x·W_ih + b`.
    pub input: Linear,
    /// `h·W_hh`.
    pub recurrent: Linear,
}

/// Stacked LSTM layers and a dense head on the top layer.
#[derive(Module, Debug)]
pub struct LstmNet {
    /// Layers, bottom first.
    pub layers: Vec<LstmLayerNet>,
    /// Dense head on the top hidden state.
    pub head: Linear,
}

impl LstmNet {
    /// `layers` layers of `hidden` units on `inputs`, head with `outputs`; gate weights
    /// uniform in `±1/√H` (PyTorch's LSTM default).
    pub fn new(
        inputs: usize,
        hidden: usize,
        layers: usize,
        outputs: usize,
        init: &mut Init,
        device: &Device,
    ) -> Self {
        let bound = 1.0 / (hidden as f32).sqrt();
        let layers = (0..layers.max(1))
            .map(|k| {
                let n_in = if k == 0 { inputs } else { hidden };
                LstmLayerNet {
                    input: init.linear(n_in, 4 * hidden, bound, true, device),
                    recurrent: init.linear(hidden, 4 * hidden, bound, false, device),
                }
            })
            .collect();
        Self {
            layers,
            head: init.linear(hidden, outputs, bound, true, device),
        }
    }

    fn hidden(&self) -> usize {
        self.layers[0].recurrent.weight.dims()[0]
    }

    /// Runs whole windows from zero state: `x [B, S, inputs]` → `[B, S, outputs]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, s, _] = x.dims();
        let h_n = self.hidden();
        let device = x.device();
        let mut seq = x;
        for layer in &self.layers {
            // The input part of every gate for all steps at once; only `h·W_hh` is sequential.
            let zx = layer.input.forward(seq);
            let mut h: Tensor<2> = Tensor::zeros([b, h_n], &device);
            let mut c: Tensor<2> = Tensor::zeros([b, h_n], &device);
            let mut outs = Vec::with_capacity(s);
            for t in 0..s {
                let z = zx.clone().narrow(1, t, 1).reshape([b, 4 * h_n])
                    + layer.recurrent.forward(h.clone());
                let mut gates = z.chunk(4, 1).into_iter();
                let (Some(i), Some(f), Some(g), Some(o)) =
                    (gates.next(), gates.next(), gates.next(), gates.next())
                else {
                    unreachable!("4H splits into four gates");
                };
                c = sigmoid(f) * c + sigmoid(i) * tanh(g);
                h = sigmoid(o) * tanh(c.clone());
                outs.push(h.clone().reshape([b, 1, h_n]));
            }
            seq = Tensor::cat(outs, 1);
        }
        self.head.forward(seq)
    }

    /// Runs whole windows from zero state on the network's own predictions, as it runs in
    /// closed loop: `x [B, S, D]` (D = the state width) is read every `every` steps (and at
    /// step 0); between those the input is the previous input plus the first predicted state
    /// change (`residual`) or the first predicted state, moved the fraction `pull` of the way
    /// to the recorded state. Returns the outputs `[B, S, outputs]`
    /// and the inputs the network saw `[B, S, D]`. `every ≤ 1` is [`LstmNet::forward`].
    pub fn rollout(
        &self,
        x: Tensor<3>,
        every: usize,
        pull: f32,
        residual: bool,
    ) -> (Tensor<3>, Tensor<3>) {
        if every <= 1 {
            return (self.forward(x.clone()), x);
        }
        let [b, s, d] = x.dims();
        let h_n = self.hidden();
        let device = x.device();
        let mut h: Vec<Tensor<2>> = vec![Tensor::zeros([b, h_n], &device); self.layers.len()];
        let mut c = h.clone();
        let mut outs: Vec<Tensor<3>> = Vec::with_capacity(s);
        let mut ins: Vec<Tensor<3>> = Vec::with_capacity(s);
        let mut input: Tensor<2> = Tensor::zeros([b, d], &device);
        for t in 0..s {
            input = match outs.last() {
                Some(out) if t % every != 0 => {
                    let step: Tensor<2> = out.clone().narrow(2, 0, d).reshape([b, d]);
                    let own = if residual { input + step } else { step };
                    if pull > 0.0 {
                        let recorded: Tensor<2> = x.clone().narrow(1, t, 1).reshape([b, d]);
                        own * (1.0 - pull) + recorded * pull
                    } else {
                        own
                    }
                }
                _ => x.clone().narrow(1, t, 1).reshape([b, d]),
            };
            let mut v = input.clone();
            for (k, layer) in self.layers.iter().enumerate() {
                let z = layer.input.forward(v) + layer.recurrent.forward(h[k].clone());
                let mut gates = z.chunk(4, 1).into_iter();
                let (Some(i), Some(f), Some(g), Some(o)) =
                    (gates.next(), gates.next(), gates.next(), gates.next())
                else {
                    unreachable!("4H splits into four gates");
                };
                c[k] = sigmoid(f) * c[k].clone() + sigmoid(i) * tanh(g);
                h[k] = sigmoid(o) * tanh(c[k].clone());
                v = h[k].clone();
            }
            let out = self.head.forward(v);
            let n_out = out.dims()[1];
            outs.push(out.reshape([b, 1, n_out]));
            ins.push(input.clone().reshape([b, 1, d]));
        }
        (Tensor::cat(outs, 1), Tensor::cat(ins, 1))
    }

    /// Writes the layers and head into `store` and returns the manifest entry.
    pub fn export(&self, name: &str, store: &mut TensorStore) -> Result<NetworkEntry, LearnError> {
        let h = self.hidden();
        let inputs = self.layers[0].input.weight.dims()[0];
        for (k, l) in self.layers.iter().enumerate() {
            let n_in = l.input.weight.dims()[0];
            let p = format!("{name}.lstm.{k}");
            store.insert(
                format!("{p}.w_ih"),
                vec![n_in, 4 * h],
                to_vec(l.input.weight.val())?,
            )?;
            store.insert(
                format!("{p}.w_hh"),
                vec![h, 4 * h],
                to_vec(l.recurrent.weight.val())?,
            )?;
            let b = match &l.input.bias {
                Some(b) => to_vec(b.val())?,
                None => vec![0.0; 4 * h],
            };
            store.insert(format!("{p}.bias"), vec![4 * h], b)?;
        }
        let [_, outputs] = self.head.weight.dims();
        store.insert(
            format!("{name}.head.weight"),
            vec![h, outputs],
            to_vec(self.head.weight.val())?,
        )?;
        let hb = match &self.head.bias {
            Some(b) => to_vec(b.val())?,
            None => vec![0.0; outputs],
        };
        store.insert(format!("{name}.head.bias"), vec![outputs], hb)?;
        Ok(NetworkEntry {
            name: name.to_string(),
            shape: NetworkShape::Lstm {
                inputs,
                hidden: h,
                layers: self.layers.len(),
                outputs,
            },
        })
    }
}

/// The tensor's values as a flat `Vec<f32>`.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, LearnError> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| LearnError::Training(format!("reading a tensor back: {e:?}")))
}

/// A `[rows, cols]` tensor from row-major data.
pub fn matrix(data: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data, [rows, cols]), device)
}

/// A `[a, b, c]` tensor from row-major data.
pub fn cube(data: Vec<f32>, a: usize, b: usize, c: usize, device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(data, [a, b, c]), device)
}
