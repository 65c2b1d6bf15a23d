//! The upper LSTMs' training losses written with burn tensors and differentiated by burn's
//! autodiff: how they were trained before [`super::bptt`], kept as the reference its tests
//! compare loss and gradient with and the training benchmark times it against.

use super::bptt::{Batch, RunSpec};
use super::mse;
use super::nets::{cube, LstmNet, MlpNet};
use crate::kernels::Activation;
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor};

/// The run of an upper LSTM over a batch: raw outputs `[B, S, outputs]`, the inputs it saw
/// `[B, S, D]` and its plan `[B, S, n·D]` in the targets' frame.
fn run(m: &LstmNet, spec: &RunSpec, batch: &Batch<'_>, dev: &Device) -> [Tensor<3>; 3] {
    let (b, s, d, n) = (batch.windows, batch.steps, spec.dim, spec.horizon);
    let x = cube(batch.x.to_vec(), b, s, d, dev);
    let (out, seen) = m.rollout(x.clone(), spec.every, spec.pull, spec.residual);
    let mut plan = out.clone().narrow(2, 0, n * d);
    if spec.residual && spec.every > 1 {
        // Residual predictions from the inputs the LSTM saw, re-expressed as changes from
        // the recorded (noisy) inputs, the targets' frame: on a rolled-out step the network
        // must also undo the drift of its own earlier predictions.
        plan = plan + Tensor::cat(vec![seen.clone() - x; n], 2);
    }
    [out, seen, plan]
}

/// The upper LSTM's loss: the plan against the targets (as [`super::bptt::loss`] without a
/// primitive bank).
pub fn upper_loss(m: &LstmNet, spec: &RunSpec, batch: &Batch<'_>, dev: &Device) -> Tensor<1> {
    let (b, s, nd) = (batch.windows, batch.steps, spec.dim * spec.horizon);
    let [_, _, plan] = run(m, spec, batch, dev);
    mse(plan, cube(batch.yf.to_vec(), b, s, nd, dev))
}

/// The learning-based loss: the plan's error plus the error of the softmax-weighted
/// primitives `prims` (hidden layers `act`) at the leader targets.
pub fn learning_loss(
    m: &LstmNet,
    prims: &[MlpNet],
    act: Activation,
    spec: &RunSpec,
    batch: &Batch<'_>,
    dev: &Device,
) -> Tensor<1> {
    let (b, s, d, n, np) = (
        batch.windows,
        batch.steps,
        spec.dim,
        spec.horizon,
        prims.len(),
    );
    let [out, seen, plan_target_frame] = run(m, spec, batch, dev);
    let fhat = out.clone().narrow(2, 0, n * d);
    let w = softmax(out.narrow(2, n * d, np), 2);
    // Residual networks: the plan the primitives see is F(k) plus the predicted changes (the
    // targets are changes too, and the proportions sum to 1).
    let plan = if spec.residual {
        fhat + Tensor::cat(vec![seen.clone(); n], 2)
    } else {
        fhat
    };
    let lower_in = Tensor::cat(vec![seen, plan], 2);
    let mut lhat: Tensor<3> = Tensor::zeros([b, s, d], dev);
    for (k, prim) in prims.iter().enumerate() {
        let o = prim.forward(lower_in.clone(), act);
        lhat = lhat + o * w.clone().narrow(2, k, 1);
    }
    mse(plan_target_frame, cube(batch.yf.to_vec(), b, s, n * d, dev))
        + mse(lhat, cube(batch.yl.to_vec(), b, s, d, dev))
}
