//! Soft actor-critic: twin Q networks (batched as one, `twin_q`) with Polyak-averaged targets, a
//! tanh-squashed Gaussian actor with a state-dependent log-std (an output layer, or gSDE's noise
//! from the features) and the log-det correction, automatic entropy tuning towards -|A|, uniform
//! random actions during warm-up (CleanRL / SB3 semantics).

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use mag_protocol::checkpoint::Checkpoint;
use mag_protocol::floats::Floats;
use mag_protocol::snapshot::{Head, PolicySnapshot, SDE_VARIANCE_EPS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{ExplorationNoise, SacConfig};
use crate::error::LearnerError;
use crate::guarded_step::{Guard, guarded_step};
use crate::nets::{self, LN_2PI, Mlp};
use crate::nonfinite::NonFinite;
use crate::normalizer::Normalizer;
use crate::replay::Replay;
use crate::state;
use crate::tensors::{matrix, values};
use crate::twin_q::TwinQ;

/// Keeps log(1 - tanh(u)^2) finite at saturation.
const SQUASH_EPS: f32 = 1e-6;

#[derive(Module, Debug)]
pub struct SacActor {
    pub body: Mlp,
    pub mean: Linear,
    /// The log-std output layer (Gaussian exploration).
    pub log_std: Option<Linear>,
    /// gSDE's log-std matrix `[features][actions]`, row-major.
    pub sde_log_std: Option<Param<Tensor<1>>>,
}

#[derive(Module, Debug)]
pub struct Temperature {
    pub log_alpha: Param<Tensor<1>>,
}

/// Both critics' values `[2, B, 1]` of observations and actions.
fn twin_q(critics: &TwinQ, obs: Tensor<2>, act: Tensor<2>, cfg: &SacConfig) -> Tensor<3> {
    critics.forward(Tensor::cat(vec![obs, act], 1), cfg.critic.activation)
}

impl SacActor {
    /// Squashed action and its log-probability `[B, 1]` for standard-normal noise `eps`: `[B, A]`
    /// with a log-std layer, one `[features * A]` matrix for the whole batch with gSDE.
    fn sample(&self, obs: Tensor<2>, eps: Tensor<2>, cfg: &SacConfig) -> (Tensor<2>, Tensor<2>) {
        let h = self.body.forward(obs, cfg.actor.activation);
        let mean = self.mean.forward(h.clone());
        let (z, log_std, u) = match (&self.log_std, &self.sde_log_std) {
            (Some(layer), _) => {
                let (lo, hi) = (cfg.log_std_min, cfg.log_std_max);
                let log_std =
                    layer.forward(h).tanh().add_scalar(1.0).mul_scalar(0.5 * (hi - lo)).add_scalar(lo);
                let u = mean + log_std.clone().exp() * eps.clone();
                (eps, log_std, u)
            }
            (None, Some(sde)) => {
                // noise = phi (exp(log_std) * eps), phi without gradient (SB3's default); its
                // marginal's variance phi^2 exp(2 log_std) + eps.
                let [_, latent] = h.dims();
                let ad = mean.dims()[1];
                let phi = h.detach();
                let ls = sde.val();
                let w = (ls.clone().exp() * eps.reshape([latent * ad])).reshape([latent, ad]);
                let noise = phi.clone().matmul(w);
                let var = phi.powi_scalar(2).matmul(ls.mul_scalar(2.0).exp().reshape([latent, ad]));
                let log_std = var.add_scalar(SDE_VARIANCE_EPS).log().mul_scalar(0.5);
                let z = noise.clone() / log_std.clone().exp();
                (z, log_std, mean + noise)
            }
            (None, None) => unreachable!("an actor has a log-std layer or a gSDE matrix"),
        };
        let a = u.tanh();
        let gauss = z.powi_scalar(2).mul_scalar(-0.5) - log_std - 0.5 * LN_2PI;
        let correction = a.clone().powi_scalar(2).neg().add_scalar(1.0 + SQUASH_EPS).log();
        (a, (gauss - correction).sum_dim(1))
    }
}

/// What one gradient update did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SacStats {
    pub q_loss: f64,
    pub actor_loss: f64,
    pub alpha: f64,
    pub alpha_loss: f64,
    /// Mean -log pi of the actor's actions.
    pub entropy: f64,
    pub q_mean: f64,
    pub nonfinite_skipped: u32,
}

impl SacStats {
    /// The statistics under their usual names, for metrics files and monitors.
    pub fn metrics(&self) -> Vec<(String, f64)> {
        vec![
            ("q_loss".to_string(), self.q_loss),
            ("actor_loss".into(), self.actor_loss),
            ("alpha".into(), self.alpha),
            ("alpha_loss".into(), self.alpha_loss),
            ("entropy".into(), self.entropy),
            ("q_mean".into(), self.q_mean),
            ("nonfinite_skipped".into(), f64::from(self.nonfinite_skipped)),
        ]
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SacCounters {
    pub env_steps: u64,
    pub updates: u64,
    pub policy_version: u64,
    pub nonfinite: NonFinite,
}

#[derive(Serialize, Deserialize)]
struct SacState {
    obs_dim: usize,
    act_dim: usize,
    normalizer: Normalizer,
    replay: Replay,
    counters: SacCounters,
    rng: ChaCha8Rng,
}

pub struct Sac {
    cfg: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    device: Device,
    actor: SacActor,
    critics: TwinQ,
    targets: TwinQ,
    temperature: Temperature,
    actor_optim: ModuleOptimizer,
    q_optim: ModuleOptimizer,
    alpha_optim: ModuleOptimizer,
    actor_params: Vec<(burn::module::ParamId, usize)>,
    q_params: Vec<(burn::module::ParamId, usize)>,
    normalizer: Normalizer,
    replay: Replay,
    counters: SacCounters,
    rng: ChaCha8Rng,
}

impl Sac {
    pub fn new(cfg: SacConfig, obs_dim: usize, act_dim: usize, seed: u64) -> Result<Self, LearnerError> {
        cfg.validate("sac")?;
        let ((actor, critics, temperature), device) = nets::seeded(seed, |device| {
            let body = Mlp::new(obs_dim, &cfg.actor, device);
            let w = body.out_dim();
            let gsde = cfg.exploration == ExplorationNoise::Gsde;
            let actor = SacActor {
                body,
                mean: nets::linear(w, act_dim, cfg.actor.init, 1.0, device),
                log_std: (!gsde).then(|| nets::linear(w, act_dim, cfg.actor.init, 1.0, device)),
                sde_log_std: gsde
                    .then(|| Param::from_tensor(Tensor::full([w * act_dim], cfg.gsde_init_log_std, device))),
            };
            // The actor's parameters are drawn first, the critics' after.
            let actor = nets::materialized(actor);
            let critics = TwinQ::new(obs_dim + act_dim, &cfg.critic, device);
            let log_alpha = Param::from_tensor(Tensor::full([1], cfg.init_alpha.ln() as f32, device));
            (actor, critics, Temperature { log_alpha })
        });
        let adam = |eps: f64| AdamConfig::new().with_epsilon(eps as f32).init();
        Ok(Self {
            targets: critics.valid(),
            actor_params: nets::float_params(&actor),
            q_params: nets::float_params(&critics),
            actor_optim: adam(cfg.adam_epsilon),
            q_optim: adam(cfg.adam_epsilon),
            alpha_optim: adam(cfg.adam_epsilon),
            normalizer: Normalizer::new(obs_dim, cfg.obs_clip, cfg.normalize),
            replay: Replay::new(cfg.buffer_size as usize, obs_dim, act_dim),
            counters: SacCounters::default(),
            rng: ChaCha8Rng::seed_from_u64(mag_protocol::seeds::sac(seed)),
            actor,
            critics,
            temperature,
            device,
            obs_dim,
            act_dim,
            cfg,
        })
    }

    pub fn config(&self) -> &SacConfig {
        &self.cfg
    }

    /// Makes the policy version at least `version` (see `Ppo::raise_policy_version`).
    pub fn raise_policy_version(&mut self, version: u64) {
        self.counters.policy_version = self.counters.policy_version.max(version);
    }

    pub fn counters(&self) -> SacCounters {
        self.counters
    }

    /// True while actions should be uniform random (warm-up).
    pub fn warming_up(&self) -> bool {
        self.counters.env_steps < self.cfg.warmup_steps
    }

    /// Takes one transition into the replay buffer and the normaliser.
    pub fn observe(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        terminal: bool,
        next_obs: &[f32],
    ) -> Result<(), LearnerError> {
        for (what, found, expected) in [
            ("transition obs", obs.len(), self.obs_dim),
            ("transition action", action.len(), self.act_dim),
            ("transition next_obs", next_obs.len(), self.obs_dim),
        ] {
            if found != expected {
                return Err(LearnerError::Shape { what, found, expected });
            }
        }
        self.normalizer.update(obs);
        self.replay.push(obs, action, reward, terminal, next_obs);
        self.counters.env_steps += 1;
        Ok(())
    }

    /// Gradient updates due after the last observed step (0 during warm-up).
    pub fn updates_due(&self) -> u32 {
        let on_beat = self.counters.env_steps.is_multiple_of(u64::from(self.cfg.update_every));
        if self.warming_up() || self.replay.len() < self.cfg.batch_size as usize || !on_beat {
            0
        } else {
            self.cfg.updates_per_step
        }
    }

    fn normals(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.rng.sample::<f32, _>(rand_distr::StandardNormal)).collect()
    }

    /// One gradient update of critics, actor and temperature on a uniform minibatch.
    pub fn update(&mut self) -> Result<SacStats, LearnerError> {
        let (bs, od, ad) = (self.cfg.batch_size as usize, self.obs_dim, self.act_dim);
        let len = self.replay.len();
        if len < bs {
            return Err(LearnerError::Shape { what: "replay transitions", found: len, expected: bs });
        }
        let indices: Vec<usize> = (0..bs).map(|_| self.rng.random_range(0..len)).collect();
        // gSDE: one noise matrix per gradient step, for the target's actions and the actor's
        // alike (SB3 resets the noise once per step).
        let (eps_next, eps, rows) = match self.cfg.exploration {
            ExplorationNoise::Gaussian => (self.normals(bs * ad), self.normals(bs * ad), bs),
            ExplorationNoise::Gsde => {
                let e = self.normals(self.actor.body.out_dim() * ad);
                (e.clone(), e, self.actor.body.out_dim())
            }
        };
        let b = self.replay.gather(&indices);
        let (mut obs_n, mut next_n) = (Vec::new(), Vec::new());
        self.normalizer.normalize_into(&b.obs, &mut obs_n);
        self.normalizer.normalize_into(&b.next_obs, &mut next_n);
        let cfg = &self.cfg;
        let mut stats = SacStats::default();
        let alpha = values(self.temperature.log_alpha.val())[0].exp();
        stats.alpha = f64::from(alpha);

        // Soft Bellman target from the target critics, without gradients.
        let base = self.device.clone().inner();
        let plain_actor = self.actor.valid();
        let next = matrix(next_n, bs, od, &base);
        let (a_next, logp_next) = plain_actor.sample(next.clone(), matrix(eps_next, rows, ad, &base), cfg);
        let q_next = values(TwinQ::min(twin_q(&self.targets, next, a_next, cfg)));
        let logp_next = values(logp_next);
        let y: Vec<f32> = (0..bs)
            .map(|i| {
                b.rewards[i] + cfg.gamma as f32 * (1.0 - b.terminals[i]) * (q_next[i] - alpha * logp_next[i])
            })
            .collect();

        let d = &self.device;
        let obs = matrix(obs_n, bs, od, d);
        let act = matrix(b.actions, bs, ad, d);
        let y = matrix(y, bs, 1, d);
        let q = twin_q(&self.critics, obs.clone(), act, cfg);
        stats.q_mean = f64::from(TwinQ::first(q.clone()).mean().into_scalar::<f32>());
        // The sum of both networks' mean squared errors.
        let q_loss = (q - y.unsqueeze_dim::<3>(0)).powi_scalar(2).mean().mul_scalar(2.0);
        let q_loss_v = f64::from(q_loss.clone().into_scalar::<f32>());
        let grads = GradientsParams::from_grads(q_loss.backward(), &self.critics);
        let guard = Guard {
            params: &self.q_params,
            max_grad_norm: 0.0,
            nonfinite: &mut self.counters.nonfinite,
            max_nonfinite: cfg.max_nonfinite,
        };
        if guarded_step(&mut self.q_optim, cfg.q_learning_rate, &mut self.critics, grads, q_loss_v, guard)?
            .is_none()
        {
            stats.nonfinite_skipped += 1;
            return Ok(stats);
        }
        stats.q_loss = q_loss_v;

        // Actor: maximise min Q - alpha log pi through frozen critics.
        let cfg = &self.cfg;
        let (a_pi, logp) = self.actor.sample(obs.clone(), matrix(eps, rows, ad, d), cfg);
        let frozen = self.critics.clone().no_grad();
        let q_pi = TwinQ::min(twin_q(&frozen, obs, a_pi, cfg));
        let actor_loss = (logp.clone().mul_scalar(alpha) - q_pi).mean();
        let actor_loss_v = f64::from(actor_loss.clone().into_scalar::<f32>());
        let mean_logp = f64::from(logp.mean().into_scalar::<f32>());
        let mut grads = actor_loss.backward();
        let grads = GradientsParams::from_module(&mut grads, &self.actor);
        let guard = Guard {
            params: &self.actor_params,
            max_grad_norm: 0.0,
            nonfinite: &mut self.counters.nonfinite,
            max_nonfinite: cfg.max_nonfinite,
        };
        if guarded_step(
            &mut self.actor_optim,
            cfg.learning_rate,
            &mut self.actor,
            grads,
            actor_loss_v,
            guard,
        )?
        .is_none()
        {
            stats.nonfinite_skipped += 1;
            return Ok(stats);
        }
        stats.actor_loss = actor_loss_v;
        stats.entropy = -mean_logp;

        if cfg.autotune {
            let target = cfg.target_entropy_scale * ad as f64;
            let scale = -(mean_logp + target) as f32;
            let alpha_loss = self.temperature.log_alpha.val().mul_scalar(scale).sum();
            stats.alpha_loss = f64::from(alpha_loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(alpha_loss.backward(), &self.temperature);
            self.temperature = self.alpha_optim.step(cfg.learning_rate, self.temperature.clone(), grads);
        }

        let tau = cfg.tau as f32;
        self.targets.polyak(&self.critics, tau);
        self.counters.nonfinite.good();
        self.counters.updates += 1;
        self.counters.policy_version += 1;
        Ok(stats)
    }

    /// The actor as a protocol snapshot with a squashed head: mean and log-std in one output
    /// layer, or with gSDE the mean layer and the log-std matrix.
    pub fn snapshot(&self) -> Result<PolicySnapshot, LearnerError> {
        if !nets::all_finite(&self.actor) {
            return Err(LearnerError::NonFiniteWeights);
        }
        let mut weights = Vec::new();
        for l in &self.actor.body.layers {
            nets::layer_values(l, &mut weights);
        }
        let ad = self.act_dim;
        let (head, log_std) = match (&self.actor.log_std, &self.actor.sde_log_std) {
            (Some(layer), _) => {
                // Output layer [inputs][2 * act_dim]: each row is the mean row then the log-std row.
                let (mut m, mut s) = (Vec::new(), Vec::new());
                nets::layer_values(&self.actor.mean, &mut m);
                nets::layer_values(layer, &mut s);
                for r in 0..=self.actor.body.out_dim() {
                    // Row `inputs` is the bias.
                    weights.extend_from_slice(&m[r * ad..(r + 1) * ad]);
                    weights.extend_from_slice(&s[r * ad..(r + 1) * ad]);
                }
                let head =
                    Head::Squashed { log_std_min: self.cfg.log_std_min, log_std_max: self.cfg.log_std_max };
                (head, Vec::new())
            }
            (None, Some(sde)) => {
                nets::layer_values(&self.actor.mean, &mut weights);
                let head =
                    Head::StateDependent { resample_every: self.cfg.gsde_resample_every, squashed: true };
                (head, values(sde.val()))
            }
            (None, None) => unreachable!("an actor has a log-std layer or a gSDE matrix"),
        };
        Ok(PolicySnapshot {
            version: self.counters.policy_version,
            obs_dim: self.obs_dim as u32,
            act_dim: ad as u32,
            hidden: self.cfg.actor.hidden.clone(),
            activation: self.cfg.actor.activation,
            memory: None,
            head,
            obs_mean: Floats(self.normalizer.mean()),
            obs_std: Floats(self.normalizer.std()),
            obs_clip: self.normalizer.clip(),
            weights: Floats(weights),
            log_std: Floats(log_std),
        })
    }

    /// The burn forward pass of the deterministic action tanh(mean) on raw observations.
    pub fn mean_actions(&self, raw_obs: &[f32]) -> Vec<f32> {
        let n = raw_obs.len() / self.obs_dim;
        let mut obs = Vec::new();
        self.normalizer.normalize_into(raw_obs, &mut obs);
        let plain = self.actor.valid();
        let x = matrix(obs, n, self.obs_dim, &self.device.clone().inner());
        values(plain.mean.forward(plain.body.forward(x, self.cfg.actor.activation)).tanh())
    }

    pub fn checkpoint(&self) -> Result<Checkpoint, LearnerError> {
        if !nets::all_finite(&self.actor) || !nets::all_finite(&self.critics) {
            return Err(LearnerError::NonFiniteWeights);
        }
        let st = SacState {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            normalizer: self.normalizer.clone(),
            replay: self.replay.clone(),
            counters: self.counters,
            rng: self.rng.clone(),
        };
        Ok(Checkpoint {
            updates: self.counters.updates,
            config: toml::to_string(&self.cfg).expect("config serialises"),
            sections: vec![
                ("actor".into(), state::module_bytes(self.actor.clone())?),
                ("twin_critics".into(), state::module_bytes(self.critics.clone())?),
                ("twin_targets".into(), state::module_bytes(self.targets.clone())?),
                ("temperature".into(), state::module_bytes(self.temperature.clone())?),
                ("actor_optimizer".into(), state::optimizer_bytes(&self.actor_optim)?),
                ("q_optimizer".into(), state::optimizer_bytes(&self.q_optim)?),
                ("alpha_optimizer".into(), state::optimizer_bytes(&self.alpha_optim)?),
                ("state".into(), state::encode(&st)),
            ],
        })
    }

    pub fn resume(
        cfg: SacConfig,
        obs_dim: usize,
        act_dim: usize,
        ck: &Checkpoint,
    ) -> Result<Self, LearnerError> {
        let saved: SacConfig = state::saved_config(ck)?;
        let st: SacState = state::decode(ck.section("state")?, "state")?;
        state::same("observation size", st.obs_dim, obs_dim)?;
        state::same("action size", st.act_dim, act_dim)?;
        state::same("actor network", format!("{:?}", saved.actor), format!("{:?}", cfg.actor))?;
        state::same("critic network", format!("{:?}", saved.critic), format!("{:?}", cfg.critic))?;
        state::same("exploration", format!("{:?}", saved.exploration), format!("{:?}", cfg.exploration))?;
        state::same("replay capacity", saved.buffer_size, cfg.buffer_size)?;
        let mut sac = Self::new(cfg, obs_dim, act_dim, 0)?;
        sac.actor = state::load_module(sac.actor, ck.section("actor")?)?;
        sac.critics = state::load_module(sac.critics, ck.section("twin_critics")?)?;
        sac.targets = state::load_module(sac.targets, ck.section("twin_targets")?)?;
        sac.temperature = state::load_module(sac.temperature, ck.section("temperature")?)?;
        sac.actor_optim = state::load_optimizer(sac.actor_optim, ck.section("actor_optimizer")?)?;
        sac.q_optim = state::load_optimizer(sac.q_optim, ck.section("q_optimizer")?)?;
        sac.alpha_optim = state::load_optimizer(sac.alpha_optim, ck.section("alpha_optimizer")?)?;
        sac.actor_params = nets::float_params(&sac.actor);
        sac.q_params = nets::float_params(&sac.critics);
        sac.normalizer = st.normalizer;
        sac.replay = st.replay;
        sac.counters = st.counters;
        sac.rng = st.rng;
        Ok(sac)
    }
}
