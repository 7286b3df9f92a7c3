//! Every learner hyperparameter, documented once, with its unit and default.
//!
//! Defaults are the paper's (section 4.1) where it gives a value, and ML-Agents' (whose terms the
//! paper uses) elsewhere; each field says which. TOML sections use these names exactly and
//! unknown keys are errors.

use mag_protocol::snapshot::Activation;
use serde::{Deserialize, Serialize};

/// A config value outside its valid range, named by its TOML path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct InvalidConfig {
    pub field: String,
    pub problem: String,
}

pub(crate) fn check(ok: bool, field: &str, problem: impl FnOnce() -> String) -> Result<(), InvalidConfig> {
    if ok { Ok(()) } else { Err(InvalidConfig { field: field.to_owned(), problem: problem() }) }
}

/// How weight matrices start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    /// burn's default: Kaiming-uniform with gain 1/sqrt(3) (PyTorch's `nn.Linear`), as ML-Agents.
    KaimingUniform,
    /// Orthogonal with gain sqrt(2) for hidden layers, as CleanRL and SB3.
    Orthogonal,
}

/// A multilayer perceptron body.
#[derive(documented::DocumentedFields, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Widths of the hidden layers. Default `[128, 128]` (the paper's MAG and GAIL; its PPO and
    /// SAC use `[256, 256]`).
    pub hidden: Vec<u32>,
    /// Hidden activation: `tanh`, `relu` or `swish`. Default `swish` (ML-Agents).
    pub activation: Activation,
    /// Weight initialisation. Default `kaiming_uniform`.
    pub init: Init,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self { hidden: vec![128, 128], activation: Activation::Swish, init: Init::KaimingUniform }
    }
}

impl NetConfig {
    pub fn validate(&self, at: &str) -> Result<(), InvalidConfig> {
        check(!self.hidden.is_empty(), &format!("{at}.hidden"), || "needs at least one layer".into())?;
        for (i, &w) in self.hidden.iter().enumerate() {
            check((1..=4096).contains(&w), &format!("{at}.hidden[{i}]"), || {
                format!("{w} is not in 1..=4096")
            })?;
        }
        Ok(())
    }
}

/// How the PPO probability ratio is clipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RatioClip {
    /// One ratio per action dimension, each clipped (ML-Agents).
    PerDimension,
    /// One ratio of the joint action probability (SB3, CleanRL).
    Joint,
}

/// Over which rows PPO's advantages are normalised to zero mean and unit standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AdvantageNormalization {
    /// Once over the whole buffer (ML-Agents).
    Buffer,
    /// In every minibatch, with the minibatch's own mean and sample standard deviation (SB3,
    /// CleanRL); a minibatch of one row is left as it is.
    Minibatch,
}

/// How the PPO policy explores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExplorationNoise {
    /// Independent Gaussian noise every step, its log standard deviation one learned value per
    /// action (ML-Agents, the paper).
    Gaussian,
    /// Generalized state-dependent exploration (gSDE, Raffin et al. 2021, as SB3's `use_sde`
    /// with `full_std`): the noise is phi(s) W, phi the last hidden layer's values (without
    /// gradient to the body, SB3's default), W drawn per environment from N(0, exp(log_std)^2)
    /// with one learned log_std per feature and action, and redrawn every
    /// `gsde_resample_every` steps and at every episode start.
    Gsde,
}

/// The policy's memory (the paper's "memory 256, sequence length 64", ML-Agents' `memory`
/// section): an LSTM after the policy's hidden layers, where ML-Agents puts it, whose output
/// the mean (and gSDE's noise) reads. The critic stays feed-forward on the observation: it is
/// only used by the learner, on the whole buffer, and a recurrent one would double the memory
/// actors carry and compute for nothing they act on.
#[derive(documented::DocumentedFields, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MemoryConfig {
    /// Floats of memory per environment: the LSTM's hidden and cell state together, `size / 2`
    /// units each (ML-Agents' `memory_size`). Even, 2..=8192. Default 256 (the paper).
    pub size: u32,
    /// Steps per training sequence (ML-Agents' `sequence_length`): the buffer is cut into
    /// sequences of this many steps that never cross an episode end (shorter ones are padded
    /// and their padding left out of every loss), each starting from the memory its
    /// environment had there, and gradients flow back through at most this many steps. A
    /// minibatch is `batch_size / sequence_length` whole sequences. Default 64 (the paper).
    pub sequence_length: u32,
}

impl Default for MemoryConfig {
    fn default() -> Self {
        Self { size: 256, sequence_length: 64 }
    }
}

impl MemoryConfig {
    /// The LSTM's units.
    pub fn units(&self) -> usize {
        self.size as usize / 2
    }
}

/// How a scheduled value moves from its start to its end over `max_steps` env steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    Linear,
    Constant,
}

impl Schedule {
    /// The value at `progress` in [0, 1].
    pub fn at(self, start: f64, end: f64, progress: f64) -> f64 {
        match self {
            Schedule::Linear => start + (end - start) * progress.clamp(0.0, 1.0),
            Schedule::Constant => start,
        }
    }
}

/// PPO, as ML-Agents runs it, plus the KL constraint of the paper's eq. (9).
#[derive(documented::DocumentedFields, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Env steps collected per update (ML-Agents `buffer_size`). Default 2048.
    pub buffer_size: u32,
    /// Steps per minibatch (ML-Agents `batch_size`). Default 64.
    pub batch_size: u32,
    /// Passes over the buffer per update. Default 3.
    pub epochs: u32,
    /// Adam step size at the start. Default 3e-4 (the paper's MAG; its PPO and GAIL use 1e-4).
    pub learning_rate: f64,
    /// Step size reached at `max_steps`. Default 1e-10 (ML-Agents).
    pub learning_rate_end: f64,
    /// Clip range of the probability ratio at the start. Default 0.2.
    pub epsilon: f64,
    /// Clip range at `max_steps`. Default 0.1 (ML-Agents).
    pub epsilon_end: f64,
    /// Entropy bonus coefficient at the start. Default 5e-3.
    pub beta: f64,
    /// Entropy coefficient at `max_steps`. Default 1e-5.
    pub beta_end: f64,
    /// How learning rate, epsilon and beta move: `linear` or `constant`. Default `linear`.
    pub schedule: Schedule,
    /// Env steps over which the schedules run. Default 0: the run's length, filled in by the
    /// run config (a learner needs a value of at least 1).
    pub max_steps: u64,
    /// GAE lambda. Default 0.95.
    pub lambda: f64,
    /// Discount of the extrinsic reward. Default 0.9 (the paper).
    pub gamma: f64,
    /// Value-loss weight in the total loss. Default 0.5.
    pub value_coef: f64,
    /// Clip value predictions to within epsilon of the old ones (ML-Agents). Default true.
    pub value_clip: bool,
    /// `per_dimension` (ML-Agents) or `joint`. Default `per_dimension`.
    pub ratio_clip: RatioClip,
    /// `buffer` (ML-Agents) or `minibatch` (SB3), see [`AdvantageNormalization`]. Default
    /// `buffer`.
    pub advantage_normalization: AdvantageNormalization,
    /// Bound delta of eq. (9) on the approximate KL divergence between the policy before the
    /// update and the current one, checked after every minibatch; once it is exceeded the
    /// update's remaining epochs are skipped. `0` turns the check off. Default 0.05.
    pub kl_delta: f64,
    /// Global gradient-norm clip; `0` for none (ML-Agents has none). Default 0.
    pub max_grad_norm: f64,
    /// Adam epsilon. Default 1e-8 (PyTorch, as ML-Agents).
    pub adam_epsilon: f64,
    /// Normalise observations with running statistics. Default true.
    pub normalize: bool,
    /// Bound of the normalised observation. Default 5 (ML-Agents).
    pub obs_clip: f32,
    /// Initial log standard deviation of the Gaussian policy. Default 0 (sigma = 1). With gSDE
    /// it starts every entry of the `[features][actions]` matrix, so an action's standard
    /// deviation starts at |phi(s)| exp(init_log_std) (SB3's zoo uses -2 with 64 features).
    pub init_log_std: f32,
    /// `gaussian` or `gsde`, see [`ExplorationNoise`]. Default `gaussian`. gSDE wants
    /// `max_grad_norm` (SB3 clips at 0.5): its standard deviation is small where the features
    /// are, and there a sample that an earlier normaliser placed far out gives a ratio that
    /// explodes after one step (measured: log-ratios of 30-50 in the first update) and, without
    /// the clip, a gradient that stalls Adam for thousands of steps.
    pub exploration: ExplorationNoise,
    /// With gSDE, steps of an environment between redraws of its noise matrix; 0 keeps it for
    /// the whole episode (it is always redrawn at an episode start). Default 4 (SB3's zoo).
    pub gsde_resample_every: u32,
    /// Scale of the initial policy-mean layer weights. Default 0.2 (ML-Agents' mean gain).
    pub mean_gain: f64,
    /// Non-finite losses or gradients in a row after which the learner stops. Default 10.
    pub max_nonfinite: u32,
    /// Weight of the behavioural-cloning term mean((mu(s_E) - a_E)^2) over a minibatch of
    /// expert pairs, as many as `batch_size`, added to every minibatch's loss (ML-Agents'
    /// `behavioral_cloning.strength`, held constant). `0` turns it off; above 0 the learner needs
    /// demonstrations. Default 0.
    pub bc_strength: f64,
    /// Policy network.
    pub policy: NetConfig,
    /// The policy's memory, `[ppo.memory]`; absent (the default) for a feed-forward policy.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory: Option<MemoryConfig>,
    /// Critic network (one value head per reward signal).
    pub critic: NetConfig,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            buffer_size: 2048,
            batch_size: 64,
            epochs: 3,
            learning_rate: 3e-4,
            learning_rate_end: 1e-10,
            epsilon: 0.2,
            epsilon_end: 0.1,
            beta: 5e-3,
            beta_end: 1e-5,
            schedule: Schedule::Linear,
            max_steps: 0,
            lambda: 0.95,
            gamma: 0.9,
            value_coef: 0.5,
            value_clip: true,
            ratio_clip: RatioClip::PerDimension,
            advantage_normalization: AdvantageNormalization::Buffer,
            kl_delta: 0.05,
            max_grad_norm: 0.0,
            adam_epsilon: 1e-8,
            normalize: true,
            obs_clip: 5.0,
            init_log_std: 0.0,
            exploration: ExplorationNoise::Gaussian,
            gsde_resample_every: 4,
            mean_gain: 0.2,
            max_nonfinite: 10,
            bc_strength: 0.0,
            policy: NetConfig::default(),
            memory: None,
            critic: NetConfig::default(),
        }
    }
}

fn unit(v: f64) -> bool {
    v.is_finite() && (0.0..=1.0).contains(&v)
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

impl PpoConfig {
    /// Checks every field; `at` is the TOML section it came from, for the error.
    pub fn validate(&self, at: &str) -> Result<(), InvalidConfig> {
        let f = |name: &str| format!("{at}.{name}");
        check(self.batch_size >= 1, &f("batch_size"), || "must be at least 1".into())?;
        check(self.buffer_size >= self.batch_size, &f("buffer_size"), || {
            format!("{} is smaller than batch_size {}", self.buffer_size, self.batch_size)
        })?;
        check(self.epochs >= 1, &f("epochs"), || "must be at least 1".into())?;
        for (name, v) in [("learning_rate", self.learning_rate), ("epsilon", self.epsilon)] {
            check(positive(v), &f(name), || format!("{v} must be positive"))?;
        }
        for (name, v) in [
            ("learning_rate_end", self.learning_rate_end),
            ("epsilon_end", self.epsilon_end),
            ("beta", self.beta),
            ("beta_end", self.beta_end),
            ("value_coef", self.value_coef),
            ("kl_delta", self.kl_delta),
            ("max_grad_norm", self.max_grad_norm),
            ("bc_strength", self.bc_strength),
        ] {
            check(v.is_finite() && v >= 0.0, &f(name), || format!("{v} must be finite and >= 0"))?;
        }
        for (name, v) in [("lambda", self.lambda), ("gamma", self.gamma)] {
            check(unit(v), &f(name), || format!("{v} is not in [0, 1]"))?;
        }
        check(positive(self.adam_epsilon), &f("adam_epsilon"), || "must be positive".into())?;
        check(self.max_steps >= 1, &f("max_steps"), || "must be at least 1".into())?;
        check(self.obs_clip.is_finite() && self.obs_clip > 0.0, &f("obs_clip"), || {
            "must be positive".into()
        })?;
        check((-20.0..=2.0).contains(&self.init_log_std), &f("init_log_std"), || {
            "is not in [-20, 2]".into()
        })?;
        check(positive(self.mean_gain), &f("mean_gain"), || "must be positive".into())?;
        check(self.max_nonfinite >= 1, &f("max_nonfinite"), || "must be at least 1".into())?;
        if let Some(m) = self.memory {
            check(m.size.is_multiple_of(2) && (2..=8192).contains(&m.size), &f("memory.size"), || {
                format!("{} is not an even number in 2..=8192", m.size)
            })?;
            check(m.sequence_length >= 1, &f("memory.sequence_length"), || "must be at least 1".into())?;
            check(self.batch_size.is_multiple_of(m.sequence_length), &f("batch_size"), || {
                format!(
                    "{} is not a multiple of memory.sequence_length {}: a minibatch is whole sequences",
                    self.batch_size, m.sequence_length
                )
            })?;
        }
        self.policy.validate(&f("policy"))?;
        self.critic.validate(&f("critic"))
    }
}

/// Soft actor-critic: twin Q networks with Polyak-averaged targets, a tanh-squashed Gaussian
/// actor and automatic entropy tuning (CleanRL / SB3 semantics).
#[derive(documented::DocumentedFields, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Replay buffer capacity in transitions. Default 2048 (the paper's "buffer"; 1e5 or more
    /// is usual elsewhere).
    pub buffer_size: u32,
    /// Transitions per gradient update. Default 128 (the paper).
    pub batch_size: u32,
    /// Env steps acting uniformly at random before learning starts. Default 1000.
    pub warmup_steps: u64,
    /// Gradient updates every `update_every` env steps once learning has started. Default 1.
    pub updates_per_step: u32,
    /// Env steps between rounds of `updates_per_step` updates (SB3's `train_freq`); above 1 it
    /// trades sample efficiency for speed. Default 1.
    pub update_every: u32,
    /// Adam step size of the actor and of the entropy temperature. Default 3e-4 (the paper).
    pub learning_rate: f64,
    /// Adam step size of the Q networks. Default 3e-4 (the paper; CleanRL uses 1e-3).
    pub q_learning_rate: f64,
    /// Discount. Default 0.9 (the paper).
    pub gamma: f64,
    /// Polyak factor of the target networks per update. Default 0.005.
    pub tau: f64,
    /// Tune the entropy temperature towards `target_entropy`. Default true.
    pub autotune: bool,
    /// Temperature at the start (and throughout when not tuned). Default 1.0 (SB3 "auto").
    pub init_alpha: f64,
    /// Target entropy per action; the target is `target_entropy_scale * act_dim`. Default -1
    /// (i.e. -|A|).
    pub target_entropy_scale: f64,
    /// Lower bound of the actor's log standard deviation before squashing (Gaussian
    /// exploration). Default -5.
    pub log_std_min: f32,
    /// Upper bound of the actor's log standard deviation before squashing. Default 2.
    pub log_std_max: f32,
    /// `gaussian` (a log-std output layer, CleanRL) or `gsde` (SB3's SAC `use_sde`: noise
    /// phi(s) W squashed by tanh, W from a learned `[features][actions]` log-std matrix; one W
    /// drawn per gradient step for the whole minibatch, as SB3). Default `gaussian`.
    pub exploration: ExplorationNoise,
    /// With gSDE, steps of an environment between redraws of its noise matrix; 0 keeps it for
    /// the episode (always redrawn at an episode start). Default 4.
    pub gsde_resample_every: u32,
    /// With gSDE, the initial value of every entry of the log-std matrix. Default -3 (SB3's
    /// SAC).
    pub gsde_init_log_std: f32,
    /// Adam epsilon. Default 1e-8.
    pub adam_epsilon: f64,
    /// Normalise observations with running statistics (updated as transitions arrive; stored
    /// raw, normalised when sampled). Default true.
    pub normalize: bool,
    /// Bound of the normalised observation. Default 5.
    pub obs_clip: f32,
    /// Non-finite losses or gradients in a row after which the learner stops. Default 10.
    pub max_nonfinite: u32,
    /// Actor body.
    pub actor: NetConfig,
    /// Body of each Q network (input: observation and action).
    pub critic: NetConfig,
}

impl Default for SacConfig {
    fn default() -> Self {
        let net =
            NetConfig { hidden: vec![256, 256], activation: Activation::Relu, init: Init::KaimingUniform };
        Self {
            buffer_size: 2048,
            batch_size: 128,
            warmup_steps: 1000,
            updates_per_step: 1,
            update_every: 1,
            learning_rate: 3e-4,
            q_learning_rate: 3e-4,
            gamma: 0.9,
            tau: 0.005,
            autotune: true,
            init_alpha: 1.0,
            target_entropy_scale: -1.0,
            log_std_min: -5.0,
            log_std_max: 2.0,
            exploration: ExplorationNoise::Gaussian,
            gsde_resample_every: 4,
            gsde_init_log_std: -3.0,
            adam_epsilon: 1e-8,
            normalize: true,
            obs_clip: 5.0,
            max_nonfinite: 10,
            actor: net.clone(),
            critic: net,
        }
    }
}

impl SacConfig {
    /// Checks every field; `at` is the TOML section it came from, for the error.
    pub fn validate(&self, at: &str) -> Result<(), InvalidConfig> {
        let f = |name: &str| format!("{at}.{name}");
        check(self.batch_size >= 1, &f("batch_size"), || "must be at least 1".into())?;
        check(self.buffer_size >= self.batch_size, &f("buffer_size"), || {
            format!("{} is smaller than batch_size {}", self.buffer_size, self.batch_size)
        })?;
        check(self.updates_per_step >= 1, &f("updates_per_step"), || "must be at least 1".into())?;
        check(self.update_every >= 1, &f("update_every"), || "must be at least 1".into())?;
        for (name, v) in [
            ("learning_rate", self.learning_rate),
            ("q_learning_rate", self.q_learning_rate),
            ("init_alpha", self.init_alpha),
            ("adam_epsilon", self.adam_epsilon),
        ] {
            check(positive(v), &f(name), || format!("{v} must be positive"))?;
        }
        for (name, v) in [("gamma", self.gamma), ("tau", self.tau)] {
            check(unit(v), &f(name), || format!("{v} is not in [0, 1]"))?;
        }
        check(self.target_entropy_scale.is_finite(), &f("target_entropy_scale"), || "must be finite".into())?;
        check(
            self.log_std_min.is_finite()
                && self.log_std_max.is_finite()
                && self.log_std_min < self.log_std_max,
            &f("log_std_min"),
            || format!("[{}, {}] is not a range", self.log_std_min, self.log_std_max),
        )?;
        check(self.obs_clip.is_finite() && self.obs_clip > 0.0, &f("obs_clip"), || {
            "must be positive".into()
        })?;
        check((-20.0..=2.0).contains(&self.gsde_init_log_std), &f("gsde_init_log_std"), || {
            "is not in [-20, 2]".into()
        })?;
        check(self.max_nonfinite >= 1, &f("max_nonfinite"), || "must be at least 1".into())?;
        self.actor.validate(&f("actor"))?;
        self.critic.validate(&f("critic"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let e = PpoConfig::default().validate("ppo").unwrap_err();
        assert_eq!(e.field, "ppo.max_steps", "the run must say how long the schedules are");
        PpoConfig { max_steps: 1000, ..PpoConfig::default() }.validate("ppo").unwrap();
        SacConfig::default().validate("sac").unwrap();
        let text = toml::to_string(&PpoConfig::default()).unwrap();
        assert_eq!(toml::from_str::<PpoConfig>(&text).unwrap(), PpoConfig::default());
        let text = toml::to_string(&SacConfig::default()).unwrap();
        assert_eq!(toml::from_str::<SacConfig>(&text).unwrap(), SacConfig::default());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let e = toml::from_str::<PpoConfig>("bufer_size = 3").unwrap_err().to_string();
        assert!(e.contains("bufer_size"), "{e}");
        let cfg: PpoConfig = toml::from_str("gamma = 1.5").unwrap();
        assert_eq!(cfg.validate("ppo").unwrap_err().field, "ppo.gamma");
        let cfg: PpoConfig = toml::from_str("buffer_size = 32\nbatch_size = 64").unwrap();
        assert_eq!(cfg.validate("ppo").unwrap_err().field, "ppo.buffer_size");
        let cfg: SacConfig = toml::from_str("[actor]\nhidden = []").unwrap();
        assert_eq!(cfg.validate("sac").unwrap_err().field, "sac.actor.hidden");
    }

    #[test]
    fn linear_schedule_reaches_its_end_and_stays() {
        assert_eq!(Schedule::Linear.at(1.0, 0.0, 0.25), 0.75);
        assert_eq!(Schedule::Linear.at(1.0, 0.0, 3.0), 0.0);
        assert_eq!(Schedule::Constant.at(1.0, 0.0, 0.5), 1.0);
    }
}
