//! SAC's twin Q networks as one batched network: each layer holds both networks' weights as one
//! `[2, inputs, outputs]` tensor, so a layer is one batched matrix product, one bias add and one
//! activation for both instead of two of each (half the graph nodes on every pass).

use burn::module::{Module, Param};
use burn::prelude::*;
use mag_protocol::snapshot::Activation;

use crate::config::NetConfig;
use crate::nets::{self, Mlp};

/// One layer of both networks: weights `[2, inputs, outputs]`, biases `[2, 1, outputs]`.
#[derive(Module, Debug)]
pub struct TwinLayer {
    pub weight: Param<Tensor<3>>,
    pub bias: Param<Tensor<3>>,
}

/// The hidden layers and the one-output layer of Q1 (index 0) and Q2 (index 1).
#[derive(Module, Debug)]
pub struct TwinQ {
    pub layers: Vec<TwinLayer>,
}

impl TwinQ {
    /// Two networks `inputs -> hidden.. -> 1`, each initialised as [`Mlp`] and an output layer
    /// would be on its own (Q1's layers drawn first), then stacked.
    pub fn new(inputs: usize, cfg: &NetConfig, device: &Device) -> Self {
        let one = || {
            let body = Mlp::new(inputs, cfg, device);
            let out = nets::linear(body.out_dim(), 1, cfg.init, 1.0, device);
            let mut layers = body.layers;
            layers.push(out);
            layers.into_iter().map(nets::materialized).collect::<Vec<_>>()
        };
        let (q1, q2) = (one(), one());
        let stack = |a: Tensor<2>, b: Tensor<2>| {
            // A fresh leaf, so that the stacked parameter gets a gradient of its own.
            Param::from_tensor(Tensor::from_inner(Tensor::stack::<3>(vec![a.inner(), b.inner()], 0)))
        };
        let bias = |l: &burn::nn::Linear| {
            let out = l.weight.val().dims()[1];
            l.bias.as_ref().map_or_else(|| Tensor::zeros([1, out], device), |b| b.val().reshape([1, out]))
        };
        let layers = q1
            .iter()
            .zip(&q2)
            .map(|(a, b)| TwinLayer {
                weight: stack(a.weight.val(), b.weight.val()),
                bias: stack(bias(a), bias(b)),
            })
            .collect();
        Self { layers }
    }

    /// Both networks' values `[2, B, 1]` of the rows of `x` `[B, inputs]`.
    pub fn forward(&self, x: Tensor<2>, act: Activation) -> Tensor<3> {
        let [rows, inputs] = x.dims();
        let mut h = x.unsqueeze_dim::<3>(0).expand([2, rows, inputs]);
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            h = h.matmul(l.weight.val()) + l.bias.val();
            if i < last {
                let width = h.dims()[2];
                h = nets::activate(h.reshape([2 * rows, width]), act).reshape([2, rows, width]);
            }
        }
        h
    }

    /// Q1's values `[B, 1]` of a [`TwinQ::forward`] output.
    pub fn first(q: Tensor<3>) -> Tensor<2> {
        let rows = q.dims()[1];
        q.narrow(0, 0, 1).reshape([rows, 1])
    }

    /// The smaller of the two values `[B, 1]` of a [`TwinQ::forward`] output.
    pub fn min(q: Tensor<3>) -> Tensor<2> {
        let rows = q.dims()[1];
        Self::first(q.clone()).min_pair(q.narrow(0, 1, 1).reshape([rows, 1]))
    }

    /// Moves every parameter a fraction `tau` of the way to `online`'s (Polyak averaging).
    pub fn polyak(&mut self, online: &Self, tau: f32) {
        for (t, o) in self.layers.iter_mut().zip(&online.layers) {
            let (w, b) = (o.weight.val().inner(), o.bias.val().inner());
            t.weight = t.weight.clone().map(|t| t.mul_scalar(1.0 - tau) + w.mul_scalar(tau));
            t.bias = t.bias.clone().map(|t| t.mul_scalar(1.0 - tau) + b.mul_scalar(tau));
        }
    }

    /// Network `net`'s (0 or 1) layers as `(weights [inputs][outputs] row-major, bias)`.
    pub fn layer_values(&self, net: usize) -> Vec<(Vec<f32>, Vec<f32>)> {
        let part = |t: Tensor<3>| {
            let [_, r, c] = t.dims();
            crate::tensors::values(t.narrow(0, net, 1).reshape([r * c]))
        };
        self.layers.iter().map(|l| (part(l.weight.val()), part(l.bias.val()))).collect()
    }
}
