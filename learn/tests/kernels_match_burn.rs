//! The inference kernels compute the same forward pass as burn, within 1e-5 relative
//! (max |kernel − burn| / max |burn|) on random weights and inputs.
#![cfg(feature = "train")]

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use learn::kernels::Activation;
use learn::model::{build_lstm, build_mlp, NetworkShape, TensorStore};
use learn::train::nets::{to_vec, Init, LstmNet, MlpNet};

fn relative_error(kernel: &[f32], reference: &[f32]) -> f64 {
    let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64));
    let worst = kernel
        .iter()
        .zip(reference)
        .fold(0.0f64, |m, (a, b)| m.max((*a as f64 - *b as f64).abs()));
    worst / scale.max(1e-12)
}

#[test]
fn mlp_kernel_matches_burn() {
    let device = Device::flex();
    device.seed(7);
    for (sizes, act, batch) in [
        (vec![9, 32, 32, 6], Activation::Relu, 13usize),
        (
            vec![21 * 2, 200, 200, 200, 200, 200, 200, 200, 21],
            Activation::Relu,
            1,
        ),
        (vec![42, 80, 80, 80, 21], Activation::Tanh, 37),
    ] {
        let net = MlpNet::new(&sizes, &mut Init::new(1), &device).valid();
        let mut store = TensorStore::new();
        let entry = net.export("m", &mut store).expect("export");
        let NetworkShape::Mlp { sizes: s } = entry.shape else {
            panic!("an MLP entry");
        };
        let mut kernel = build_mlp(&store, "m", &s, act, batch).expect("build");
        let x: Tensor<2> =
            Tensor::random([batch, sizes[0]], Distribution::Uniform(-2.0, 2.0), &device);
        let xs = to_vec(x.clone()).expect("read");
        let want = to_vec(net.forward(x, act)).expect("read");
        let mut got = vec![0.0f32; want.len()];
        kernel.forward(&xs, batch, &mut got);
        let err = relative_error(&got, &want);
        println!("MLP {sizes:?} {act:?} batch {batch}: relative error {err:.2e} (bound 1e-5)");
        assert!(err < 1e-5);
    }
}

#[test]
fn lstm_kernel_matches_burn_over_a_sequence() {
    let device = Device::flex();
    device.seed(8);
    for (inputs, hidden, layers, outputs, steps) in [
        (6usize, 12usize, 3usize, 6usize, 25usize),
        (21, 80, 10, 21, 12),
    ] {
        let net = LstmNet::new(inputs, hidden, layers, outputs, &mut Init::new(2), &device).valid();
        let mut store = TensorStore::new();
        let entry = net.export("u", &mut store).expect("export");
        let mut kernel = build_lstm(&store, "u", &entry.shape).expect("build");
        let x: Tensor<3> = Tensor::random(
            [1, steps, inputs],
            Distribution::Uniform(-2.0, 2.0),
            &device,
        );
        let xs = to_vec(x.clone()).expect("read");
        let want = to_vec(net.forward(x)).expect("read");
        let mut got = Vec::with_capacity(want.len());
        for t in 0..steps {
            got.extend_from_slice(kernel.step(&xs[t * inputs..(t + 1) * inputs]));
        }
        let err = relative_error(&got, &want);
        println!(
            "LSTM {layers}x{hidden} ({inputs}→{outputs}), {steps} steps: relative error {err:.2e} \
             (bound 1e-5)"
        );
        assert!(err < 1e-5);
    }
}

/// Trained on its own predictions (`LstmNet::rollout`), run the same way
/// (`LstmStack::rollout`): the kernel feeds itself the same inputs and gives the same outputs,
/// and reads the caller's input only at the anchors.
#[test]
fn lstm_rollout_kernel_matches_burn() {
    let device = Device::flex();
    device.seed(9);
    let (inputs, hidden, layers, outputs, steps) = (6usize, 12usize, 2usize, 12usize, 23usize);
    for (every, pull, residual) in [(4usize, 0.0f32, true), (5, 0.0, false), (6, 0.2, true)] {
        let net = LstmNet::new(inputs, hidden, layers, outputs, &mut Init::new(3), &device).valid();
        let mut store = TensorStore::new();
        let entry = net.export("u", &mut store).expect("export");
        let mut kernel = build_lstm(&store, "u", &entry.shape)
            .expect("build")
            .rollout(every, pull, residual)
            .expect("outputs cover the inputs");
        let x: Tensor<3> = Tensor::random(
            [1, steps, inputs],
            Distribution::Uniform(-2.0, 2.0),
            &device,
        );
        let xs = to_vec(x.clone()).expect("read");
        let (out, seen) = net.rollout(x, every, pull, residual);
        let (want, want_seen) = (to_vec(out).expect("read"), to_vec(seen).expect("read"));
        let (mut got, mut got_seen) = (Vec::new(), Vec::new());
        for t in 0..steps {
            // Between anchors the caller's input must not matter.
            let caller = if t % every == 0 || pull > 0.0 {
                xs[t * inputs..(t + 1) * inputs].to_vec()
            } else {
                vec![99.0; inputs]
            };
            got.extend_from_slice(kernel.step(&caller));
            got_seen.extend_from_slice(kernel.input());
        }
        let (err, err_in) = (
            relative_error(&got, &want),
            relative_error(&got_seen, &want_seen),
        );
        println!(
            "rollout every {every}, residual {residual}: outputs {err:.2e}, inputs {err_in:.2e}"
        );
        assert!(err < 1e-5 && err_in < 1e-5);
        assert_ne!(
            &want_seen[inputs..2 * inputs],
            &xs[inputs..2 * inputs],
            "step 1 runs on a fed-back prediction"
        );
        kernel.reset();
        kernel.step(&xs[..inputs]);
        assert_eq!(kernel.input(), &xs[..inputs], "reset re-anchors");
    }
}
