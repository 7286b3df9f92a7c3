//! burn building blocks shared by the learners: an MLP body, initialisation, Gaussian
//! log-densities, and gradient bookkeeping (global norm, clipping, finiteness).

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::activation;
use mag_protocol::snapshot::Activation;

use crate::config::{Init, NetConfig};
use crate::tensors::values;

/// ln(2 pi).
pub const LN_2PI: f32 = 1.837_877_1;

/// burn's Flex RNG is process-global: networks initialised while another thread seeds or draws
/// from it would differ from run to run. Every network is initialised under this lock.
static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `init` on the autodiff CPU device with burn's RNG seeded by `seed`, holding the lock
/// above, so that the same seed always gives the same weights. Returns the device too. burn
/// draws a parameter's values when it is first read, so `init` must return its modules through
/// [`materialized`].
pub fn seeded<T>(seed: u64, init: impl FnOnce(&Device) -> T) -> (T, Device) {
    let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
    let base = Device::flex();
    base.seed(seed);
    let device = base.autodiff();
    (init(&device), device)
}

/// A linear layer `inputs -> outputs` initialised by `init`, its weights then scaled by `gain`.
pub fn linear(inputs: usize, outputs: usize, init: Init, gain: f64, device: &Device) -> Linear {
    let initializer = match init {
        Init::KaimingUniform => Initializer::KaimingUniform { gain: 1.0 / 3f64.sqrt(), fan_out_only: false },
        Init::Orthogonal => Initializer::Orthogonal { gain: 1.0 },
    };
    // burn's orthogonal initializer takes matrices only: the layer is made without a bias and
    // given a zero one (CleanRL's orthogonal layers have zero biases).
    let orthogonal = init == Init::Orthogonal;
    let mut l =
        LinearConfig::new(inputs, outputs).with_initializer(initializer).with_bias(!orthogonal).init(device);
    if orthogonal {
        l.bias = Some(Param::from_tensor(Tensor::zeros([outputs], device)));
    }
    // A rescaled weight is rebuilt as a fresh leaf: a parameter computed from another tensor
    // would be an inner node of the autodiff graph and get no gradient of its own.
    if gain != 1.0 {
        l.weight = Param::from_tensor(Tensor::from_inner(l.weight.val().inner().mul_scalar(gain)));
    }
    l
}

/// `m` with every parameter drawn now (burn initialises lazily, on first read).
pub fn materialized<M: Module>(m: M) -> M {
    struct Touch;
    impl ModuleVisitor for Touch {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let _ = param.val();
        }
    }
    m.visit(&mut Touch);
    m
}

/// The hidden layers of a network; the output layer belongs to its owner.
#[derive(Module, Debug)]
pub struct Mlp {
    pub layers: Vec<Linear>,
}

impl Mlp {
    pub fn new(inputs: usize, cfg: &NetConfig, device: &Device) -> Self {
        let hidden_gain = if cfg.init == Init::Orthogonal { 2f64.sqrt() } else { 1.0 };
        let mut layers = Vec::with_capacity(cfg.hidden.len());
        let mut width = inputs;
        for &h in &cfg.hidden {
            layers.push(linear(width, h as usize, cfg.init, hidden_gain, device));
            width = h as usize;
        }
        Self { layers }
    }

    pub fn forward(&self, mut x: Tensor<2>, act: Activation) -> Tensor<2> {
        for l in &self.layers {
            x = activate(l.forward(x), act);
        }
        x
    }

    /// Width of the last hidden layer.
    pub fn out_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.weight.val().dims()[1])
    }
}

pub fn activate(x: Tensor<2>, act: Activation) -> Tensor<2> {
    match act {
        Activation::Tanh => crate::activations::tanh_once(x),
        Activation::Relu => activation::relu(x),
        Activation::Swish => crate::activations::swish(x),
    }
}

/// Flat f32 values of a layer in the snapshot's layout: weights `[inputs][outputs]` row-major,
/// then the bias (zeros when the layer has none).
pub fn layer_values(l: &Linear, out: &mut Vec<f32>) {
    let w = l.weight.val();
    let outputs = w.dims()[1];
    out.extend(w.into_data().try_to_vec::<f32>().expect("f32 weights"));
    match &l.bias {
        Some(b) => out.extend(b.val().into_data().try_to_vec::<f32>().expect("f32 bias")),
        None => out.extend(std::iter::repeat_n(0.0, outputs)),
    }
}

/// Per-dimension log-density of `a` under N(mean, exp(log_std)^2), `[B, A]`.
pub fn normal_log_prob(a: Tensor<2>, mean: Tensor<2>, log_std: Tensor<2>) -> Tensor<2> {
    let z = (a - mean) / log_std.clone().exp();
    z.powi_scalar(2).mul_scalar(-0.5) - log_std - 0.5 * LN_2PI
}

/// Every float parameter of a module, with its rank, in visiting order.
pub fn float_params<M: Module>(m: &M) -> Vec<(ParamId, usize)> {
    struct Ids(Vec<(ParamId, usize)>);
    impl ModuleVisitor for Ids {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push((param.id, D));
        }
    }
    let mut ids = Ids(Vec::new());
    m.visit(&mut ids);
    ids.0
}

fn grad_sq_sum<const D: usize>(grads: &GradientsParams, id: ParamId) -> f64 {
    grads.get::<D>(id).map_or(0.0, |g| f64::from(g.powi_scalar(2).sum().into_scalar::<f32>()))
}

fn scale_grad<const D: usize>(grads: &mut GradientsParams, id: ParamId, factor: f32) {
    if let Some(g) = grads.remove::<D>(id) {
        grads.register::<D>(id, g.mul_scalar(factor));
    }
}

/// Global L2 norm of the gradients of `params` (NaN or infinite when any gradient is).
pub fn grad_norm(grads: &GradientsParams, params: &[(ParamId, usize)]) -> f64 {
    params
        .iter()
        .map(|&(id, rank)| match rank {
            1 => grad_sq_sum::<1>(grads, id),
            2 => grad_sq_sum::<2>(grads, id),
            3 => grad_sq_sum::<3>(grads, id),
            _ => unreachable!("the learners' networks hold parameters of rank 1 to 3"),
        })
        .sum::<f64>()
        .sqrt()
}

/// Scales all gradients so that their global norm is at most `max` (PyTorch `clip_grad_norm_`,
/// unlike burn's per-tensor clipping).
pub fn clip_grad_norm(grads: &mut GradientsParams, params: &[(ParamId, usize)], norm: f64, max: f64) {
    if max <= 0.0 || norm <= max {
        return;
    }
    let factor = (max / (norm + 1e-6)) as f32;
    for &(id, rank) in params {
        match rank {
            1 => scale_grad::<1>(grads, id, factor),
            2 => scale_grad::<2>(grads, id, factor),
            3 => scale_grad::<3>(grads, id, factor),
            _ => unreachable!("the learners' networks hold parameters of rank 1 to 3"),
        }
    }
}

/// True when every float parameter of the module is finite.
pub fn all_finite<M: Module>(m: &M) -> bool {
    struct Finite(bool);
    impl ModuleVisitor for Finite {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if self.0 {
                self.0 = values(param.val()).iter().all(|v| v.is_finite());
            }
        }
    }
    let mut f = Finite(true);
    m.visit(&mut f);
    f.0
}

/// Moves every gradient of `params` that `from` holds into `into` (the two must not share one).
pub fn merge_grads(into: &mut GradientsParams, mut from: GradientsParams, params: &[(ParamId, usize)]) {
    fn take<const D: usize>(into: &mut GradientsParams, from: &mut GradientsParams, id: ParamId) {
        if let Some(g) = from.remove::<D>(id) {
            into.register::<D>(id, g);
        }
    }
    for &(id, rank) in params {
        match rank {
            1 => take::<1>(into, &mut from, id),
            2 => take::<2>(into, &mut from, id),
            3 => take::<3>(into, &mut from, id),
            _ => unreachable!("the learners' networks hold parameters of rank 1 to 3"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensors::matrix;

    #[test]
    fn normal_log_prob_matches_the_closed_form() {
        let d = Device::flex();
        let a = matrix(vec![0.5, -1.0], 1, 2, &d);
        let m = matrix(vec![0.0, 0.0], 1, 2, &d);
        let ls = matrix(vec![0.0, 1.0f32.ln()], 1, 2, &d);
        let lp = values(normal_log_prob(a, m, ls));
        assert!((lp[0] - (-0.125 - 0.5 * LN_2PI)).abs() < 1e-6);
        assert!((lp[1] - (-0.5 - 0.5 * LN_2PI)).abs() < 1e-6);
    }

    #[test]
    fn rescaled_and_orthogonal_layers_train_every_parameter() {
        let d = Device::flex().autodiff();
        for (init, gain) in [(Init::KaimingUniform, 0.2), (Init::Orthogonal, 0.01)] {
            let mut l = linear(3, 2, init, gain, &d);
            let mut optim = burn::optim::AdamConfig::new().init();
            for _ in 0..3 {
                let loss = l.forward(matrix(vec![1.0, 2.0, 3.0], 1, 3, &d)).sum();
                let grads = GradientsParams::from_grads(loss.backward(), &l);
                assert_eq!(grads.len(), 2, "{init:?}: weight and bias both get gradients");
                l = optim.step(1e-3, l, grads);
            }
        }
    }

    #[test]
    fn grad_norm_and_clipping_are_global() {
        let d = Device::flex().autodiff();
        let l = linear(3, 2, Init::KaimingUniform, 1.0, &d);
        let x = matrix(vec![1.0, 2.0, 3.0], 1, 3, &d);
        let loss = l.forward(x).sum().mul_scalar(10.0);
        let params = float_params(&l);
        assert_eq!(params.len(), 2);
        let mut grads = GradientsParams::from_grads(loss.backward(), &l);
        // d/dW = 10 * x for each output column, d/db = 10.
        let expected = (10f64.powi(2) * (1.0 + 4.0 + 9.0) * 2.0 + 100.0 * 2.0).sqrt();
        let norm = grad_norm(&grads, &params);
        assert!((norm - expected).abs() < 1e-3, "{norm} vs {expected}");
        clip_grad_norm(&mut grads, &params, norm, 1.0);
        assert!((grad_norm(&grads, &params) - 1.0).abs() < 1e-4);
        assert!(all_finite(&l));
    }
}
