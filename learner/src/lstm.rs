//! The policy's memory on burn: an LSTM run over whole sequences, the cell of the policy file
//! (`mag_protocol::snapshot::Memory`: gate blocks input, forget, cell, output; `Wx`
//! `[inputs, 4 units]`, `Wh` `[units, 4 units]`, one bias), so that its exported weights act
//! the same in actors.
//!
//! The input part of the gates, `x Wx + b`, is one burn product over all the steps. The
//! recurrence is hand-written: as burn ops it is some 25 small tensor operations per step
//! forward and as many backward, and at the paper's minibatch of one 64-step sequence their
//! overhead, not the arithmetic, was the update's cost (14 times the feed-forward update,
//! `mag bench learner`). Here one pass runs the steps over plain slices and keeps what the
//! backward pass needs; the step outputs enter the autodiff graph as a fresh leaf, and
//! [`Unrolled::backward`] turns the loss's gradient on them into `Wh`'s gradient and, through a
//! second burn backward pass of `sum(gx * dL/dgx)`, the gradients of `Wx`, the bias and every
//! layer before. The arithmetic is written without fused multiply-adds and with a fixed order of
//! every sum, so results are the same bits with and without AVX2 (as [`crate::activations`]).

use burn::module::{Module, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::{Distribution, Gradients};

use crate::activations::{sigmoid, tanh};
use crate::tensors::{matrix, values};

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

    /// The input part of every step's gates, `x Wx + b` (`[rows, 4 units]`).
    fn input_gates(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.input.val()) + self.bias.val().unsqueeze_dim::<2>(0)
    }

    /// Runs `x` (`[S * T, inputs]`: `S` sequences of `steps` steps, one after the other) from
    /// the memories `memory` (`S * 2 units` floats, h then c each) without gradients. Returns
    /// every step's h (`S * T * units` floats, in the order of `x`) and the memories after the
    /// last step.
    pub fn run(&self, x: Tensor<2>, steps: usize, memory: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let gx = values(self.input_gates(x));
        let cells = Cells::forward(&gx, &values(self.recurrent.val()), memory, steps, self.units());
        let last = cells.last_memory();
        (cells.h, last)
    }

    /// [`Lstm::run`] inside an autodiff graph: `x` is tracked, and the returned steps' outputs
    /// are a leaf whose gradient [`Unrolled::backward`] carries on backwards.
    pub fn unroll(&self, x: Tensor<2>, steps: usize, memory: &[f32]) -> Unrolled {
        let device = x.device();
        let gx = self.input_gates(x);
        let wh = values(self.recurrent.val());
        let cells = Cells::forward(&values(gx.clone()), &wh, memory, steps, self.units());
        let rows = cells.h.len() / self.units();
        let h = matrix(cells.h.clone(), rows, self.units(), &device).require_grad();
        Unrolled { h, gx, wh, cells, recurrent: self.recurrent.id }
    }

    /// `Wx`, `Wh` and the bias, flat and row-major: the policy file's layout.
    pub fn weight_values(&self, out: &mut Vec<f32>) {
        out.extend(values(self.input.val()));
        out.extend(values(self.recurrent.val()));
        out.extend(values(self.bias.val()));
    }
}

/// Sequences run by [`Lstm::unroll`], waiting for the loss's gradient.
pub struct Unrolled {
    /// Every step's h, `[S * T, units]`: a leaf of the graph, for the layers after the LSTM.
    pub h: Tensor<2>,
    /// `x Wx + b`, still in the graph of the layers before.
    gx: Tensor<2>,
    wh: Vec<f32>,
    cells: Cells,
    recurrent: burn::module::ParamId,
}

impl Unrolled {
    /// The gradients of everything before the LSTM's outputs, from `grads`, the backward pass of
    /// a loss on [`Unrolled::h`]: `Wh`'s, computed here through the sequences, and those of
    /// `Wx`, the bias and the layers before, by burn from `dL/dgx`. Keyed by the parameters of
    /// `model`, which holds the LSTM.
    pub fn backward<M: Module>(self, grads: &Gradients, model: &M) -> GradientsParams {
        let [rows, units] = self.h.dims();
        let dh = self.h.grad(grads).map_or_else(|| vec![0.0; rows * units], values);
        let (dgx, dwh) = self.cells.backward(&dh, &self.wh);
        let device = self.gx.device();
        let surrogate = (self.gx * matrix(dgx, rows, 4 * units, &device)).sum();
        let mut out = GradientsParams::from_grads(surrogate.backward(), model);
        out.register::<2>(self.recurrent, matrix(dwh, units, 4 * units, &device.inner()));
        out
    }
}

/// The forward pass of whole sequences over plain slices, with what its backward pass reads.
struct Cells {
    steps: usize,
    units: usize,
    /// The memories the sequences start from, `[S, 2 units]`.
    start: Vec<f32>,
    /// Per step (row `s * T + t`): the activated gates i, f, g, o `[4 units]`, the cell state c,
    /// tanh(c), and h.
    gates: Vec<f32>,
    c: Vec<f32>,
    tanh_c: Vec<f32>,
    h: Vec<f32>,
}

impl Cells {
    fn forward(gx: &[f32], wh: &[f32], start: &[f32], steps: usize, units: usize) -> Self {
        let rows = gx.len() / (4 * units);
        assert_eq!(rows % steps.max(1), 0, "whole sequences of {steps} steps");
        assert_eq!(start.len(), rows / steps * 2 * units, "one starting memory per sequence");
        let mut cells = Cells {
            steps,
            units,
            start: start.to_vec(),
            gates: gx.to_vec(),
            c: vec![0.0; rows * units],
            tanh_c: vec![0.0; rows * units],
            h: vec![0.0; rows * units],
        };
        kernels::forward(&mut cells, wh);
        cells
    }

    /// Every sequence's memory after its last step, `[S, 2 units]`.
    fn last_memory(&self) -> Vec<f32> {
        let (u, t) = (self.units, self.steps);
        let sequences = self.h.len() / (t * u);
        let mut out = Vec::with_capacity(sequences * 2 * u);
        for s in 0..sequences {
            let last = (s * t + t - 1) * u;
            out.extend_from_slice(&self.h[last..last + u]);
            out.extend_from_slice(&self.c[last..last + u]);
        }
        out
    }

    /// From dL/dh of every step: dL/dgx `[S * T, 4 units]` and dL/dWh `[units, 4 units]`.
    fn backward(&self, dh: &[f32], wh: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let mut dgx = vec![0.0; self.gates.len()];
        let mut dwh = vec![0.0; wh.len()];
        kernels::backward(self, dh, wh, &mut dgx, &mut dwh);
        (dgx, dwh)
    }
}

/// The recurrence, compiled a second time for AVX2 and chosen at run time; no FMA, so both
/// compute the same bits.
mod kernels {
    use super::{Cells, sigmoid, tanh};

    /// y += a x.
    #[inline(always)]
    fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
        for (y, x) in y.iter_mut().zip(x) {
            *y += a * x;
        }
    }

    /// x . y with eight partial sums in a fixed order, so that it vectorises and gives the
    /// same bits scalar or vectorised.
    #[inline(always)]
    fn dot(x: &[f32], y: &[f32]) -> f32 {
        let mut acc = [0.0f32; 8];
        let (xc, yc) = (x.chunks_exact(8), y.chunks_exact(8));
        let (xr, yr) = (xc.remainder(), yc.remainder());
        for (a, b) in xc.zip(yc) {
            for k in 0..8 {
                acc[k] += a[k] * b[k];
            }
        }
        let mut sum = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
        for (a, b) in xr.iter().zip(yr) {
            sum += a * b;
        }
        sum
    }

    #[inline(always)]
    fn forward_body(cells: &mut Cells, wh: &[f32]) {
        let (u, t_len) = (cells.units, cells.steps);
        let sequences = cells.h.len() / (t_len * u);
        let mut h_prev = vec![0.0f32; u];
        let mut c_prev = vec![0.0f32; u];
        for s in 0..sequences {
            h_prev.copy_from_slice(&cells.start[s * 2 * u..s * 2 * u + u]);
            c_prev.copy_from_slice(&cells.start[s * 2 * u + u..(s + 1) * 2 * u]);
            for t in 0..t_len {
                let row = s * t_len + t;
                let z = &mut cells.gates[row * 4 * u..(row + 1) * 4 * u];
                for (k, hk) in h_prev.iter().enumerate() {
                    axpy(z, *hk, &wh[k * 4 * u..(k + 1) * 4 * u]);
                }
                let (i, rest) = z.split_at_mut(u);
                let (f, rest) = rest.split_at_mut(u);
                let (g, o) = rest.split_at_mut(u);
                let c = &mut cells.c[row * u..(row + 1) * u];
                let tc = &mut cells.tanh_c[row * u..(row + 1) * u];
                let h = &mut cells.h[row * u..(row + 1) * u];
                for j in 0..u {
                    i[j] = sigmoid(i[j]);
                    f[j] = sigmoid(f[j]);
                    g[j] = tanh(g[j]);
                    o[j] = sigmoid(o[j]);
                    c[j] = f[j] * c_prev[j] + i[j] * g[j];
                    tc[j] = tanh(c[j]);
                    h[j] = o[j] * tc[j];
                }
                h_prev.copy_from_slice(h);
                c_prev.copy_from_slice(c);
            }
        }
    }

    #[inline(always)]
    fn backward_body(cells: &Cells, dh: &[f32], wh: &[f32], dgx: &mut [f32], dwh: &mut [f32]) {
        let (u, t_len) = (cells.units, cells.steps);
        let sequences = cells.h.len() / (t_len * u);
        let (mut dh_next, mut dc_next) = (vec![0.0f32; u], vec![0.0f32; u]);
        for s in 0..sequences {
            dh_next.fill(0.0);
            dc_next.fill(0.0);
            let start = &cells.start[s * 2 * u..(s + 1) * 2 * u];
            for t in (0..t_len).rev() {
                let row = s * t_len + t;
                let (h_prev, c_prev) = if t == 0 {
                    (&start[..u], &start[u..])
                } else {
                    (&cells.h[(row - 1) * u..row * u], &cells.c[(row - 1) * u..row * u])
                };
                let a = &cells.gates[row * 4 * u..(row + 1) * 4 * u];
                let (i, f, g, o) = (&a[..u], &a[u..2 * u], &a[2 * u..3 * u], &a[3 * u..]);
                let tc = &cells.tanh_c[row * u..(row + 1) * u];
                let dz = &mut dgx[row * 4 * u..(row + 1) * 4 * u];
                for j in 0..u {
                    let dhj = dh[row * u + j] + dh_next[j];
                    let dc = dc_next[j] + dhj * o[j] * (1.0 - tc[j] * tc[j]);
                    dz[j] = dc * g[j] * i[j] * (1.0 - i[j]);
                    dz[u + j] = dc * c_prev[j] * f[j] * (1.0 - f[j]);
                    dz[2 * u + j] = dc * i[j] * (1.0 - g[j] * g[j]);
                    dz[3 * u + j] = dhj * tc[j] * o[j] * (1.0 - o[j]);
                    dc_next[j] = dc * f[j];
                }
                for (k, hk) in h_prev.iter().enumerate() {
                    axpy(&mut dwh[k * 4 * u..(k + 1) * 4 * u], *hk, dz);
                    dh_next[k] = dot(&wh[k * 4 * u..(k + 1) * 4 * u], dz);
                }
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn forward_wide(cells: &mut Cells, wh: &[f32]) {
        forward_body(cells, wh)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn backward_wide(cells: &Cells, dh: &[f32], wh: &[f32], dgx: &mut [f32], dwh: &mut [f32]) {
        backward_body(cells, dh, wh, dgx, dwh)
    }

    pub(super) fn forward(cells: &mut Cells, wh: &[f32]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { forward_wide(cells, wh) };
        }
        forward_body(cells, wh)
    }

    pub(super) fn backward(cells: &Cells, dh: &[f32], wh: &[f32], dgx: &mut [f32], dwh: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { backward_wide(cells, dh, wh, dgx, dwh) };
        }
        backward_body(cells, dh, wh, dgx, dwh)
    }
}
