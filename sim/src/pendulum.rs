//! Gymnasium's Pendulum-v1 behind the [`Env`] trait: a benchmark whose published learning
//! curves are known, for checking the learners before trusting them on the AUV.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::InvalidField;
use crate::env::{Env, EnvError, Step, check_action};

/// Pendulum-v1 constants; the defaults are Gymnasium's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PendulumConfig {
    /// Scene name. Default "pendulum".
    pub name: String,
    /// Gravity (m/s^2). Default 10.
    pub gravity: f64,
    /// Maximum torque (N m); action -1..1 maps to -max..max. Default 2.
    pub max_torque: f64,
    /// Maximum angular speed (rad/s). Default 8.
    pub max_speed: f64,
    /// Time step (s). Default 0.05.
    pub dt: f64,
    /// Steps per episode (truncation). Default 200.
    pub max_steps: u32,
}

impl Default for PendulumConfig {
    fn default() -> Self {
        Self {
            name: "pendulum".into(),
            gravity: 10.0,
            max_torque: 2.0,
            max_speed: 8.0,
            dt: 0.05,
            max_steps: 200,
        }
    }
}

impl PendulumConfig {
    pub fn validate(&self) -> Result<(), InvalidField> {
        let bad =
            |field: &str| InvalidField { field: field.into(), message: "must be a finite number > 0".into() };
        for (v, f) in [
            (self.gravity, "gravity"),
            (self.max_torque, "max_torque"),
            (self.max_speed, "max_speed"),
            (self.dt, "dt"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(f));
            }
        }
        if self.max_steps == 0 {
            return Err(bad("max_steps"));
        }
        Ok(())
    }
}

/// A pendulum of unit mass and length, starting at a random angle.
#[derive(Debug, Clone)]
pub struct Pendulum {
    cfg: PendulumConfig,
    theta: f64,
    theta_dot: f64,
    steps: u32,
}

impl Pendulum {
    pub fn new(cfg: PendulumConfig) -> Self {
        Self { cfg, theta: 0.0, theta_dot: 0.0, steps: 0 }
    }

    /// Puts the pendulum at angle `theta` (rad, 0 upright) turning at `theta_dot` (rad/s), as a
    /// reset would, and writes its observation: to start where another implementation starts.
    pub fn set_state(&mut self, theta: f64, theta_dot: f64, obs: &mut [f32]) {
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.steps = 0;
        self.observe(obs);
    }

    fn observe(&self, obs: &mut [f32]) {
        obs[0] = self.theta.cos() as f32;
        obs[1] = self.theta.sin() as f32;
        obs[2] = self.theta_dot as f32;
    }
}

fn angle_normalize(x: f64) -> f64 {
    (x + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

impl Env for Pendulum {
    type Info = ();

    fn obs_dim(&self) -> usize {
        3
    }

    fn act_dim(&self) -> usize {
        1
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.theta = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        self.theta_dot = rng.random_range(-1.0..1.0);
        self.steps = 0;
        self.observe(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step<()>, EnvError> {
        check_action(action, 1)?;
        let c = &self.cfg;
        let u = f64::from(action[0].clamp(-1.0, 1.0)) * c.max_torque;
        let th = self.theta;
        let cost = angle_normalize(th).powi(2) + 0.1 * self.theta_dot.powi(2) + 0.001 * u * u;
        // Gymnasium: m = l = 1, semi-implicit Euler.
        let acc = 3.0 * c.gravity / 2.0 * th.sin() + 3.0 * u;
        self.theta_dot = (self.theta_dot + acc * c.dt).clamp(-c.max_speed, c.max_speed);
        self.theta = th + self.theta_dot * c.dt;
        self.steps += 1;
        self.observe(obs);
        Ok(Step { reward: -cost as f32, terminated: false, truncated: self.steps >= c.max_steps, info: () })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upright_and_still_costs_nothing_and_falls_slowly() {
        let mut p = Pendulum::new(PendulumConfig::default());
        p.theta = 0.0;
        let mut obs = [0.0; 3];
        let s = p.step(&[0.0], &mut obs).unwrap();
        assert_eq!(s.reward, 0.0);
        assert_eq!(obs, [1.0, 0.0, 0.0]);
    }

    #[test]
    fn hanging_down_costs_pi_squared() {
        let mut p = Pendulum::new(PendulumConfig::default());
        p.theta = std::f64::consts::PI;
        let mut obs = [0.0; 3];
        let s = p.step(&[1.0], &mut obs).unwrap();
        let expected = std::f64::consts::PI.powi(2) + 0.001 * 4.0;
        assert!((f64::from(s.reward) + expected).abs() < 1e-5);
    }

    #[test]
    fn episodes_are_truncated_after_200_steps_and_never_terminate() {
        let mut p = Pendulum::new(PendulumConfig::default());
        let mut obs = [0.0; 3];
        p.reset(5, &mut obs).unwrap();
        for i in 1..=200 {
            let s = p.step(&[0.3], &mut obs).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, i == 200);
        }
    }
}
