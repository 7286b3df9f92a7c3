//! Where a trainer's GAIL rewards come from: the discriminator in the same process (`mag
//! learn`) or the discriminator service over Zenoh (`mag learner`).

/// A rewarder's failure, passed through the trainer to its driver.
pub type RewarderError = Box<dyn std::error::Error + Send + Sync>;

pub trait Rewarder {
    /// One reward per step of the buffer (`obs`: steps x obs_dim, `actions`: steps x act_dim),
    /// or `None` when the run is stopping while the rewarder waits.
    fn rewards(&mut self, obs: &[f32], actions: &[f32]) -> Result<Option<Vec<f32>>, RewarderError>;
}

/// The rewarder of runs whose method scores nothing (PPO, SAC): asking it is an error.
pub struct NoRewarder;

impl Rewarder for NoRewarder {
    fn rewards(&mut self, _: &[f32], _: &[f32]) -> Result<Option<Vec<f32>>, RewarderError> {
        Err("this run has no discriminator to score its buffer".into())
    }
}
