//! The GAIL discriminator D_psi of the paper's eq. (8): a logit, expert = high, trained with
//! the binary cross-entropy of expert against policy samples plus a gradient penalty (as
//! ML-Agents: on the gradient of the probability D at random mixes of expert and policy
//! inputs), and the imitation reward r = -log(1 - D) * strength.
//!
//! The gradient penalty needs the gradient of D with respect to its input inside the graph
//! that is differentiated again; burn has no double backward, so the input gradient of the MLP
//! is written out as tensor operations (the chain rule through each layer) and burn
//! differentiates that expression like any other.
//!
//! Observations are normalised with statistics of the expert data, fixed when the
//! discriminator is made, so that expert and policy samples are scaled alike. Policy actions
//! are clipped to [-1, 1], the range the environment executes, before they are seen: otherwise
//! the unclipped Gaussian samples would give the policy away.
//!
//! With `[gail.vail]` the logit is read through a variational bottleneck (VAIL); its noise
//! is drawn from the discriminator's own seeded generator, and only then, so plain GAIL draws
//! exactly what it drew before the bottleneck existed.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation;
use mag_learner::error::LearnerError;
use mag_learner::guarded_step::{Guard, guarded_step};
use mag_learner::nets::{self, Mlp};
use mag_learner::nonfinite::NonFinite;
use mag_learner::normalizer::Normalizer;
use mag_learner::state;
use mag_learner::tensors::{matrix, values};
use mag_protocol::checkpoint::Checkpoint;
use mag_protocol::snapshot::Activation;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::GailConfig;
use mag_protocol::expert::ExpertSet;

/// ML-Agents' guard: D is scaled by (1 - EPS) inside the log, bounding the reward by -ln(EPS).
const REWARD_EPS: f64 = 1e-7;

/// The variational bottleneck (see [`crate::config::VailConfig`]).
#[derive(Module, Debug)]
pub struct Bottleneck {
    /// The code's mean from the body's output; initialised small (gain 0.1, as ML-Agents).
    pub mu: Linear,
    /// The code's standard deviation per dimension, trained, at first 1.
    pub sigma: Param<Tensor<1>>,
}

#[derive(Module, Debug)]
pub struct DiscNet {
    pub body: Mlp,
    pub bottleneck: Option<Bottleneck>,
    pub out: Linear,
}

/// Derivative of the activation at the pre-activation `z`.
fn activation_grad(z: Tensor<2>, act: Activation) -> Tensor<2> {
    match act {
        Activation::Tanh => z.tanh().powi_scalar(2).neg().add_scalar(1.0),
        Activation::Relu => z.greater_elem(0.0).float(),
        Activation::Swish => {
            let s = activation::sigmoid(z.clone());
            s.clone() + z * s.clone() * s.neg().add_scalar(1.0)
        }
    }
}

/// Logits and, with a bottleneck, the code means `[B, latent]` they were read from.
struct Estimate {
    logits: Tensor<2>,
    mu: Option<Tensor<2>>,
}

impl DiscNet {
    /// The logit read from `h`, the body's output: through the code's mean, or through a sample
    /// of the code when `noise` (standard normal, `[B, latent]`) is given.
    fn estimate(&self, h: Tensor<2>, noise: Option<Tensor<2>>) -> Estimate {
        let Some(b) = &self.bottleneck else {
            return Estimate { logits: self.out.forward(h), mu: None };
        };
        let mu = b.mu.forward(h);
        let z = match noise {
            Some(e) => {
                let dims = e.dims();
                mu.clone() + e * b.sigma.val().unsqueeze_dim::<2>(0).expand(dims)
            }
            None => mu.clone(),
        };
        Estimate { logits: self.out.forward(z), mu: Some(mu) }
    }

    /// Logits at the code's mean: what scoring uses.
    fn logits(&self, x: Tensor<2>, act: Activation) -> Tensor<2> {
        self.estimate(self.body.forward(x, act), None).logits
    }

    /// Logits (through a sampled code when `noise` is given), the code means, and the gradient
    /// of the logits with respect to the input `[B, inputs]`; the code's noise is additive, so
    /// the gradient is the same for every sample of it.
    fn logits_and_input_grad(
        &self,
        x: Tensor<2>,
        act: Activation,
        noise: Option<Tensor<2>>,
    ) -> (Estimate, Tensor<2>) {
        let mut pre = Vec::with_capacity(self.body.layers.len());
        let mut h = x;
        for l in &self.body.layers {
            let z = l.forward(h);
            h = nets::activate(z.clone(), act);
            pre.push(z);
        }
        let est = self.estimate(h, noise);
        let b = est.logits.dims()[0];
        let w_out = self.out.weight.val(); // [H or latent, 1]
        let width = w_out.dims()[0];
        let mut g = w_out.transpose().expand([b, width]);
        if let Some(bn) = &self.bottleneck {
            g = g.matmul(bn.mu.weight.val().transpose());
        }
        for (l, z) in self.body.layers.iter().zip(pre).rev() {
            g = (g * activation_grad(z, act)).matmul(l.weight.val().transpose());
        }
        (est, g)
    }
}

/// Rewards for a scored batch, with the discriminator version that computed them.
#[derive(Debug, Clone, PartialEq)]
pub struct Scored {
    pub rewards: Vec<f32>,
    pub version: u64,
}

/// What one training pass did, with the usual names.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DiscStats {
    pub disc_loss: f64,
    pub disc_acc_expert: f64,
    pub disc_acc_policy: f64,
    /// Mean D (probability "expert") on the expert and on the policy samples.
    pub d_expert_mean: f64,
    pub d_policy_mean: f64,
    /// Mean reward the policy samples had before this pass.
    pub gail_reward_mean: f64,
    pub gradient_penalty: f64,
    /// With the bottleneck: the KL term (nats) and its weight beta after the pass.
    pub vail_kl: Option<f64>,
    pub vail_beta: Option<f64>,
    pub steps: u32,
    pub nonfinite_skipped: u32,
}

impl DiscStats {
    /// The statistics under their usual names, for metrics files and monitors.
    pub fn metrics(&self) -> Vec<(String, f64)> {
        let mut m = vec![
            ("disc_loss".to_string(), self.disc_loss),
            ("disc_acc_expert".into(), self.disc_acc_expert),
            ("disc_acc_policy".into(), self.disc_acc_policy),
            ("d_expert_mean".into(), self.d_expert_mean),
            ("d_policy_mean".into(), self.d_policy_mean),
            ("gail_reward_mean".into(), self.gail_reward_mean),
            ("gradient_penalty".into(), self.gradient_penalty),
        ];
        if let (Some(kl), Some(beta)) = (self.vail_kl, self.vail_beta) {
            m.extend([("vail_kl".to_string(), kl), ("vail_beta".into(), beta)]);
        }
        m
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DiscCounters {
    /// Adam steps taken.
    pub updates: u64,
    /// Training passes done; scores carry it.
    pub version: u64,
    pub nonfinite: NonFinite,
    /// Policy steps trained on over the run (each scored first): the x axis of the
    /// discriminator's TensorBoard scalars. Saved in the checkpoint section `progress`, which
    /// checkpoints written before it lack: those resume counting from 0.
    #[serde(skip)]
    pub policy_steps: u64,
}

/// The checkpoint section holding [`DiscCounters::policy_steps`].
const PROGRESS: &str = "progress";
/// The checkpoint section holding the bottleneck's beta, present when it has one.
const VAIL: &str = "vail";

#[derive(Serialize, Deserialize)]
struct DiscState {
    obs_dim: usize,
    act_dim: usize,
    normalizer: Normalizer,
    counters: DiscCounters,
    rng: ChaCha8Rng,
}

pub struct Discriminator {
    cfg: GailConfig,
    obs_dim: usize,
    act_dim: usize,
    device: Device,
    net: DiscNet,
    /// The network without autodiff, refreshed after every training pass, for scoring.
    plain: DiscNet,
    optim: ModuleOptimizer,
    params: Vec<(burn::module::ParamId, usize)>,
    normalizer: Normalizer,
    expert: ExpertSet,
    counters: DiscCounters,
    rng: ChaCha8Rng,
    /// The KL weight of the bottleneck (0 without one).
    beta: f64,
}

/// r = -ln(1 - D (1 - eps)) for D = sigmoid(logit), computed without cancellation:
/// 1 - D (1 - eps) = sigmoid(-logit) + eps * sigmoid(logit).
pub fn reward_of_logit(logit: f32) -> f64 {
    let l = f64::from(logit);
    let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
    -(sig(-l) + REWARD_EPS * sig(l)).ln()
}

impl Discriminator {
    pub fn new(cfg: GailConfig, expert: ExpertSet, seed: u64) -> Result<Self, LearnerError> {
        cfg.validate("gail")?;
        let (od, ad) = (expert.obs_dim, expert.act_dim);
        let inputs = od + if cfg.use_actions { ad } else { 0 };
        let (net, device) = nets::seeded(seed, |d| {
            let body = Mlp::new(inputs, &cfg.net, d);
            let bottleneck = cfg.vail.as_ref().map(|v| Bottleneck {
                mu: nets::linear(body.out_dim(), v.latent as usize, cfg.net.init, 0.1, d),
                sigma: Param::from_tensor(Tensor::ones([v.latent as usize], d)),
            });
            let code = cfg.vail.as_ref().map_or(body.out_dim(), |v| v.latent as usize);
            let out = nets::linear(code, 1, cfg.net.init, 1.0, d);
            nets::materialized(DiscNet { body, bottleneck, out })
        });
        let mut normalizer = Normalizer::new(od, cfg.obs_clip, true);
        normalizer.update(&expert.obs);
        Ok(Self {
            params: nets::float_params(&net),
            optim: AdamConfig::new().with_epsilon(cfg.adam_epsilon as f32).init(),
            plain: net.valid(),
            net,
            device,
            normalizer,
            expert,
            counters: DiscCounters::default(),
            rng: ChaCha8Rng::seed_from_u64(mag_protocol::seeds::discriminator_batches(seed)),
            obs_dim: od,
            act_dim: ad,
            beta: cfg.vail.as_ref().map_or(0.0, |v| v.initial_beta),
            cfg,
        })
    }

    pub fn config(&self) -> &GailConfig {
        &self.cfg
    }

    pub fn counters(&self) -> DiscCounters {
        self.counters
    }

    fn check(&self, obs: &[f32], actions: &[f32]) -> Result<usize, LearnerError> {
        let n = obs.len() / self.obs_dim;
        if obs.len() != n * self.obs_dim {
            return Err(LearnerError::Shape {
                what: "observations",
                found: obs.len(),
                expected: n * self.obs_dim,
            });
        }
        if actions.len() != n * self.act_dim {
            return Err(LearnerError::Shape {
                what: "actions",
                found: actions.len(),
                expected: n * self.act_dim,
            });
        }
        Ok(n)
    }

    /// Network inputs for `rows` (indices into `obs`/`actions`).
    fn inputs(&self, obs: &[f32], actions: &[f32], rows: impl Iterator<Item = usize>) -> (Vec<f32>, usize) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let width = od + if self.cfg.use_actions { ad } else { 0 };
        let mut raw = Vec::new();
        let mut acts = Vec::new();
        for i in rows {
            raw.extend_from_slice(&obs[i * od..(i + 1) * od]);
            acts.extend(actions[i * ad..(i + 1) * ad].iter().map(|a| a.clamp(-1.0, 1.0)));
        }
        let mut norm = Vec::new();
        self.normalizer.normalize_into(&raw, &mut norm);
        if !self.cfg.use_actions {
            return (norm, width);
        }
        let mut out = Vec::with_capacity(norm.len() / od * width);
        for (o, a) in norm.chunks_exact(od).zip(acts.chunks_exact(ad)) {
            out.extend_from_slice(o);
            out.extend_from_slice(a);
        }
        (out, width)
    }

    fn logits_plain(&self, x: Vec<f32>, rows: usize, width: usize) -> Vec<f32> {
        values(
            self.plain.logits(matrix(x, rows, width, &self.device.clone().inner()), self.cfg.net.activation),
        )
    }

    /// Per-step GAIL rewards for a batch of policy steps, with the current discriminator.
    pub fn score(&self, obs: &[f32], actions: &[f32]) -> Result<Scored, LearnerError> {
        let n = self.check(obs, actions)?;
        let (x, width) = self.inputs(obs, actions, 0..n);
        let strength = self.cfg.strength;
        let rewards = self
            .logits_plain(x, n, width)
            .into_iter()
            .map(|l| (reward_of_logit(l) * strength) as f32)
            .collect();
        Ok(Scored { rewards, version: self.counters.version })
    }

    fn normals(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.rng.sample::<f32, _>(rand_distr::StandardNormal)).collect()
    }

    /// Trains on a batch of policy steps against as many expert steps: `epochs` shuffled passes
    /// of one Adam step per `batch_size` policy samples (or `steps_per_batch` steps).
    pub fn train(&mut self, obs: &[f32], actions: &[f32]) -> Result<DiscStats, LearnerError> {
        let n = self.check(obs, actions)?;
        let bs = (self.cfg.batch_size as usize).min(n);
        if bs == 0 {
            return Err(LearnerError::Shape { what: "policy samples", found: 0, expected: 1 });
        }
        let mut stats = DiscStats {
            gail_reward_mean: self.score(obs, actions)?.rewards.iter().map(|&r| f64::from(r)).sum::<f64>()
                / n as f64,
            ..DiscStats::default()
        };
        let steps = if self.cfg.steps_per_batch > 0 {
            self.cfg.steps_per_batch as usize
        } else {
            self.cfg.epochs as usize * (n / bs)
        };
        let mut order: Vec<usize> = (0..n).collect();
        let (mut sums, mut taken, mut kl_sum) = ([0.0f64; 6], 0u32, 0.0f64);
        for step in 0..steps {
            let per_epoch = n / bs;
            if step % per_epoch == 0 {
                order.shuffle(&mut self.rng);
            }
            let k = step % per_epoch;
            let policy_rows = order[k * bs..(k + 1) * bs].to_vec();
            let expert_rows: Vec<usize> =
                (0..bs).map(|_| self.rng.random_range(0..self.expert.len())).collect();
            let (xp, width) = self.inputs(obs, actions, policy_rows.into_iter());
            let (xe, _) = self.inputs(&self.expert.obs, &self.expert.actions, expert_rows.into_iter());
            let mix: Vec<f32> = xe
                .iter()
                .zip(&xp)
                .map(|(e, p)| {
                    let a: f32 = self.rng.random();
                    a * e + (1.0 - a) * p
                })
                .collect();
            // Codes are sampled while training, for the expert, the policy and the mixed inputs.
            let latent = self.cfg.vail.as_ref().map(|v| v.latent as usize);
            let mut noise = || latent.map(|l| matrix(self.normals(bs * l), bs, l, &self.device));
            let (ne, np, nm) = (noise(), noise(), noise());
            let d = &self.device;
            let act = self.cfg.net.activation;
            let e = self.net.estimate(self.net.body.forward(matrix(xe, bs, width, d), act), ne);
            let p = self.net.estimate(self.net.body.forward(matrix(xp, bs, width, d), act), np);
            let (le, lp) = (e.logits, p.logits);
            // The penalty is on the gradient of D = sigmoid(logit), as ML-Agents has it.
            let (m, g) = self.net.logits_and_input_grad(matrix(mix, bs, width, d), act, nm);
            let s = activation::sigmoid(m.logits);
            let g = g * (s.clone() * s.neg().add_scalar(1.0)).expand([bs, width]);
            let norm = g.powi_scalar(2).sum_dim(1).add_scalar(1e-12).sqrt();
            let penalty = norm.sub_scalar(1.0).powi_scalar(2).mean();
            let bce = activation::log_sigmoid(le.clone()).mean().neg()
                - activation::log_sigmoid(lp.clone().neg()).mean();
            let mut loss = bce.clone() + penalty.clone().mul_scalar(self.cfg.gradient_penalty);
            // KL of the expert's and the policy's codes from N(0, I), summed per pair (ML-Agents).
            let mut kl_v = None;
            if let (Some(b), Some(v), Some(me), Some(mp)) = (&self.net.bottleneck, &self.cfg.vail, e.mu, p.mu)
            {
                let dims = me.dims();
                let var = b.sigma.val().powi_scalar(2);
                let per_dim = (var.clone() - var.log()).sub_scalar(1.0).unsqueeze_dim::<2>(0).expand(dims);
                let kl =
                    ((me.powi_scalar(2) + mp.powi_scalar(2)).mul_scalar(0.5) + per_dim).sum_dim(1).mean();
                kl_v = Some((f64::from(kl.clone().into_scalar::<f32>()), v.mutual_information, v.beta_step));
                loss = loss + kl.sub_scalar(v.mutual_information).mul_scalar(self.beta);
            }
            let loss_v = f64::from(loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(loss.backward(), &self.net);
            let guard = Guard {
                params: &self.params,
                max_grad_norm: 0.0,
                nonfinite: &mut self.counters.nonfinite,
                max_nonfinite: self.cfg.max_nonfinite,
            };
            if guarded_step(&mut self.optim, self.cfg.learning_rate, &mut self.net, grads, loss_v, guard)?
                .is_none()
            {
                stats.nonfinite_skipped += 1;
                continue;
            }
            self.counters.nonfinite.good();
            // Dual ascent on beta, after the step that used it (ML-Agents' order).
            if let Some((kl, target, step)) = kl_v {
                self.beta = (self.beta + step * (kl - target)).max(0.0);
                kl_sum += kl;
            }
            let (le, lp) = (values(le), values(lp));
            let frac =
                |v: &[f32], f: fn(f32) -> bool| v.iter().filter(|x| f(**x)).count() as f64 / v.len() as f64;
            let mean_d = |v: &[f32]| {
                v.iter().map(|l| 1.0 / (1.0 + (-f64::from(*l)).exp())).sum::<f64>() / v.len() as f64
            };
            let row = [
                loss_v,
                frac(&le, |l| l > 0.0),
                frac(&lp, |l| l < 0.0),
                mean_d(&le),
                mean_d(&lp),
                f64::from(penalty.into_scalar::<f32>()),
            ];
            for (s, v) in sums.iter_mut().zip(row) {
                *s += v;
            }
            taken += 1;
            self.counters.updates += 1;
        }
        if !nets::all_finite(&self.net) {
            return Err(LearnerError::NonFiniteWeights);
        }
        self.plain = self.net.valid();
        let k = f64::from(taken.max(1));
        stats.disc_loss = sums[0] / k;
        stats.disc_acc_expert = sums[1] / k;
        stats.disc_acc_policy = sums[2] / k;
        stats.d_expert_mean = sums[3] / k;
        stats.d_policy_mean = sums[4] / k;
        stats.gradient_penalty = sums[5] / k;
        if self.cfg.vail.is_some() {
            stats.vail_kl = Some(kl_sum / k);
            stats.vail_beta = Some(self.beta);
        }
        stats.steps = taken;
        self.counters.version += 1;
        self.counters.policy_steps += n as u64;
        Ok(stats)
    }

    /// Accuracy of the current discriminator on all expert samples and on `obs`/`actions`.
    pub fn accuracy(&self, obs: &[f32], actions: &[f32]) -> Result<(f64, f64), LearnerError> {
        let n = self.check(obs, actions)?;
        let (xp, width) = self.inputs(obs, actions, 0..n);
        let ne = self.expert.len();
        let (xe, _) = self.inputs(&self.expert.obs, &self.expert.actions, 0..ne);
        let le = self.logits_plain(xe, ne, width);
        let lp = self.logits_plain(xp, n, width);
        let acc_e = le.iter().filter(|l| **l > 0.0).count() as f64 / ne as f64;
        let acc_p = lp.iter().filter(|l| **l < 0.0).count() as f64 / n as f64;
        Ok((acc_e, acc_p))
    }

    pub fn checkpoint(&self) -> Result<Checkpoint, LearnerError> {
        if !nets::all_finite(&self.net) {
            return Err(LearnerError::NonFiniteWeights);
        }
        let st = DiscState {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            normalizer: self.normalizer.clone(),
            counters: self.counters,
            rng: self.rng.clone(),
        };
        Ok(Checkpoint {
            updates: self.counters.version,
            config: toml::to_string(&self.cfg).expect("config serialises"),
            sections: vec![
                ("net".into(), state::module_bytes(self.net.clone())?),
                ("optimizer".into(), state::optimizer_bytes(&self.optim)?),
                ("state".into(), state::encode(&st)),
                (PROGRESS.into(), state::encode(&self.counters.policy_steps)),
            ]
            .into_iter()
            .chain(self.cfg.vail.is_some().then(|| (VAIL.into(), state::encode(&self.beta))))
            .collect(),
        })
    }

    /// A discriminator continuing from `ck`, with the run's expert data and config (whose
    /// network must be the checkpoint's).
    pub fn resume(cfg: GailConfig, expert: ExpertSet, ck: &Checkpoint) -> Result<Self, LearnerError> {
        let saved: GailConfig = state::saved_config(ck)?;
        let st: DiscState = state::decode(ck.section("state")?, "state")?;
        state::same("observation size", st.obs_dim, expert.obs_dim)?;
        state::same("action size", st.act_dim, expert.act_dim)?;
        state::same("discriminator network", format!("{:?}", saved.net), format!("{:?}", cfg.net))?;
        state::same("use_actions", saved.use_actions, cfg.use_actions)?;
        let code = |c: &GailConfig| format!("{:?}", c.vail.as_ref().map(|v| v.latent));
        state::same("variational bottleneck's code size", code(&saved), code(&cfg))?;
        let mut d = Self::new(cfg, expert, 0)?;
        d.net = state::load_module(d.net, ck.section("net")?)?;
        d.plain = d.net.valid();
        d.optim = state::load_optimizer(d.optim, ck.section("optimizer")?)?;
        d.params = nets::float_params(&d.net);
        d.normalizer = st.normalizer;
        d.counters = st.counters;
        if let Ok(bytes) = ck.section(PROGRESS) {
            d.counters.policy_steps = state::decode(bytes, PROGRESS)?;
        }
        d.rng = st.rng;
        if d.cfg.vail.is_some() {
            d.beta = state::decode(ck.section(VAIL)?, VAIL)?;
        }
        Ok(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{GailConfig, VailConfig};
    use mag_learner::config::NetConfig;

    #[test]
    fn reward_grows_with_d_and_stays_finite_at_the_ends() {
        let logits: Vec<f32> = (-400..=400).map(|i| i as f32 * 0.25).collect();
        let r: Vec<f64> = logits.iter().map(|&l| reward_of_logit(l)).collect();
        assert!(r.iter().all(|v| v.is_finite() && *v >= 0.0));
        assert!(r.windows(2).all(|w| w[1] >= w[0]), "monotone in D");
        assert!(r[0] < 1e-30 + 1e-7 * 2.0, "D -> 0 gives 0: {}", r[0]);
        assert!((r[r.len() - 1] - (-(1e-7f64).ln())).abs() < 1e-3, "D -> 1 is bounded by -ln(eps)");
        assert!(reward_of_logit(f32::MAX).is_finite() && reward_of_logit(f32::MIN).is_finite());
        assert!((reward_of_logit(0.0) - 2f64.ln()).abs() < 1e-6, "D = 1/2 gives ln 2");
    }

    #[test]
    fn the_handwritten_input_gradient_matches_finite_differences() {
        let vail = [None, Some(VailConfig { latent: 5, ..VailConfig::default() })];
        for (act, vail) in [Activation::Tanh, Activation::Swish, Activation::Relu]
            .into_iter()
            .flat_map(|a| vail.clone().map(|v| (a, v)))
        {
            let cfg = GailConfig {
                net: NetConfig { hidden: vec![8, 6], activation: act, ..NetConfig::default() },
                use_actions: true,
                vail: vail.clone(),
                ..GailConfig::default()
            };
            let expert = ExpertSet {
                obs_dim: 3,
                act_dim: 1,
                obs: vec![0.0, 1.0, 2.0, 1.0, 0.0, -1.0],
                actions: vec![0.5, -0.5],
            };
            let d = Discriminator::new(cfg, expert, 1).unwrap();
            let plain = d.net.valid();
            let dev = Device::flex();
            let x = vec![0.3f32, -0.7, 1.1, 0.2];
            let (_, g) = plain.logits_and_input_grad(matrix(x.clone(), 1, 4, &dev), act, None);
            let g = values(g);
            for i in 0..4 {
                let h = 1e-3;
                let at = |delta: f32| {
                    let mut y = x.clone();
                    y[i] += delta;
                    values(plain.logits(matrix(y, 1, 4, &dev), act))[0]
                };
                let fd = (at(h) - at(-h)) / (2.0 * h);
                assert!((fd - g[i]).abs() < 2e-3, "{act:?} {vail:?} input {i}: {fd} vs {}", g[i]);
            }
        }
    }
}
