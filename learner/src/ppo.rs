//! The PPO generator: a Gaussian policy with a state-independent log-std (or gSDE's
//! state-dependent one, see [`ExplorationNoise::Gsde`]), a separate critic with
//! one value head per reward signal, and the ML-Agents update (GAE per signal, advantages
//! averaged over signals and normalised over the buffer, per-dimension or joint ratio clipping,
//! value clipping, entropy bonus, linear schedules) with the paper's KL bound (eq. 9).
//!
//! The policy used as "old" in the ratio is the one at the start of the update, re-evaluated by
//! the learner on the buffer after the normaliser has taken the buffer in; with samples from the
//! current policy version that is exactly the policy that acted.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use mag_protocol::checkpoint::Checkpoint;
use mag_protocol::floats::Floats;
use mag_protocol::snapshot::{Head, Memory, PolicySnapshot, SDE_VARIANCE_EPS};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{AdvantageNormalization, ExplorationNoise, MemoryConfig, PpoConfig, RatioClip};
use crate::error::LearnerError;
use crate::gae::{GaeInput, gae};
use crate::guarded_step::{Guard, guarded_step};
use crate::lstm::{Lstm, Unrolled};
use crate::nets::{self, LN_2PI, Mlp};
use crate::nonfinite::NonFinite;
use crate::normalizer::Normalizer;
use crate::segment::Segment;
use crate::state;
use crate::tensors::{matrix, values};

/// A reward signal the critic has a head for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Signal {
    /// `extrinsic`, `gail`, ...: names the per-signal statistics.
    pub name: String,
    /// Discount of this signal.
    pub gamma: f64,
    /// Bootstrap terminal steps from the value of their final observation, as if the episode
    /// went on: for a reward that is never negative (GAIL) this removes the pay for not ending
    /// episodes (the termination bias of GAIL's positive reward). False for the extrinsic reward.
    pub bootstrap_terminals: bool,
}

/// Policy and critic, trained by one optimiser (ML-Agents).
#[derive(Module, Debug)]
pub struct PpoModel {
    pub policy: Mlp,
    /// The policy's memory, after its hidden layers (`[ppo.memory]`).
    pub memory: Option<Lstm>,
    pub mean: Linear,
    /// One value per action; with gSDE one per feature and action, `[features][actions]`
    /// row-major.
    pub log_std: Param<Tensor<1>>,
    pub critic: Mlp,
    /// One output per reward signal.
    pub values: Linear,
}

impl PpoModel {
    pub fn new(cfg: &PpoConfig, obs_dim: usize, act_dim: usize, signals: usize, device: &Device) -> Self {
        let policy = Mlp::new(obs_dim, &cfg.policy, device);
        let critic = Mlp::new(obs_dim, &cfg.critic, device);
        let memory = cfg.memory.map(|m| Lstm::new(policy.out_dim(), m.units(), device));
        let features = memory.as_ref().map_or(policy.out_dim(), Lstm::units);
        let mean = nets::linear(features, act_dim, cfg.policy.init, cfg.mean_gain, device);
        let values = nets::linear(critic.out_dim(), signals, cfg.critic.init, 1.0, device);
        let stds = match cfg.exploration {
            ExplorationNoise::Gaussian => act_dim,
            ExplorationNoise::Gsde => features * act_dim,
        };
        let log_std = Param::from_tensor(Tensor::full([stds], cfg.init_log_std, device));
        Self { policy, memory, mean, log_std, critic, values }
    }

    /// The values the mean reads for normalised observations, without gradients: the hidden
    /// layers' output, or with memory the LSTM's over `sequences`: `(steps, memories)`, the rows
    /// being whole sequences of `steps` steps each starting from its memory (`size` floats each).
    fn features(&self, cfg: &PpoConfig, obs: Tensor<2>, sequences: Option<(usize, &[f32])>) -> Tensor<2> {
        let x = self.policy.forward(obs, cfg.policy.activation);
        match (&self.memory, sequences) {
            (Some(lstm), Some((steps, memories))) => {
                let device = x.device();
                let rows = x.dims()[0];
                matrix(lstm.run(x, steps, memories).0, rows, lstm.units(), &device)
            }
            (None, None) => x,
            _ => unreachable!("sequences are given exactly to a policy with memory"),
        }
    }

    /// Policy means and per-row log standard deviations `[B, A]` for normalised observations
    /// (with memory: whole sequences, see [`PpoModel::features`]).
    fn policy_forward(
        &self,
        cfg: &PpoConfig,
        obs: Tensor<2>,
        sequences: Option<(usize, &[f32])>,
    ) -> (Tensor<2>, Tensor<2>) {
        let features = self.features(cfg, obs, sequences);
        let mean = self.mean.forward(features.clone());
        let log_std = self.row_log_std(cfg.exploration, features);
        (mean, log_std)
    }

    /// The log standard deviation of every row's action distribution, from the rows' last
    /// hidden layer values.
    fn row_log_std(&self, exploration: ExplorationNoise, features: Tensor<2>) -> Tensor<2> {
        let [rows, latent] = features.dims();
        let log_std = self.log_std.val();
        let ad = log_std.dims()[0] / latent.max(1);
        match exploration {
            ExplorationNoise::Gaussian => {
                let ad = log_std.dims()[0];
                log_std.unsqueeze_dim::<2>(0).expand([rows, ad])
            }
            // sigma_j^2 = sum_i phi_i^2 exp(2 log_std_ij) + eps, phi without gradient (SB3's
            // learn_features = false).
            ExplorationNoise::Gsde => {
                let var = features
                    .detach()
                    .powi_scalar(2)
                    .matmul(log_std.mul_scalar(2.0).exp().reshape([latent, ad]));
                var.add_scalar(SDE_VARIANCE_EPS).log().mul_scalar(0.5)
            }
        }
    }
}

/// Learner counters, all checkpointed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    /// Env steps trained on.
    pub env_steps: u64,
    /// Completed updates.
    pub updates: u64,
    /// Version of the policy the learner holds (= updates, plus any offset a resumed run had).
    pub policy_version: u64,
    /// Optimiser steps skipped for a non-finite loss or gradient.
    pub nonfinite: NonFinite,
}

/// What one update did, with the usual metric names.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PpoStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    /// Mean over minibatches of E[(r - 1) - ln r], r the ratio to the pre-update policy.
    pub approx_kl: f64,
    /// Fraction of ratios outside 1 +- epsilon.
    pub clipfrac: f64,
    /// Per signal, 1 - Var(target - value) / Var(target) on the buffer before the update.
    pub explained_variance: Vec<(String, f64)>,
    /// Per signal, the mean value target (discounted return estimate) over the buffer.
    pub returns: Vec<(String, f64)>,
    pub grad_norm: f64,
    /// Mean behavioural-cloning loss over the minibatches (0 when it is off).
    pub bc_loss: f64,
    pub learning_rate: f64,
    pub epsilon: f64,
    pub beta: f64,
    /// Minibatch steps taken, and whether the KL bound ended the update early.
    pub minibatches: u32,
    pub kl_stopped: bool,
    pub nonfinite_skipped: u32,
    pub steps: usize,
}

impl PpoStats {
    /// The statistics under their usual names, for metrics files and monitors.
    pub fn metrics(&self) -> Vec<(String, f64)> {
        let mut m = vec![
            ("policy_loss".to_string(), self.policy_loss),
            ("value_loss".into(), self.value_loss),
            ("entropy".into(), self.entropy),
            ("approx_kl".into(), self.approx_kl),
            ("clipfrac".into(), self.clipfrac),
            ("grad_norm".into(), self.grad_norm),
            ("bc_loss".into(), self.bc_loss),
            ("learning_rate".into(), self.learning_rate),
            ("epsilon".into(), self.epsilon),
            ("beta".into(), self.beta),
            ("minibatches".into(), f64::from(self.minibatches)),
            ("kl_stopped".into(), f64::from(u8::from(self.kl_stopped))),
            ("nonfinite_skipped".into(), f64::from(self.nonfinite_skipped)),
        ];
        for (name, v) in &self.explained_variance {
            m.push((format!("explained_variance_{name}"), *v));
        }
        for (name, v) in &self.returns {
            m.push((format!("returns_{name}"), *v));
        }
        m
    }
}

#[derive(Serialize, Deserialize)]
struct PpoState {
    obs_dim: usize,
    act_dim: usize,
    signals: Vec<Signal>,
    normalizer: Normalizer,
    counters: Counters,
    rng: ChaCha8Rng,
}

/// A PPO learner: feed it segments with [`Ppo::update`], export its policy with
/// [`Ppo::snapshot`].
pub struct Ppo {
    cfg: PpoConfig,
    obs_dim: usize,
    act_dim: usize,
    signals: Vec<Signal>,
    device: Device,
    model: PpoModel,
    optim: ModuleOptimizer,
    params: Vec<(burn::module::ParamId, usize)>,
    normalizer: Normalizer,
    counters: Counters,
    rng: ChaCha8Rng,
    demos: Option<Demos>,
}

/// Expert pairs for the behavioural-cloning term, raw (normalised when used).
struct Demos {
    obs: Vec<f32>,
    actions: Vec<f32>,
    obs_dim: usize,
    act_dim: usize,
}

impl Demos {
    /// `count` expert pairs, normalised, and their actions: random pairs, or with memory
    /// (`steps` > 1) `count / steps` windows of `steps` consecutive pairs, each to be run from a
    /// zero memory as ML-Agents' behavioural cloning samples sequences (a window may span the
    /// end of one demonstration episode and the start of the next).
    fn sample(
        &self,
        rng: &mut ChaCha8Rng,
        normalizer: &Normalizer,
        count: usize,
        steps: usize,
    ) -> Result<(Vec<f32>, Vec<f32>), LearnerError> {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let len = self.obs.len() / od;
        if len < steps {
            return Err(LearnerError::Shape { what: "demonstration steps", found: len, expected: steps });
        }
        let picks: Vec<usize> = if steps == 1 {
            (0..count).map(|_| rng.random_range(0..len)).collect()
        } else {
            (0..count / steps)
                .flat_map(|_| {
                    let start = rng.random_range(0..=len - steps);
                    start..start + steps
                })
                .collect()
        };
        let (mut raw, mut act) = (Vec::with_capacity(count * od), Vec::with_capacity(count * ad));
        for &i in &picks {
            raw.extend_from_slice(&self.obs[i * od..(i + 1) * od]);
            act.extend_from_slice(&self.actions[i * ad..(i + 1) * ad]);
        }
        let mut obs = Vec::with_capacity(count * od);
        normalizer.normalize_into(&raw, &mut obs);
        Ok((obs, act))
    }
}

/// The scheduled coefficients of one update.
#[derive(Debug, Clone, Copy)]
struct Knobs {
    /// Ratio (and value) clipping range.
    eps: f64,
    /// Entropy bonus.
    beta: f64,
    /// Weight of the behavioural-cloning term.
    bc: f64,
}

/// One minibatch's loss, the graph to differentiate, and what is measured of it.
struct MinibatchLoss {
    loss: Tensor<1>,
    policy_loss: Tensor<1>,
    value_loss: Tensor<1>,
    bc_loss: Option<Tensor<1>>,
    /// (r - 1) - ln r, the minibatch's mean (CleanRL's approx_kl).
    kl: f64,
    /// Fraction of ratios outside 1 +- epsilon.
    clipfrac: f64,
    /// Its policy's mean entropy (gSDE's depends on the state; 0 for Gaussian noise).
    entropy: f64,
    /// With memory, the LSTM's leaf and what its backward pass needs.
    unrolled: Option<Unrolled>,
}

/// Sums of an update's statistics over its minibatches. The KL, clip fraction and entropy are
/// also measured on the minibatch whose KL stopped the update; the losses and the norm only on
/// those that stepped.
#[derive(Default)]
struct Sums {
    policy_loss: f64,
    value_loss: f64,
    approx_kl: f64,
    clipfrac: f64,
    entropy: f64,
    grad_norm: f64,
    bc_loss: f64,
    measured: u32,
    taken: u32,
}

impl Sums {
    fn measured(&mut self, l: &MinibatchLoss) {
        self.approx_kl += l.kl;
        self.clipfrac += l.clipfrac;
        self.entropy += l.entropy;
        self.measured += 1;
    }

    fn taken(&mut self, l: &MinibatchLoss, norm: f64) {
        self.policy_loss += f64::from(l.policy_loss.clone().into_scalar::<f32>());
        self.value_loss += f64::from(l.value_loss.clone().into_scalar::<f32>());
        self.grad_norm += norm;
        if let Some(b) = &l.bc_loss {
            self.bc_loss += f64::from(b.clone().into_scalar::<f32>());
        }
        self.taken += 1;
    }

    /// The means into `stats`; the entropy from `log_std` where it does not depend on the state
    /// (Gaussian noise), else the minibatches' mean.
    fn write(self, stats: &mut PpoStats, log_std: Option<&[f32]>) {
        let k = f64::from(self.taken.max(1));
        let measured = f64::from(self.measured.max(1));
        stats.policy_loss = self.policy_loss / k;
        stats.value_loss = self.value_loss / k;
        stats.approx_kl = self.approx_kl / measured;
        stats.clipfrac = self.clipfrac / measured;
        stats.grad_norm = self.grad_norm / k;
        stats.bc_loss = self.bc_loss / k;
        stats.minibatches = self.taken;
        stats.entropy = match log_std {
            Some(ls) => ls.iter().map(|ls| f64::from(ls + 0.5 + 0.5 * LN_2PI)).sum(),
            None => self.entropy / measured,
        };
    }
}

/// One minibatch: its rows of [`Rows`], and with memory its sequences as the policy takes them.
struct Minibatch {
    rows: Vec<usize>,
    sequences: Option<PaddedSequences>,
}

/// Whole sequences padded to `steps` rows each (zero observations after a short one's end,
/// which cannot reach its earlier steps and are left out of every loss).
struct PaddedSequences {
    steps: usize,
    /// `[S * steps, obs_dim]`, normalised.
    obs: Vec<f32>,
    /// `[S, size]`: the memory each sequence starts from.
    memories: Vec<f32>,
    lens: Vec<usize>,
}

impl PaddedSequences {
    /// The rows of `t` (`[S * steps, ..]`) that are real steps, in order.
    fn valid(&self, t: Tensor<2>) -> Tensor<2> {
        if self.lens.iter().all(|&l| l == self.steps) {
            return t;
        }
        let parts =
            self.lens.iter().enumerate().map(|(j, &l)| t.clone().narrow(0, j * self.steps, l)).collect();
        Tensor::cat(parts, 0)
    }
}

/// A piece of one environment's steps that a policy with memory is trained on as a whole: at
/// most `sequence_length` steps, never across an episode end.
struct Sequence {
    /// Its first row in [`Rows`].
    row: usize,
    len: usize,
    /// The memory its environment had before its first step, under the pre-update policy.
    memory: Vec<f32>,
}

/// The buffer turned into training rows.
struct Rows {
    obs: Vec<f32>,
    actions: Vec<f32>,
    old_log_probs: Vec<f32>,
    old_values: Vec<f32>,
    returns: Vec<f32>,
    advantages: Vec<f32>,
    /// With memory, the buffer's sequences; empty otherwise.
    sequences: Vec<Sequence>,
}

impl Ppo {
    /// A fresh learner; `seed` fixes the initial weights and the minibatch order.
    pub fn new(
        cfg: PpoConfig,
        obs_dim: usize,
        act_dim: usize,
        signals: Vec<Signal>,
        seed: u64,
    ) -> Result<Self, LearnerError> {
        cfg.validate("ppo")?;
        assert!(!signals.is_empty(), "at least one reward signal");
        let (model, device) = nets::seeded(seed, |d| {
            nets::materialized(PpoModel::new(&cfg, obs_dim, act_dim, signals.len(), d))
        });
        let optim = adam(&cfg);
        let params = nets::float_params(&model);
        Ok(Self {
            normalizer: Normalizer::new(obs_dim, cfg.obs_clip, cfg.normalize),
            cfg,
            obs_dim,
            act_dim,
            signals,
            device,
            model,
            optim,
            params,
            counters: Counters::default(),
            rng: ChaCha8Rng::seed_from_u64(mag_protocol::seeds::ppo(seed)),
            demos: None,
        })
    }

    /// Gives the learner the expert pairs its behavioural-cloning term imitates
    /// (`bc_strength`): `obs` holds raw observations row by row, `actions` the expert's actions.
    /// They are not checkpointed; a resumed learner is given them again.
    pub fn set_demonstrations(&mut self, obs: Vec<f32>, actions: Vec<f32>) -> Result<(), LearnerError> {
        let n = obs.len() / self.obs_dim;
        if n == 0 || obs.len() != n * self.obs_dim {
            return Err(LearnerError::Shape {
                what: "demonstration obs",
                found: obs.len(),
                expected: n.max(1) * self.obs_dim,
            });
        }
        if actions.len() != n * self.act_dim {
            return Err(LearnerError::Shape {
                what: "demonstration actions",
                found: actions.len(),
                expected: n * self.act_dim,
            });
        }
        self.demos = Some(Demos { obs, actions, obs_dim: self.obs_dim, act_dim: self.act_dim });
        Ok(())
    }

    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// Makes the policy version at least `version`, so that the next update's is above it: a
    /// resumed learner continues above every version its predecessor broadcast.
    pub fn raise_policy_version(&mut self, version: u64) {
        self.counters.policy_version = self.counters.policy_version.max(version);
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    pub fn signals(&self) -> &[Signal] {
        &self.signals
    }

    pub fn normalizer(&self) -> &Normalizer {
        &self.normalizer
    }

    /// Progress of the schedules, 0 at the start and 1 at `max_steps`.
    fn progress(&self) -> f64 {
        self.counters.env_steps as f64 / self.cfg.max_steps as f64
    }

    fn check_segment(&self, s: &Segment) -> Result<(), LearnerError> {
        let n = s.steps();
        let dones = s.flags.iter().filter(|f| **f != 0).count();
        let memory = self.cfg.memory.map_or(0, |m| m.size as usize);
        let checks: [(&'static str, usize, usize); 6] = [
            ("segment obs", s.obs.len(), n * self.obs_dim),
            ("segment actions", s.actions.len(), n * self.act_dim),
            ("segment rewards", s.rewards.len(), n * self.signals.len()),
            ("segment final_obs", s.final_obs.len(), dones * self.obs_dim),
            ("segment next_obs", s.next_obs.len(), self.obs_dim),
            ("segment memory", s.memory.len(), memory),
        ];
        for (what, found, expected) in checks {
            if found != expected {
                return Err(LearnerError::Shape { what, found, expected });
            }
        }
        Ok(())
    }

    /// One PPO update on `segments` (at least `batch_size` steps in all).
    pub fn update(&mut self, segments: &[Segment]) -> Result<PpoStats, LearnerError> {
        for s in segments {
            self.check_segment(s)?;
        }
        let n: usize = segments.iter().map(Segment::steps).sum();
        let bs = self.cfg.batch_size as usize;
        if n < bs {
            return Err(LearnerError::Shape { what: "update buffer steps", found: n, expected: bs });
        }
        let bc = self.cfg.bc_strength;
        if bc > 0.0 && self.demos.is_none() {
            return Err(LearnerError::NoDemonstrations(bc));
        }
        let progress = self.progress();
        let sched = self.cfg.schedule;
        let lr = sched.at(self.cfg.learning_rate, self.cfg.learning_rate_end, progress);
        let eps = sched.at(self.cfg.epsilon, self.cfg.epsilon_end, progress);
        let beta = sched.at(self.cfg.beta, self.cfg.beta_end, progress);

        for s in segments {
            self.normalizer.update(&s.obs);
        }
        let (rows, mut stats) = self.prepare(segments);
        stats.learning_rate = lr;
        stats.epsilon = eps;
        stats.beta = beta;
        stats.steps = n;

        let gsde = self.cfg.exploration == ExplorationNoise::Gsde;
        // The unit of shuffling: a step, or with memory a whole sequence.
        let (units, per_minibatch) = match self.cfg.memory {
            Some(m) => (rows.sequences.len(), bs / m.sequence_length as usize),
            None => (n, bs),
        };
        let mut order: Vec<usize> = (0..units).collect();
        let per_epoch = units / per_minibatch;
        let knobs = Knobs { eps, beta, bc };
        let mut sums = Sums::default();
        'epochs: for _ in 0..self.cfg.epochs {
            order.shuffle(&mut self.rng);
            for mb in 0..per_epoch {
                let batch = self.minibatch(&rows, &order[mb * per_minibatch..(mb + 1) * per_minibatch]);
                let mut l = self.minibatch_loss(&rows, &batch, knobs)?;
                if self.cfg.kl_delta > 0.0 && l.kl > self.cfg.kl_delta {
                    stats.kl_stopped = true;
                    sums.measured(&l);
                    break 'epochs;
                }
                let loss_value = f64::from(l.loss.clone().into_scalar::<f32>());
                let backward = l.loss.clone().backward();
                let before = l.unrolled.take().map(|u| u.backward(&backward, &self.model));
                let mut grads = GradientsParams::from_grads(backward, &self.model);
                if let Some(before) = before {
                    nets::merge_grads(&mut grads, before, &self.params);
                }
                let guard = Guard {
                    params: &self.params,
                    max_grad_norm: self.cfg.max_grad_norm,
                    nonfinite: &mut self.counters.nonfinite,
                    max_nonfinite: self.cfg.max_nonfinite,
                };
                let Some(norm) =
                    guarded_step(&mut self.optim, lr, &mut self.model, grads, loss_value, guard)?
                else {
                    stats.nonfinite_skipped += 1;
                    continue;
                };
                self.counters.nonfinite.good();
                sums.measured(&l);
                sums.taken(&l, norm);
            }
        }
        if !nets::all_finite(&self.model) {
            return Err(LearnerError::NonFiniteWeights);
        }
        let log_std = (!gsde).then(|| values(self.model.log_std.val()));
        sums.write(&mut stats, log_std.as_deref());
        self.counters.env_steps += n as u64;
        self.counters.updates += 1;
        self.counters.policy_version += 1;
        Ok(stats)
    }

    /// The loss of one minibatch: clipped surrogate, value loss, entropy bonus and, with
    /// demonstrations, the behavioural-cloning term; and what is measured of it.
    fn minibatch_loss(
        &mut self,
        rows: &Rows,
        batch: &Minibatch,
        k: Knobs,
    ) -> Result<MinibatchLoss, LearnerError> {
        let (od, ad, ns, bs) = (self.obs_dim, self.act_dim, self.signals.len(), self.cfg.batch_size as usize);
        let (steps, size) = self.cfg.memory.map_or((1, 0), |m| (m.sequence_length as usize, m.size as usize));
        let idx = &batch.rows;
        let gather = |src: &[f32], w: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(idx.len() * w);
            for &i in idx {
                out.extend_from_slice(&src[i * w..(i + 1) * w]);
            }
            out
        };
        // The behavioural-cloning term's expert pairs go through the policy together with the
        // minibatch: one pass for both rows.
        let demo = match &self.demos {
            Some(demos) if k.bc > 0.0 => Some(demos.sample(&mut self.rng, &self.normalizer, bs, steps)?),
            _ => None,
        };
        let d = &self.device;
        let rows_mb = idx.len();
        let obs_rows = gather(&rows.obs, od);
        let obs = matrix(obs_rows.clone(), rows_mb, od, d);
        let act = matrix(gather(&rows.actions, ad), rows_mb, ad, d);
        let old_lp = matrix(gather(&rows.old_log_probs, ad), rows_mb, ad, d);
        let old_v = matrix(gather(&rows.old_values, ns), rows_mb, ns, d);
        let ret = matrix(gather(&rows.returns, ns), rows_mb, ns, d);
        let mut adv_rows = gather(&rows.advantages, 1);
        if self.cfg.advantage_normalization == AdvantageNormalization::Minibatch {
            normalize_sample(&mut adv_rows);
        }
        let adv = matrix(adv_rows, rows_mb, 1, d);

        let m = &self.model;
        // The minibatch's rows as the policy takes them (with memory: its sequences, padded),
        // then the expert rows.
        let (first, mut policy_in, mut memories) = match &batch.sequences {
            Some(seqs) => (seqs.obs.len() / od, seqs.obs.clone(), seqs.memories.clone()),
            None => (rows_mb, obs_rows, Vec::new()),
        };
        let demo_actions = demo.map(|(demo_obs, demo_actions)| {
            policy_in.extend_from_slice(&demo_obs);
            memories.resize(memories.len() + demo_obs.len() / od / steps * size, 0.0);
            demo_actions
        });
        let policy_rows = policy_in.len() / od;
        let hidden = m.policy.forward(matrix(policy_in, policy_rows, od, d), self.cfg.policy.activation);
        // With memory the LSTM's outputs are a leaf of this graph (see `lstm`).
        let (features, unrolled) = match &m.memory {
            Some(lstm) => {
                let u = lstm.unroll(hidden, steps, &memories);
                (u.h.clone(), Some(u))
            }
            None => (hidden, None),
        };
        let means = m.mean.forward(features.clone());
        let own = |t: Tensor<2>| match &batch.sequences {
            Some(seqs) => seqs.valid(t.narrow(0, 0, first)),
            None => t.narrow(0, 0, first),
        };
        let mean = own(means.clone());
        let log_std = m.row_log_std(self.cfg.exploration, own(features));
        let mut lp = nets::normal_log_prob(act, mean, log_std.clone());
        let mut old = old_lp;
        if self.cfg.ratio_clip == RatioClip::Joint {
            lp = lp.sum_dim(1);
            old = old.sum_dim(1);
        }
        let width = lp.dims()[1];
        let log_ratio = lp - old;
        let ratio = log_ratio.clone().exp();
        let adv_w = adv.expand([rows_mb, width]);
        let s1 = ratio.clone() * adv_w.clone();
        let s2 = ratio.clone().clamp(1.0 - k.eps, 1.0 + k.eps) * adv_w;
        let policy_loss = s1.min_pair(s2).mean().neg();

        let v = m.values.forward(m.critic.forward(obs, self.cfg.critic.activation));
        let err = (ret.clone() - v.clone()).powi_scalar(2);
        let value_loss = if self.cfg.value_clip {
            let clipped = old_v.clone() + (v - old_v).clamp(-k.eps, k.eps);
            err.max_pair((ret - clipped).powi_scalar(2)).mean()
        } else {
            err.mean()
        };
        // Mean over the rows of sum_j (log sigma_j + (1 + ln 2 pi) / 2).
        let entropy = log_std.sum_dim(1).mean().add_scalar(ad as f32 * (0.5 + 0.5 * LN_2PI));
        let gsde = self.cfg.exploration == ExplorationNoise::Gsde;
        let entropy_value = if gsde { f64::from(entropy.clone().into_scalar::<f32>()) } else { 0.0 };
        let mut loss = policy_loss.clone() + value_loss.clone().mul_scalar(self.cfg.value_coef)
            - entropy.mul_scalar(k.beta);
        // mean((mu(s_E) - a_E)^2) over the expert pairs.
        let bc_loss = demo_actions.map(|demo_actions| {
            let demo_rows = demo_actions.len() / ad;
            let l = (means.narrow(0, first, demo_rows) - matrix(demo_actions, demo_rows, ad, d))
                .powi_scalar(2)
                .mean();
            loss = loss.clone() + l.clone().mul_scalar(k.bc);
            l
        });

        let (r, lr_vals) = (values(ratio), values(log_ratio));
        let kl = r.iter().zip(&lr_vals).map(|(r, l)| f64::from((r - 1.0) - l)).sum::<f64>() / r.len() as f64;
        let clipfrac = r.iter().filter(|r| (**r - 1.0).abs() as f64 > k.eps).count() as f64 / r.len() as f64;
        Ok(MinibatchLoss {
            loss,
            policy_loss,
            value_loss,
            bc_loss,
            kl,
            clipfrac,
            entropy: entropy_value,
            unrolled,
        })
    }

    /// One minibatch of `picked` units (steps, or with memory sequences).
    fn minibatch(&self, rows: &Rows, picked: &[usize]) -> Minibatch {
        let Some(m) = self.cfg.memory else { return Minibatch { rows: picked.to_vec(), sequences: None } };
        let (steps, od) = (m.sequence_length as usize, self.obs_dim);
        let mut padded = PaddedSequences {
            steps,
            obs: vec![0.0; picked.len() * steps * od],
            memories: Vec::with_capacity(picked.len() * m.size as usize),
            lens: Vec::with_capacity(picked.len()),
        };
        let mut idx = Vec::with_capacity(picked.len() * steps);
        for (j, &q) in picked.iter().enumerate() {
            let s = &rows.sequences[q];
            idx.extend(s.row..s.row + s.len);
            padded.obs[j * steps * od..(j * steps + s.len) * od]
                .copy_from_slice(&rows.obs[s.row * od..(s.row + s.len) * od]);
            padded.memories.extend_from_slice(&s.memory);
            padded.lens.push(s.len);
        }
        Minibatch { rows: idx, sequences: Some(padded) }
    }

    /// The policy's means and log standard deviations on the buffer's normalised rows `obs`,
    /// with memory over its sequences (see [`Ppo::old_policy_on_sequences`]).
    fn policy_on_buffer(
        &self,
        plain: &PpoModel,
        segments: &[Segment],
        obs: &[f32],
    ) -> (Vec<f32>, Vec<f32>, Vec<Sequence>) {
        match self.cfg.memory {
            Some(memory) => self.old_policy_on_sequences(plain, segments, obs, memory),
            None => {
                let x = matrix(
                    obs.to_vec(),
                    obs.len() / self.obs_dim,
                    self.obs_dim,
                    &self.device.clone().inner(),
                );
                let (mean, log_std) = plain.policy_forward(&self.cfg, x, None);
                (values(mean), values(log_std), Vec::new())
            }
        }
    }

    /// The log-density of every step's action in `segments` under the current policy, summed
    /// over action dimensions, as an update evaluates them before its first step (with memory:
    /// every sequence from the memory it starts from), for comparing with what actors computed.
    pub fn buffer_log_probs(&self, segments: &[Segment]) -> Result<Vec<f32>, LearnerError> {
        for s in segments {
            self.check_segment(s)?;
        }
        let mut raw = Vec::new();
        let mut actions = Vec::new();
        for s in segments {
            raw.extend_from_slice(&s.obs);
            actions.extend_from_slice(&s.actions);
        }
        let mut obs = Vec::new();
        self.normalizer.normalize_into(&raw, &mut obs);
        let (mean, log_std, _) = self.policy_on_buffer(&self.model.valid(), segments, &obs);
        let per_action = log_densities(&actions, &mean, &log_std);
        Ok(per_action.chunks(self.act_dim).map(|c| c.iter().sum()).collect())
    }

    /// The buffer cut into sequences (see [`crate::config::MemoryConfig::sequence_length`]),
    /// each starting from the memory its environment had there under the pre-update policy: a
    /// segment's first from the memory it came with, one after an episode end from zeros, any
    /// other from where the one before it ended. The pass runs round by round, the r-th
    /// sequence of every segment together. Returns the policy's means and log standard
    /// deviations for every row, and the sequences.
    fn old_policy_on_sequences(
        &self,
        plain: &PpoModel,
        segments: &[Segment],
        obs: &[f32],
        memory: MemoryConfig,
    ) -> (Vec<f32>, Vec<f32>, Vec<Sequence>) {
        let (od, steps, size) = (self.obs_dim, memory.sequence_length as usize, memory.size as usize);
        let units = memory.units();
        let n = obs.len() / od;
        let mut sequences: Vec<Sequence> = Vec::new();
        let mut chains: Vec<Vec<usize>> = Vec::with_capacity(segments.len());
        let mut row = 0;
        for s in segments {
            let mut chain = Vec::new();
            let mut t = 0;
            while t < s.steps() {
                let start = t;
                loop {
                    let done = s.flags[t] != 0;
                    t += 1;
                    if done || t - start == steps || t == s.steps() {
                        break;
                    }
                }
                let memory = if start == 0 {
                    s.memory.clone()
                } else if s.flags[start - 1] != 0 {
                    vec![0.0; size]
                } else {
                    Vec::new() // where the sequence before it ends, below
                };
                chain.push(sequences.len());
                sequences.push(Sequence { row: row + start, len: t - start, memory });
            }
            row += s.steps();
            chains.push(chain);
        }
        let base = self.device.clone().inner();
        let lstm = plain.memory.as_ref().expect("a policy with memory has its LSTM");
        let mut features = vec![0.0f32; n * units];
        let rounds = chains.iter().map(Vec::len).max().unwrap_or(0);
        for r in 0..rounds {
            let batch: Vec<(usize, usize)> =
                chains.iter().enumerate().filter_map(|(c, chain)| chain.get(r).map(|&q| (c, q))).collect();
            let mut x = vec![0.0f32; batch.len() * steps * od];
            let mut starts = Vec::with_capacity(batch.len() * size);
            for (j, &(_, q)) in batch.iter().enumerate() {
                let s = &sequences[q];
                x[j * steps * od..(j * steps + s.len) * od]
                    .copy_from_slice(&obs[s.row * od..(s.row + s.len) * od]);
                starts.extend_from_slice(&s.memory);
            }
            let hidden =
                plain.policy.forward(matrix(x, batch.len() * steps, od, &base), self.cfg.policy.activation);
            let (out, last) = lstm.run(hidden, steps, &starts);
            for (j, &(c, q)) in batch.iter().enumerate() {
                let (at, len) = (sequences[q].row, sequences[q].len);
                features[at * units..(at + len) * units]
                    .copy_from_slice(&out[j * steps * units..(j * steps + len) * units]);
                // Only a sequence cut at full length is followed by one that goes on from it.
                if let Some(&next) = chains[c].get(r + 1)
                    && sequences[next].memory.is_empty()
                {
                    sequences[next].memory = last[j * size..(j + 1) * size].to_vec();
                }
            }
        }
        let f = matrix(features, n, units, &base);
        let mean = values(plain.mean.forward(f.clone()));
        let log_std = values(plain.row_log_std(self.cfg.exploration, f));
        (mean, log_std, sequences)
    }

    /// Normalised rows, old log-probs and values, and GAE targets, with the buffer statistics.
    fn prepare(&self, segments: &[Segment]) -> (Rows, PpoStats) {
        let (od, ad, ns) = (self.obs_dim, self.act_dim, self.signals.len());
        let n: usize = segments.iter().map(Segment::steps).sum();
        let mut raw = Vec::with_capacity(n * od);
        let mut boot_raw = Vec::new();
        for s in segments {
            raw.extend_from_slice(&s.obs);
            boot_raw.extend_from_slice(&s.final_obs);
            boot_raw.extend_from_slice(&s.next_obs);
        }
        let mut obs = Vec::new();
        self.normalizer.normalize_into(&raw, &mut obs);
        let mut boot = Vec::new();
        self.normalizer.normalize_into(&boot_raw, &mut boot);
        let nb = boot.len() / od;

        let plain = self.model.valid();
        let base = self.device.clone().inner();
        let x = matrix(obs.clone(), n, od, &base);
        let (mean, log_std, sequences) = self.policy_on_buffer(&plain, segments, &obs);
        let old_values = values(plain.values.forward(plain.critic.forward(x, self.cfg.critic.activation)));
        let boot_values = values(
            plain
                .values
                .forward(plain.critic.forward(matrix(boot, nb, od, &base), self.cfg.critic.activation)),
        );
        let mut actions = Vec::with_capacity(n * ad);
        for s in segments {
            actions.extend_from_slice(&s.actions);
        }
        let old_log_probs = log_densities(&actions, &mean, &log_std);

        let mut returns = vec![0.0f32; n * ns];
        let mut adv_sum = vec![0.0f32; n];
        let mut stats = PpoStats::default();
        for (k, sig) in self.signals.iter().enumerate() {
            let (mut start, mut boot_at) = (0usize, 0usize);
            let (mut adv_k, mut ret_k) = (vec![0.0f32; n], vec![0.0f32; n]);
            for s in segments {
                let len = s.steps();
                let rewards: Vec<f32> = (0..len).map(|t| s.rewards[t * ns + k]).collect();
                let vals: Vec<f32> = (start..start + len).map(|t| old_values[t * ns + k]).collect();
                let dones = s.final_obs.len() / od;
                let final_values: Vec<f32> =
                    (boot_at..boot_at + dones).map(|b| boot_values[b * ns + k]).collect();
                let end_value = boot_values[(boot_at + dones) * ns + k];
                boot_at += dones + 1;
                let input = GaeInput {
                    rewards: &rewards,
                    values: &vals,
                    flags: &s.flags,
                    final_values: &final_values,
                    end_value,
                    bootstrap_terminals: sig.bootstrap_terminals,
                };
                gae(
                    &input,
                    sig.gamma as f32,
                    self.cfg.lambda as f32,
                    &mut adv_k[start..start + len],
                    &mut ret_k[start..start + len],
                );
                start += len;
            }
            let vals: Vec<f32> = (0..n).map(|t| old_values[t * ns + k]).collect();
            stats.explained_variance.push((sig.name.clone(), explained_variance(&vals, &ret_k)));
            stats
                .returns
                .push((sig.name.clone(), ret_k.iter().map(|&r| f64::from(r)).sum::<f64>() / n as f64));
            for t in 0..n {
                returns[t * ns + k] = ret_k[t];
                adv_sum[t] += adv_k[t] / ns as f32;
            }
        }
        // Normalised once over the whole buffer (ML-Agents).
        let mean_a = adv_sum.iter().map(|&a| f64::from(a)).sum::<f64>() / n as f64;
        let var_a = adv_sum.iter().map(|&a| (f64::from(a) - mean_a).powi(2)).sum::<f64>() / n as f64;
        let std_a = var_a.sqrt() + 1e-8;
        let advantages = adv_sum.iter().map(|&a| ((f64::from(a) - mean_a) / std_a) as f32).collect();
        (Rows { obs, actions, old_log_probs, old_values, returns, advantages, sequences }, stats)
    }

    /// The current policy as a protocol snapshot (refused when the weights are not finite).
    pub fn snapshot(&self) -> Result<PolicySnapshot, LearnerError> {
        if !nets::all_finite(&self.model) {
            return Err(LearnerError::NonFiniteWeights);
        }
        let m = &self.model;
        let mut weights = Vec::new();
        for l in &m.policy.layers {
            nets::layer_values(l, &mut weights);
        }
        if let Some(lstm) = &m.memory {
            lstm.weight_values(&mut weights);
        }
        nets::layer_values(&m.mean, &mut weights);
        Ok(PolicySnapshot {
            version: self.counters.policy_version,
            obs_dim: self.obs_dim as u32,
            act_dim: self.act_dim as u32,
            hidden: self.cfg.policy.hidden.clone(),
            activation: self.cfg.policy.activation,
            memory: self.cfg.memory.map(|m| Memory { size: m.size }),
            head: match self.cfg.exploration {
                ExplorationNoise::Gaussian => Head::Gaussian,
                ExplorationNoise::Gsde => {
                    Head::StateDependent { resample_every: self.cfg.gsde_resample_every, squashed: false }
                }
            },
            obs_mean: Floats(self.normalizer.mean()),
            obs_std: Floats(self.normalizer.std()),
            obs_clip: self.normalizer.clip(),
            weights: Floats(weights),
            log_std: Floats(values(m.log_std.val())),
        })
    }

    /// The burn forward pass of the policy mean on raw observations (normalised here), for
    /// comparing with the snapshot's pure-Rust pass. With memory the rows are one sequence from
    /// a zero memory (see [`Ppo::mean_actions_from`]).
    pub fn mean_actions(&self, raw_obs: &[f32]) -> Vec<f32> {
        let zero = vec![0.0; self.cfg.memory.map_or(0, |m| m.size as usize)];
        self.mean_actions_from(raw_obs, &zero).0
    }

    /// [`Ppo::mean_actions`] for a policy with memory: the rows are one sequence of steps from
    /// `memory`; returns the means and the memory after the last row (empty without memory).
    pub fn mean_actions_from(&self, raw_obs: &[f32], memory: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let n = raw_obs.len() / self.obs_dim;
        let plain = self.model.valid();
        let base = self.device.clone().inner();
        let x = self.normalised(raw_obs, &base);
        let hidden = plain.policy.forward(x, self.cfg.policy.activation);
        let (features, last) = match &plain.memory {
            Some(lstm) => {
                let (f, last) = lstm.run(hidden, n, memory);
                (matrix(f, n, lstm.units(), &base), last)
            }
            None => (hidden, Vec::new()),
        };
        (values(plain.mean.forward(features)), last)
    }

    fn normalised(&self, raw_obs: &[f32], device: &Device) -> Tensor<2> {
        let mut obs = Vec::new();
        self.normalizer.normalize_into(raw_obs, &mut obs);
        matrix(obs, raw_obs.len() / self.obs_dim, self.obs_dim, device)
    }

    /// The burn log-density of each row of `actions` (summed over action dimensions) given raw
    /// observations, for comparing with the snapshot's; with memory the rows are one sequence
    /// from a zero memory.
    pub fn log_probs(&self, raw_obs: &[f32], actions: &[f32]) -> Vec<f32> {
        let n = raw_obs.len() / self.obs_dim;
        let plain = self.model.valid();
        let base = self.device.clone().inner();
        let zero = vec![0.0; self.cfg.memory.map_or(0, |m| m.size as usize)];
        let sequences = self.cfg.memory.map(|_| (n, zero.as_slice()));
        let (mean, log_std) = plain.policy_forward(&self.cfg, self.normalised(raw_obs, &base), sequences);
        let a = matrix(actions.to_vec(), n, self.act_dim, &base);
        values(nets::normal_log_prob(a, mean, log_std).sum_dim(1))
    }

    /// Everything needed to continue: weights, optimiser, normaliser, counters, RNG, config.
    pub fn checkpoint(&self) -> Result<Checkpoint, LearnerError> {
        if !nets::all_finite(&self.model) {
            return Err(LearnerError::NonFiniteWeights);
        }
        let st = PpoState {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            signals: self.signals.clone(),
            normalizer: self.normalizer.clone(),
            counters: self.counters,
            rng: self.rng.clone(),
        };
        Ok(Checkpoint {
            updates: self.counters.updates,
            config: toml::to_string(&self.cfg).expect("config serialises"),
            sections: vec![
                ("model".into(), state::module_bytes(self.model.clone())?),
                ("optimizer".into(), state::optimizer_bytes(&self.optim)?),
                ("state".into(), state::encode(&st)),
            ],
        })
    }

    /// A learner continuing from `ck`. `cfg` is the run's config: its network shapes and sizes
    /// must be the checkpoint's; schedules and other values may change.
    pub fn resume(
        cfg: PpoConfig,
        obs_dim: usize,
        act_dim: usize,
        signals: Vec<Signal>,
        ck: &Checkpoint,
    ) -> Result<Self, LearnerError> {
        let saved: PpoConfig = state::saved_config(ck)?;
        let st: PpoState = state::decode(ck.section("state")?, "state")?;
        state::same("observation size", st.obs_dim, obs_dim)?;
        state::same("action size", st.act_dim, act_dim)?;
        let names = |s: &[Signal]| s.iter().map(|s| s.name.clone()).collect::<Vec<_>>().join("+");
        state::same("reward signals", names(&st.signals), names(&signals))?;
        state::same("policy network", format!("{:?}", saved.policy), format!("{:?}", cfg.policy))?;
        state::same("critic network", format!("{:?}", saved.critic), format!("{:?}", cfg.critic))?;
        state::same("exploration", format!("{:?}", saved.exploration), format!("{:?}", cfg.exploration))?;
        state::same("policy memory", format!("{:?}", saved.memory), format!("{:?}", cfg.memory))?;
        let mut ppo = Self::new(cfg, obs_dim, act_dim, signals, 0)?;
        ppo.model = state::load_module(ppo.model, ck.section("model")?)?;
        ppo.optim = state::load_optimizer(adam(&ppo.cfg), ck.section("optimizer")?)?;
        ppo.params = nets::float_params(&ppo.model);
        ppo.normalizer = st.normalizer;
        ppo.counters = st.counters;
        ppo.rng = st.rng;
        Ok(ppo)
    }
}

/// ln N(a; m, exp(ls)^2) element by element.
fn log_densities(actions: &[f32], mean: &[f32], log_std: &[f32]) -> Vec<f32> {
    actions
        .iter()
        .zip(mean)
        .zip(log_std)
        .map(|((a, m), ls)| {
            let z = (a - m) / ls.exp();
            -0.5 * z * z - ls - 0.5 * LN_2PI
        })
        .collect()
}

fn adam(cfg: &PpoConfig) -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(cfg.adam_epsilon as f32).init()
}

/// 1 - Var(y - v) / Var(y); NaN when the targets do not vary.
pub fn explained_variance(v: &[f32], y: &[f32]) -> f64 {
    let n = y.len() as f64;
    let mean = |x: &mut dyn Iterator<Item = f64>| x.sum::<f64>() / n;
    let my = mean(&mut y.iter().map(|&a| f64::from(a)));
    let vy = mean(&mut y.iter().map(|&a| (f64::from(a) - my).powi(2)));
    let md = mean(&mut y.iter().zip(v).map(|(a, b)| f64::from(a - b)));
    let vd = mean(&mut y.iter().zip(v).map(|(a, b)| (f64::from(a - b) - md).powi(2)));
    if vy == 0.0 { f64::NAN } else { 1.0 - vd / vy }
}

/// Shifts and scales `x` to zero mean and unit sample standard deviation (as `torch.std`,
/// plus 1e-8); fewer than two values are left as they are.
fn normalize_sample(x: &mut [f32]) {
    if x.len() < 2 {
        return;
    }
    let n = x.len() as f64;
    let mean = x.iter().map(|&a| f64::from(a)).sum::<f64>() / n;
    let var = x.iter().map(|&a| (f64::from(a) - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let std = var.sqrt() + 1e-8;
    for a in x.iter_mut() {
        *a = ((f64::from(*a) - mean) / std) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_minibatch_is_normalised_with_its_sample_deviation_and_one_row_is_left_alone() {
        let mut x = [1.0f32, 2.0, 3.0, 4.0];
        normalize_sample(&mut x);
        // mean 2.5, sample std sqrt(5/3)
        let s = (5.0f64 / 3.0).sqrt();
        for (a, b) in x.iter().zip([-1.5, -0.5, 0.5, 1.5]) {
            assert!((f64::from(*a) - b / s).abs() < 1e-6, "{x:?}");
        }
        let mut one = [7.0f32];
        normalize_sample(&mut one);
        assert_eq!(one, [7.0]);
    }
}
