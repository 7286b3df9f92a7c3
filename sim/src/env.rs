//! The environment interface that actors drive, and a vector of environments stepped in one call.

use mag_protocol::message::{TERMINATED, TRUNCATED};

/// Why an environment could not step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    #[error("action component {index} is not finite ({value})")]
    NonFiniteAction { index: usize, value: f32 },
    #[error("action has {found} components, the environment takes {expected}")]
    ActionShape { found: usize, expected: usize },
    #[error("no start pose satisfies the scene's clearances after {0} attempts")]
    NoStartPose(u32),
}

/// The outcome of one step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Step<I> {
    pub reward: f32,
    /// The episode ended in a terminal state (capture, collision): do not bootstrap.
    pub terminated: bool,
    /// The episode was cut by its step limit: bootstrap from the final observation.
    pub truncated: bool,
    pub info: I,
}

impl<I> Step<I> {
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }

    /// The step's end-of-episode flag as trajectories carry it: [`TERMINATED`], [`TRUNCATED`]
    /// or 0.
    pub fn flags(&self) -> u8 {
        if self.terminated {
            TERMINATED
        } else if self.truncated {
            TRUNCATED
        } else {
            0
        }
    }
}

/// A seeded, deterministic environment. Observations are written into caller buffers so that
/// stepping never allocates.
pub trait Env {
    /// Environment-specific facts about a step, beyond the reward.
    type Info: Copy + Default;

    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Starts an episode; the same seed gives the same episode, bit for bit.
    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError>;
    /// Applies an action in [-1, 1]^act_dim (out-of-range values are clipped, non-finite ones are
    /// an error) and writes the next observation.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step<Self::Info>, EnvError>;
}

/// Checks an action's shape and finiteness.
pub fn check_action(action: &[f32], expected: usize) -> Result<(), EnvError> {
    if action.len() != expected {
        return Err(EnvError::ActionShape { found: action.len(), expected });
    }
    match action.iter().position(|a| !a.is_finite()) {
        Some(index) => Err(EnvError::NonFiniteAction { index, value: action[index] }),
        None => Ok(()),
    }
}

/// The seed of episode `episode` of environment `env` in a run seeded with `base`: distinct
/// streams for every (env, episode) pair, reproducible from the run seed alone.
pub fn episode_seed(base: u64, env: u64, episode: u64) -> u64 {
    let mut z = base ^ env.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ episode.wrapping_mul(0xd1b5_4a32_d192_ed03);
    // splitmix64 finaliser
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// K environments stepped together; a finished episode is reset at once with the next seed of
/// its stream, and its last observation is kept in [`VecEnv::final_obs`] for bootstrapping.
pub struct VecEnv<E: Env> {
    envs: Vec<E>,
    base_seed: u64,
    episodes: Vec<u64>,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    steps: Vec<Step<E::Info>>,
    obs_dim: usize,
    act_dim: usize,
}

impl<E: Env> VecEnv<E> {
    /// Takes at least one environment, all of the same dimensions, and resets them all.
    pub fn new(envs: Vec<E>, base_seed: u64) -> Result<Self, EnvError> {
        let first = envs.first().expect("VecEnv needs at least one environment");
        let (obs_dim, act_dim) = (first.obs_dim(), first.act_dim());
        assert!(envs.iter().all(|e| e.obs_dim() == obs_dim && e.act_dim() == act_dim));
        let k = envs.len();
        let mut v = Self {
            envs,
            base_seed,
            episodes: vec![0; k],
            obs: vec![0.0; k * obs_dim],
            final_obs: vec![0.0; k * obs_dim],
            steps: vec![Step::default(); k],
            obs_dim,
            act_dim,
        };
        for i in 0..k {
            let seed = episode_seed(base_seed, i as u64, 0);
            v.envs[i].reset(seed, &mut v.obs[i * obs_dim..(i + 1) * obs_dim])?;
        }
        Ok(v)
    }

    /// Rebuilds a vector of environments mid-run: environment `i` restarts episode
    /// `positions[i].0` of its stream and replays the actions `positions[i].1` taken in it so
    /// far. Environments are deterministic, so this restores the exact state a run had.
    pub fn resume(envs: Vec<E>, base_seed: u64, positions: &[(u64, &[f32])]) -> Result<Self, EnvError> {
        let mut v = Self::new(envs, base_seed)?;
        assert_eq!(positions.len(), v.len(), "one position per environment");
        let (od, ad) = (v.obs_dim, v.act_dim);
        for (i, &(episode, actions)) in positions.iter().enumerate() {
            if actions.len() % ad != 0 {
                return Err(EnvError::ActionShape { found: actions.len() % ad, expected: ad });
            }
            v.episodes[i] = episode;
            let obs = &mut v.obs[i * od..(i + 1) * od];
            v.envs[i].reset(episode_seed(base_seed, i as u64, episode), obs)?;
            for a in actions.chunks_exact(ad) {
                v.steps[i] = v.envs[i].step(a, obs)?;
            }
            v.final_obs[i * od..(i + 1) * od].copy_from_slice(obs);
        }
        Ok(v)
    }

    /// The episode number environment `i` is in (0 for its first).
    pub fn episode(&self, i: usize) -> u64 {
        self.episodes[i]
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Current observations, `len() * obs_dim` floats.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// The last observation of each environment's previous step: equal to `obs` except where that
    /// step ended an episode, where it is the episode's final observation.
    pub fn final_obs(&self, i: usize) -> &[f32] {
        &self.final_obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// The outcome of the last step of each environment.
    pub fn steps(&self) -> &[Step<E::Info>] {
        &self.steps
    }

    /// The environments, to inspect their state.
    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// Steps every environment with its slice of `actions` (`len() * act_dim` floats).
    pub fn step(&mut self, actions: &[f32]) -> Result<(), EnvError> {
        check_action(actions, self.envs.len() * self.act_dim)?;
        let (od, ad) = (self.obs_dim, self.act_dim);
        for (i, env) in self.envs.iter_mut().enumerate() {
            let obs = &mut self.final_obs[i * od..(i + 1) * od];
            let step = env.step(&actions[i * ad..(i + 1) * ad], obs)?;
            let next = &mut self.obs[i * od..(i + 1) * od];
            if step.done() {
                self.episodes[i] += 1;
                let seed = episode_seed(self.base_seed, i as u64, self.episodes[i]);
                env.reset(seed, next)?;
            } else {
                next.copy_from_slice(obs);
            }
            self.steps[i] = step;
        }
        Ok(())
    }
}
