//! The learners on a sparse reward (issue 46): PPO and SAC with the settings of their AUV
//! configs, networks of 2 x 64, must learn to steer a point mass onto a goal disc whose reward
//! has eq. (11)'s shape: +1 on reaching it, which ends the episode, -0.001 per step, truncation
//! at 200 steps (`mag_sim::point_goal`; uniform random actions reach the goal in about 16 % of
//! the episodes). A learner that loses the terminal reward, bootstraps across a termination or
//! a truncation wrongly, or cannot learn from a return that most episodes never see fails here.
//!
//! PPO is checked with the paper's settings (`ppo-scene1.toml`) and the tuned ones
//! (`ppo-tuned-scene1.toml`). SAC with the paper's settings (`sac-scene1.toml`) does not learn
//! this task in 20 000 steps, and neither does Stable-Baselines3's SAC with the same settings
//! (0.00 of the test episodes for both, seed 1): its temperature starts at 1, where the entropy
//! bonus outweighs the goal. SAC is checked with the tuned settings (`sac-tuned-scene1.toml`:
//! temperature from 0.1, one update per step); docs/paper.md gives the figures.

use std::path::Path;

use mag::run_config::{Overrides, RunConfig};
use mag::sync_run::SyncRun;
use mag_protocol::snapshot::{PolicySnapshot, Scratch};
use mag_sim::env::{Env, episode_seed};
use mag_sim::point_goal::{PointGoal, PointGoalConfig};

/// Deterministic test episodes, from seeds no training episode used.
const TEST_EPISODES: u32 = 100;

/// A shipped AUV run config for `steps` env steps with 2 x 64 networks, on `envs` environments.
fn config(shipped: &str, steps: u64) -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/runs").join(shipped);
    let o = Overrides { steps: Some(steps), ..Overrides::default() };
    let mut cfg = RunConfig::load_with(&path, &o).unwrap();
    for net in [&mut cfg.ppo.policy, &mut cfg.ppo.critic, &mut cfg.sac.actor, &mut cfg.sac.critic] {
        net.hidden = vec![64, 64];
    }
    cfg
}

/// Trains `cfg` on point-goal environments in one process; the final policy.
fn train(cfg: &RunConfig) -> PolicySnapshot {
    let envs = (0..cfg.envs).map(|_| PointGoal::new(PointGoalConfig::default())).collect();
    let mut run = SyncRun::new(cfg, envs, None, None).unwrap();
    while !run.trainer().finished() {
        run.step().unwrap();
    }
    run.policy().clone()
}

/// The fraction of test episodes in which the deterministic policy reaches the goal.
fn success_rate(policy: &PolicySnapshot) -> f64 {
    let mut env = PointGoal::new(PointGoalConfig::default());
    let (mut obs, mut act, mut scratch) = ([0.0f32; 4], [0.0f32; 2], Scratch::default());
    let mut reached = 0;
    for i in 0..TEST_EPISODES {
        env.reset(episode_seed(0xC0FFEE, 0, u64::from(i)), &mut obs).unwrap();
        let mut memory = vec![0.0; policy.memory_size()];
        loop {
            policy.mean_action(&obs, &mut memory, &mut act, &mut scratch);
            let s = env.step(&act, &mut obs).unwrap();
            if s.done() {
                reached += u32::from(s.terminated && s.reward > 0.0);
                break;
            }
        }
    }
    f64::from(reached) / f64::from(TEST_EPISODES)
}

#[test]
fn ppo_with_the_papers_auv_settings_learns_a_sparse_goal_within_60_000_steps() {
    let rate = success_rate(&train(&config("ppo-scene1.toml", 60_000)));
    assert!(rate >= 0.9, "PPO reached the goal in {rate:.2} of the test episodes");
}

#[test]
fn ppo_with_the_tuned_auv_settings_learns_a_sparse_goal_within_60_000_steps() {
    let rate = success_rate(&train(&config("ppo-tuned-scene1.toml", 60_000)));
    assert!(rate >= 0.9, "tuned PPO reached the goal in {rate:.2} of the test episodes");
}

#[test]
fn sac_with_the_tuned_auv_settings_learns_a_sparse_goal_within_20_000_steps() {
    let rate = success_rate(&train(&config("sac-tuned-scene1.toml", 20_000)));
    assert!(rate >= 0.9, "tuned SAC reached the goal in {rate:.2} of the test episodes");
}
