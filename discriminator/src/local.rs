//! The discriminator in the trainer's own process (`mag learn`): it scores each PPO buffer and
//! then trains on the same samples, in ML-Agents' order, as the discriminator service does.

use mag_learner::trainer::{Rewarder, RewarderError};

use crate::gail::{DiscStats, Discriminator};

pub struct LocalRewarder {
    pub disc: Discriminator,
    /// The statistics of the training pass after the last score, until taken.
    pub last: Option<DiscStats>,
}

impl LocalRewarder {
    pub fn new(disc: Discriminator) -> Self {
        Self { disc, last: None }
    }
}

impl Rewarder for LocalRewarder {
    fn rewards(&mut self, obs: &[f32], actions: &[f32]) -> Result<Option<Vec<f32>>, RewarderError> {
        let scored = self.disc.score(obs, actions)?;
        self.last = Some(self.disc.train(obs, actions)?);
        Ok(Some(scored.rewards))
    }
}
