//! Rollouts that record demonstrations: the expert's episodes, step by step.

use mag_protocol::demo::{DemoHeader, DemoProblem, Demonstrations};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::auv_env::{AuvEnv, AuvModel, Mode};
use crate::config::{SceneConfig, Start};
use crate::env::{Env, EnvError, episode_seed};
use crate::policy::Policy;

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Demo(#[from] DemoProblem),
    #[error("demonstration noise {0} is not a finite standard deviation >= 0")]
    BadNoise(f32),
}

/// How demonstrations are recorded.
#[derive(Debug, Clone, Copy)]
pub struct Recording {
    pub episodes: u32,
    /// Episode i starts from `episode_seed(seed, 0, i)`; the noise is drawn from it too.
    pub seed: u64,
    pub mode: Mode,
    /// Standard deviation of Gaussian noise added to every action before the environment runs
    /// it (clamped to [-1, 1]); the demonstration keeps the policy's own action. Noise drives
    /// the vehicle off the expert's path so the demonstrations also show how it recovers, which
    /// a cloned policy needs once its own errors take it there (DART, Laskey et al. 2017). 0 for
    /// none.
    pub noise: f32,
    /// Where the episodes start instead of the scene's `[episode] start`; `None` keeps it.
    pub start: Option<Start>,
}

/// Records episodes of `policy`. Each step stores the observation the action was taken in and
/// the policy's action.
pub fn record(
    scene: &SceneConfig,
    scene_hash: u64,
    policy: &mut dyn Policy,
    rec: Recording,
) -> Result<Demonstrations, RecordError> {
    let Recording { episodes, seed, mode, noise, start } = rec;
    if !(noise.is_finite() && noise >= 0.0) {
        return Err(RecordError::BadNoise(noise));
    }
    let normal = Normal::new(0.0f32, noise).map_err(|_| RecordError::BadNoise(noise))?;
    let mut rng = ChaCha8Rng::seed_from_u64(mag_protocol::seeds::demonstration_noise(seed));
    let mut started = scene.clone();
    if let Some(start) = start {
        started.episode.start = start;
    }
    let mut env = AuvEnv::new(AuvModel::new(&started), mode);
    let mut demos = Demonstrations::new(DemoHeader {
        obs_dim: AUV_OBS_DIM,
        act_dim: AUV_ACT_DIM,
        scene: scene.name.clone(),
        scene_hash,
    });
    let mut obs = vec![0.0f32; AUV_OBS_DIM];
    let mut next = vec![0.0f32; AUV_OBS_DIM];
    let mut action = [0.0f32; AUV_ACT_DIM];
    let mut run = [0.0f32; AUV_ACT_DIM];
    for i in 0..episodes {
        env.reset(episode_seed(seed, 0, u64::from(i)), &mut obs)?;
        policy.reset();
        loop {
            policy.act(&obs, &mut action);
            run.copy_from_slice(&action);
            if noise > 0.0 {
                run.iter_mut().for_each(|a| *a = (*a + normal.sample(&mut rng)).clamp(-1.0, 1.0));
                policy.executed(&run);
            }
            let step = env.step(&run, &mut next)?;
            demos.push(&obs, &action, step.reward, step.terminated, step.truncated)?;
            if step.done() {
                break;
            }
            std::mem::swap(&mut obs, &mut next);
        }
    }
    Ok(demos)
}
