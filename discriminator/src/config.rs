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

#[derive(documented::DocumentedFields, Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// A variational bottleneck between the body and the logit (VAIL, ML-Agents' `use_vail`);
    /// absent, the default, for plain GAIL. An empty `[gail.vail]` table takes ML-Agents' values.
    pub vail: Option<VailConfig>,
}

/// The variational discriminator bottleneck of Peng et al. (2019), as ML-Agents has it: the body's
/// output gives the mean of a Gaussian code z (standard deviation a trained vector, at first 1),
/// the logit is read from a sample of z while training and from its mean when scoring, and the
/// KL divergence of the codes from N(0, I) is held near a target by a weight beta adjusted by
/// dual ascent. Squeezing what D may know of its input keeps it from becoming too sure too soon,
/// so the imitation reward stays informative for the generator.
#[derive(documented::DocumentedFields, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VailConfig {
    /// Size of the code z. Default 128.
    pub latent: u32,
    /// Target I_c of the KL term, nats: the expert's and the policy's codes' divergences from
    /// N(0, I), summed per pair of samples and averaged over the batch (ML-Agents). Default 0.5.
    pub mutual_information: f64,
    /// Step of beta per Adam step: beta <- max(0, beta + beta_step * (KL - I_c)). Default 5e-4.
    pub beta_step: f64,
    /// beta at the start. Default 0.
    pub initial_beta: f64,
}

impl Default for VailConfig {
    fn default() -> Self {
        Self { latent: 128, mutual_information: 0.5, beta_step: 5e-4, initial_beta: 0.0 }
    }
}

impl VailConfig {
    fn validate(&self, at: &str) -> Result<(), InvalidConfig> {
        let bad = |name: &str, problem: String| Err(InvalidConfig { field: format!("{at}.{name}"), problem });
        if self.latent == 0 {
            return bad("latent", "must be at least 1".into());
        }
        if !(self.mutual_information.is_finite() && self.mutual_information > 0.0) {
            return bad("mutual_information", format!("{} must be positive", self.mutual_information));
        }
        for (name, v) in [("beta_step", self.beta_step), ("initial_beta", self.initial_beta)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} must be finite and >= 0"));
            }
        }
        Ok(())
    }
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
            vail: None,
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
        match &self.vail {
            Some(v) => v.validate(&format!("{at}.vail")),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(toml_text: &str) -> String {
        let cfg: GailConfig = toml::from_str(toml_text).unwrap();
        cfg.validate("gail").unwrap_err().to_string()
    }

    #[test]
    fn an_empty_vail_table_takes_ml_agents_values_and_bad_ones_are_named() {
        let cfg: GailConfig = toml::from_str("[vail]").unwrap();
        assert_eq!(cfg.vail, Some(VailConfig::default()));
        assert_eq!(toml::from_str::<GailConfig>("").unwrap().vail, None);
        let e = problem("[vail]\nlatent = 0");
        assert!(e.contains("gail.vail.latent"), "{e}");
        let e = problem("[vail]\nmutual_information = -1.0");
        assert!(e.contains("gail.vail.mutual_information"), "{e}");
        let e = problem("[vail]\nbeta_step = nan");
        assert!(e.contains("gail.vail.beta_step"), "{e}");
        let e = toml::from_str::<GailConfig>("[vail]\nlatnet = 3").unwrap_err().to_string();
        assert!(e.contains("latnet"), "{e}");
    }
}
