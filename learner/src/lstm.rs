//! The policy's memory on burn: an LSTM run over whole sequences, the cell of the policy file
//! (`mag_protocol::snapshot::Memory`: gate blocks input, forget, cell, output; `Wx`
//! `[inputs, 4 units]`, `Wh` `[units, 4 units]`, one bias), so that its exported weights act
//! the same in actors.
//!
//! The input part of every step's gates is one matrix product over all the sequences' steps;
//! what is left per step is the recurrent product and the cell's elementwise arithmetic, batched
//! over the sequences, with the once-differentiable sigmoid and tanh of [`crate::activations`].

use burn::module::{Module, Param};
use burn::prelude::*;
use burn::tensor::Distribution;

use crate::activations::{sigmoid_once, tanh_once};
use crate::nets::values;

/// Added to the forget gate's bias at initialisation. ML-Agents adds 1 to each of PyTorch's two
/// LSTM biases, 2 in all; with the single bias here that is this value.
pub const FORGET_BIAS: f32 = 2.0;

/// An LSTM layer with `units` hidden units (a memory of `2 units` floats: h then c).
#[derive(Module, Debug)]
pub struct Lstm {
    /// `Wx`, `[inputs, 4 units]`.
    pub input: Param<Tensor<2>>,
    /// `Wh`, `[units, 4 units]`.
    pub recurrent: Param<Tensor<2>>,
    /// `[4 units]`.
    pub bias: Param<Tensor<1>>,
}

impl Lstm {
    /// An LSTM initialised as ML-Agents' `lstm_layer`: every gate block of `Wx` and `Wh`
    /// Xavier-uniform on its own (bound sqrt(6 / (fan_in + units))), biases zero but the forget
    /// gate's, [`FORGET_BIAS`]. Drawn from burn's RNG (see [`crate::nets::seeded`]).
    pub fn new(inputs: usize, units: usize, device: &Device) -> Self {
        let base = device.clone().inner();
        let blocks = |fan_in: usize| {
            let bound = (6.0 / (fan_in + units) as f64).sqrt();
            let parts: Vec<Tensor<2>> = (0..4)
                .map(|_| Tensor::random([fan_in, units], Distribution::Uniform(-bound, bound), &base))
                .collect();
            // Fresh leaves on the learner's device, as `nets::linear` makes its rescaled weights.
            Param::from_tensor(Tensor::from_inner(Tensor::cat(parts, 1)))
        };
        let mut bias = vec![0.0f32; 4 * units];
        bias[units..2 * units].fill(FORGET_BIAS);
        Self {
            input: blocks(inputs),
            recurrent: blocks(units),
            bias: Param::from_tensor(Tensor::from_inner(Tensor::from_data(
                TensorData::new(bias, [4 * units]),
                &base,
            ))),
        }
    }

    pub fn units(&self) -> usize {
        self.recurrent.dims()[0]
    }

    /// Runs `x` (`[S * T, inputs]`: `S` sequences of `steps` steps, one after the other) from the
    /// memories `memory` (`[S, 2 units]`, h then c). Returns every step's h (`[S * T, units]`, in
    /// the order of `x`) and the memories after the last step.
    pub fn forward(&self, x: Tensor<2>, steps: usize, memory: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let [rows, _] = x.dims();
        let u = self.units();
        let sequences = rows / steps.max(1);
        assert_eq!(sequences * steps, rows, "whole sequences of {steps} steps");
        let gx = (x.matmul(self.input.val()) + self.bias.val().unsqueeze_dim::<2>(0)).reshape([
            sequences,
            steps,
            4 * u,
        ]);
        let wh = self.recurrent.val();
        let mut h = memory.clone().narrow(1, 0, u);
        let mut c = memory.narrow(1, u, u);
        let mut outputs = Vec::with_capacity(steps);
        for t in 0..steps {
            let z = gx.clone().narrow(1, t, 1).reshape([sequences, 4 * u]) + h.matmul(wh.clone());
            let gates = sigmoid_once(z.clone());
            let input = gates.clone().narrow(1, 0, u);
            let forget = gates.clone().narrow(1, u, u);
            let output = gates.narrow(1, 3 * u, u);
            let cell = tanh_once(z.narrow(1, 2 * u, u));
            c = forget * c + input * cell;
            h = output * tanh_once(c.clone());
            outputs.push(h.clone());
        }
        let all = Tensor::stack::<3>(outputs, 1).reshape([rows, u]);
        (all, Tensor::cat(vec![h, c], 1))
    }

    /// `Wx`, `Wh` and the bias, flat and row-major: the policy file's layout.
    pub fn weight_values(&self, out: &mut Vec<f32>) {
        out.extend(values(self.input.val()));
        out.extend(values(self.recurrent.val()));
        out.extend(values(self.bias.val()));
    }
}
