//! A trained policy snapshot acting through the protocol's pure-Rust forward pass: the
//! controller a vehicle would run.

use mag_protocol::snapshot::{PolicySnapshot, Scratch};

use crate::env::{Env, EnvError, episode_seed};
use crate::policy::Policy;

/// Acts with the snapshot's mean action (deterministic, as in the tracking tests), keeping a
/// recurrent policy's memory from step to step (zero at every episode start).
#[derive(Debug, Clone)]
pub struct SnapshotPolicy {
    name: String,
    snapshot: PolicySnapshot,
    memory: Vec<f32>,
    scratch: Scratch,
}

/// A snapshot that does not fit the environment it is asked to act in.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the policy takes {found_obs} observations and gives {found_act} actions; the environment has {obs} and {act}"
)]
pub struct ShapeMismatch {
    pub found_obs: u32,
    pub found_act: u32,
    pub obs: usize,
    pub act: usize,
}

impl SnapshotPolicy {
    pub fn new(
        name: String,
        snapshot: PolicySnapshot,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<Self, ShapeMismatch> {
        ShapeMismatch::check(&snapshot, obs_dim, act_dim)?;
        let memory = vec![0.0; snapshot.memory_size()];
        Ok(Self { name, snapshot, memory, scratch: Scratch::default() })
    }
}

impl ShapeMismatch {
    /// Whether `snapshot` takes `obs` observations and gives `act` actions.
    pub fn check(snapshot: &PolicySnapshot, obs: usize, act: usize) -> Result<(), Self> {
        if snapshot.obs_dim as usize == obs && snapshot.act_dim as usize == act {
            return Ok(());
        }
        Err(Self { found_obs: snapshot.obs_dim, found_act: snapshot.act_dim, obs, act })
    }
}

impl Policy for SnapshotPolicy {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn reset(&mut self) {
        self.memory.fill(0.0);
    }

    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        self.snapshot.mean_action(obs, &mut self.memory, action, &mut self.scratch);
    }
}
/// Returns of the snapshot's mean action over `episodes` episodes of `env` (episode `i` from
/// `episode_seed(seed, 0, i)`), its memory zeroed at every start: the test of a policy in a scene
/// without the tracking test (Pendulum).
pub fn deterministic_returns<E: Env>(
    policy: &PolicySnapshot,
    mut env: E,
    episodes: u32,
    seed: u64,
) -> Result<Vec<f64>, EnvError> {
    let mut obs = vec![0.0; env.obs_dim()];
    let mut act = vec![0.0; env.act_dim()];
    let mut scratch = Scratch::default();
    let mut returns = Vec::new();
    let mut memory = vec![0.0; policy.memory_size()];
    for i in 0..episodes {
        env.reset(episode_seed(seed, 0, u64::from(i)), &mut obs)?;
        memory.fill(0.0);
        let mut ret = 0.0;
        loop {
            policy.mean_action(&obs, &mut memory, &mut act, &mut scratch);
            let s = env.step(&act, &mut obs)?;
            ret += f64::from(s.reward);
            if s.done() {
                break;
            }
        }
        returns.push(ret);
    }
    Ok(returns)
}
