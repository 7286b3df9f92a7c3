//! The discriminator's hyperparameters, each documented once with its unit and default
//! (ML-Agents' GAIL reward provider unless noted).

use mag_learner::config::{InvalidConfig, NetConfig};
use serde::{Deserialize, Serialize};

/// How the never-negative GAIL reward is kept from paying the agent for not ending episodes
/// (termination bias) in a task where reaching the target ends the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerminationRemedy {
    /// The GAIL signal bootstraps terminal steps from the value of their final observation, as
    /// if the episode went on: ending an episode neither cuts off nor adds imitation reward,
    /// and the extrinsic signal alone says what capture and collision are worth.
    BootstrapTerminals,
    /// Plain GAIL (terminal steps are worth nothing more): kept to show the bias.
    None,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GailConfig {
    /// Discriminator body. Default 2 x 128 swish.
    pub net: NetConfig,
    /// Feed the action to the discriminator besides the observation. Default false (ML-Agents).
    pub use_actions: bool,
    /// Weight of the gradient penalty. Default 10.
    pub gradient_penalty: f64,
    /// Adam step size. Default 3e-4.
    pub learning_rate: f64,
    /// Adam epsilon. Default 1e-8.
    pub adam_epsilon: f64,
    /// Policy samples (and as many expert samples) per Adam step. Default 64.
    pub batch_size: u32,
    /// Passes over each scored batch of policy samples. Default 3 (one step per PPO minibatch
    /// per epoch: 96 steps for a buffer of 2048 with batch 64).
    pub epochs: u32,
    /// Adam steps per scored batch instead of `epochs * samples / batch_size`; 0 for the
    /// ML-Agents schedule. Default 0.
    pub steps_per_batch: u32,
    /// Factor on the reward -log(1 - D). Default 1.0 (ML-Agents; its docs advise < 0.1 next to
    /// an extrinsic reward).
    pub strength: f64,
    /// Discount of the GAIL signal. Default 0.99 (ML-Agents).
    pub gamma: f64,
    /// See [`TerminationRemedy`]. Default `bootstrap_terminals`.
    pub termination_remedy: TerminationRemedy,
    /// Bound of the normalised observation. Default 5.
    pub obs_clip: f32,
    /// Non-finite losses or gradients in a row after which the discriminator stops. Default 10.
    pub max_nonfinite: u32,
}

impl Default for GailConfig {
    fn default() -> Self {
        Self {
            net: NetConfig::default(),
            use_actions: false,
            gradient_penalty: 10.0,
            learning_rate: 3e-4,
            adam_epsilon: 1e-8,
            batch_size: 64,
            epochs: 3,
            steps_per_batch: 0,
            strength: 1.0,
            gamma: 0.99,
            termination_remedy: TerminationRemedy::BootstrapTerminals,
            obs_clip: 5.0,
            max_nonfinite: 10,
        }
    }
}

impl GailConfig {
    pub fn validate(&self, at: &str) -> Result<(), InvalidConfig> {
        let bad = |name: &str, problem: String| Err(InvalidConfig { field: format!("{at}.{name}"), problem });
        self.net.validate(&format!("{at}.net"))?;
        for (name, v) in [("gradient_penalty", self.gradient_penalty), ("strength", self.strength)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} must be finite and >= 0"));
            }
        }
        for (name, v) in [("learning_rate", self.learning_rate), ("adam_epsilon", self.adam_epsilon)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, format!("{v} must be positive"));
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", format!("{} is not in [0, 1]", self.gamma));
        }
        for (name, v) in
            [("batch_size", self.batch_size), ("epochs", self.epochs), ("max_nonfinite", self.max_nonfinite)]
        {
            if v == 0 {
                return bad(name, "must be at least 1".into());
            }
        }
        if !(self.obs_clip.is_finite() && self.obs_clip > 0.0) {
            return bad("obs_clip", "must be positive".into());
        }
        Ok(())
    }
}
