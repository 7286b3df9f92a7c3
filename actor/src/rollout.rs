//! Rollouts that record demonstrations: the expert's training-mode episodes, step by step.

use mag_protocol::demo::{DemoHeader, DemoProblem, Demonstrations};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};

use crate::auv_env::{AuvEnv, AuvModel, Mode};
use crate::config::SceneConfig;
use crate::env::{Env, EnvError, episode_seed};
use crate::policy::Policy;

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Demo(#[from] DemoProblem),
}

/// Records `episodes` training-mode episodes of `policy`; episode i starts from
/// `episode_seed(seed, 0, i)`. Each step stores the observation the action was taken in.
pub fn record(
    scene: &SceneConfig,
    scene_hash: u64,
    policy: &mut dyn Policy,
    episodes: u32,
    seed: u64,
) -> Result<Demonstrations, RecordError> {
    let mut env = AuvEnv::new(AuvModel::new(scene), Mode::Training);
    let mut demos = Demonstrations::new(DemoHeader {
        obs_dim: AUV_OBS_DIM,
        act_dim: AUV_ACT_DIM,
        scene: scene.name.clone(),
        scene_hash,
    });
    let mut obs = vec![0.0f32; AUV_OBS_DIM];
    let mut next = vec![0.0f32; AUV_OBS_DIM];
    let mut action = [0.0f32; AUV_ACT_DIM];
    for i in 0..episodes {
        env.reset(episode_seed(seed, 0, u64::from(i)), &mut obs)?;
        policy.reset();
        loop {
            policy.act(&obs, &mut action);
            let step = env.step(&action, &mut next)?;
            demos.push(&obs, &action, step.reward, step.terminated, step.truncated)?;
            if step.done() {
                break;
            }
            std::mem::swap(&mut obs, &mut next);
        }
    }
    Ok(demos)
}
