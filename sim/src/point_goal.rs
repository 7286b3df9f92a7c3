//! A point mass that must reach a disc: the AUV task's reward without its vehicle, to check the
//! learners on a sparse reward that any correct PPO and SAC solve quickly.
//!
//! The reward has eq. (11)'s shape: +1 on reaching the goal disc, which ends the episode
//! (terminated), a small cost every step, and truncation at a step limit. The point starts at
//! least `min_start` from a goal drawn anywhere in the square; it moves at `speed` times the
//! action (a velocity, clipped to [-1, 1] per axis) and stops at the walls. It observes its
//! position and the goal's, so a policy has to learn to steer towards the goal: no fixed
//! action solves it.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::env::{Env, EnvError, Step, check_action};

/// The task's constants. Distances are in units of the square's half-side.
#[derive(Debug, Clone, PartialEq)]
pub struct PointGoalConfig {
    /// Radius of the goal disc. Default 0.15.
    pub goal_radius: f64,
    /// Distance moved per step at full action. Default 0.1: uniform random actions then reach
    /// the goal in about 16 % of the episodes, about as often as the AUV's first policies
    /// capture the target.
    pub speed: f64,
    /// Smallest start distance from the goal. Default 0.5.
    pub min_start: f64,
    /// Reward on reaching the goal (ends the episode). Default 1 (eq. 11's capture).
    pub goal_reward: f32,
    /// Reward of every other step. Default -0.001 (eq. 11's step cost).
    pub step_reward: f32,
    /// Steps after which an episode is truncated. Default 200.
    pub max_steps: u32,
}

impl Default for PointGoalConfig {
    fn default() -> Self {
        Self {
            goal_radius: 0.15,
            speed: 0.1,
            min_start: 0.5,
            goal_reward: 1.0,
            step_reward: -0.001,
            max_steps: 200,
        }
    }
}

/// The point, its goal and the episode's step count.
#[derive(Debug, Clone)]
pub struct PointGoal {
    cfg: PointGoalConfig,
    point: [f64; 2],
    goal: [f64; 2],
    steps: u32,
}

impl PointGoal {
    pub fn new(cfg: PointGoalConfig) -> Self {
        Self { cfg, point: [0.0; 2], goal: [0.0; 2], steps: 0 }
    }

    fn observe(&self, obs: &mut [f32]) {
        obs[0] = self.point[0] as f32;
        obs[1] = self.point[1] as f32;
        obs[2] = self.goal[0] as f32;
        obs[3] = self.goal[1] as f32;
    }

    fn distance(&self) -> f64 {
        (self.point[0] - self.goal[0]).hypot(self.point[1] - self.goal[1])
    }
}

impl Env for PointGoal {
    type Info = ();

    fn obs_dim(&self) -> usize {
        4
    }

    fn act_dim(&self) -> usize {
        2
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.goal = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        loop {
            self.point = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            if self.distance() >= self.cfg.min_start {
                break;
            }
        }
        self.steps = 0;
        self.observe(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step<()>, EnvError> {
        check_action(action, 2)?;
        for (p, a) in self.point.iter_mut().zip(action) {
            *p = (*p + self.cfg.speed * f64::from(a.clamp(-1.0, 1.0))).clamp(-1.0, 1.0);
        }
        self.steps += 1;
        self.observe(obs);
        let reached = self.distance() <= self.cfg.goal_radius;
        let reward = if reached { self.cfg.goal_reward } else { self.cfg.step_reward };
        Ok(Step {
            reward,
            terminated: reached,
            truncated: !reached && self.steps >= self.cfg.max_steps,
            info: (),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heading_straight_for_the_goal_reaches_it_and_ends_the_episode_with_the_goal_reward() {
        let mut env = PointGoal::new(PointGoalConfig::default());
        let mut obs = [0.0; 4];
        env.reset(3, &mut obs).unwrap();
        let start = env.distance();
        assert!(start >= 0.5);
        for step in 1..=200 {
            let (dx, dy) = (obs[2] - obs[0], obs[3] - obs[1]);
            let n = dx.abs().max(dy.abs()).max(1e-6);
            let s = env.step(&[dx / n, dy / n], &mut obs).unwrap();
            if s.terminated {
                assert_eq!(s.reward, 1.0);
                assert!(f64::from(step) <= start / 0.1 + 2.0, "reached after {step} steps from {start}");
                return;
            }
            assert_eq!((s.reward, s.truncated), (-0.001, false));
        }
        panic!("never reached the goal");
    }

    #[test]
    fn standing_still_is_truncated_at_the_step_limit() {
        let mut env = PointGoal::new(PointGoalConfig::default());
        let mut obs = [0.0; 4];
        env.reset(1, &mut obs).unwrap();
        let mut last = None;
        for _ in 0..200 {
            last = Some(env.step(&[0.0, 0.0], &mut obs).unwrap());
        }
        let s = last.unwrap();
        assert!(s.truncated && !s.terminated && s.reward == -0.001);
    }
}
