//! How environments explore with a policy: the per-environment noise a state-dependent (gSDE)
//! head keeps between steps. Actors and the in-process loop sample through it, so both explore
//! alike.
//!
//! gSDE draws a noise matrix eps `[latent][act]` of standard normals per environment and acts
//! with mean + phi (exp(log_std) * eps), phi the last hidden layer's values: the noise changes
//! smoothly with the state and stays the same for the same state until eps is redrawn, every
//! `resample_every` steps and at every episode start. eps is kept unscaled, so a new policy
//! version's standard deviations apply at once. Heads without state-dependent noise sample
//! exactly as [`PolicySnapshot::sample_from`], drawing the same numbers from the RNG.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::snapshot::{Head, PolicySnapshot};

const HALF_LN_2PI: f32 = 0.918_938_5;

/// The noise of every environment, indexed by environment. Serialisable, so that a run that
/// checkpoints its RNG resumes with the same noise.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Exploration {
    /// Standard-normal draws, `[latent][act]` per environment, environment after environment.
    draws: Vec<f32>,
    /// Steps each environment has acted with its draws; `None` when they must be drawn before
    /// its next step.
    age: Vec<Option<u32>>,
    /// Draws per environment (latent x act) the matrices were made for.
    size: usize,
}

impl Exploration {
    pub fn new() -> Self {
        Self::default()
    }

    /// The episode of environment `env` ended: its next step draws new noise.
    pub fn episode_ended(&mut self, env: usize) {
        if let Some(a) = self.age.get_mut(env) {
            *a = None;
        }
    }

    /// Samples an action for environment `env` from its row `raw` of
    /// [`PolicySnapshot::head_outputs`]; returns the action's log-probability under the policy's
    /// marginal distribution.
    pub fn sample<R: Rng>(
        &mut self,
        policy: &PolicySnapshot,
        env: usize,
        raw: &[f32],
        action: &mut [f32],
        rng: &mut R,
    ) -> f32 {
        let Head::StateDependent { resample_every, .. } = policy.head else {
            return policy.sample_from(raw, action, rng);
        };
        let ad = policy.act_dim as usize;
        let size = policy.latent_width() * ad;
        if size != self.size {
            // Another architecture: every environment's draws are redrawn at its next step.
            self.size = size;
            self.draws.clear();
            self.age.clear();
        }
        if self.age.len() <= env {
            self.age.resize(env + 1, None);
            self.draws.resize((env + 1) * size, 0.0);
        }
        let eps = &mut self.draws[env * size..(env + 1) * size];
        let age = &mut self.age[env];
        if age.is_none_or(|a| resample_every > 0 && a >= resample_every) {
            eps.iter_mut().for_each(|e| *e = rng.sample(rand_distr::StandardNormal));
            *age = Some(0);
        }
        *age = age.map(|a| a.saturating_add(1));
        let phi = &raw[ad..];
        let mut logp = 0.0;
        for (i, a) in action.iter_mut().enumerate() {
            let (m, ls) = policy.gaussian(raw, i);
            let noise: f32 = phi
                .iter()
                .enumerate()
                .map(|(k, p)| p * policy.log_std[k * ad + i].exp() * eps[k * ad + i])
                .sum();
            *a = m + noise;
            let z = noise / ls.exp();
            logp += -0.5 * z * z - ls - HALF_LN_2PI;
            logp += policy.squash(a);
        }
        logp
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::floats::Floats;
    use crate::snapshot::Activation;

    fn policy(head: Head) -> PolicySnapshot {
        let (od, h, ad) = (3usize, 4usize, 2usize);
        let mut s = PolicySnapshot {
            version: 1,
            obs_dim: od as u32,
            act_dim: ad as u32,
            hidden: vec![h as u32],
            activation: Activation::Tanh,
            memory: None,
            head,
            obs_mean: Floats(vec![0.0; od]),
            obs_std: Floats(vec![1.0; od]),
            obs_clip: 5.0,
            weights: Floats(Vec::new()),
            log_std: Floats(Vec::new()),
        };
        let n = s.parameter_count();
        s.weights = Floats((0..n).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.1).collect());
        s.log_std = Floats((0..s.latent_width().max(1) * ad).map(|i| -0.5 - 0.1 * i as f32).collect());
        if head == Head::Gaussian {
            s.log_std.0.truncate(ad);
        }
        s.validate().unwrap();
        s
    }

    fn row(p: &PolicySnapshot, obs: &[f32]) -> Vec<f32> {
        let mut raw = vec![0.0; p.out_width()];
        p.head_outputs(obs, &mut [], &mut raw, &mut Default::default());
        raw
    }

    #[test]
    fn a_gaussian_head_samples_exactly_as_the_snapshot() {
        let p = policy(Head::Gaussian);
        let raw = row(&p, &[0.1, -0.2, 0.3]);
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        let lp_a = Exploration::new().sample(&p, 0, &raw, &mut a, &mut ChaCha8Rng::seed_from_u64(4));
        let lp_b = p.sample_from(&raw, &mut b, &mut ChaCha8Rng::seed_from_u64(4));
        assert_eq!((a, lp_a), (b, lp_b));
    }

    #[test]
    fn gsde_noise_holds_for_its_interval_and_is_redrawn_at_episode_start() {
        let p = policy(Head::StateDependent { resample_every: 3, squashed: false });
        let obs = [0.4, 0.1, -0.7];
        let raw = row(&p, &obs);
        let mut x = Exploration::new();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut act = |x: &mut Exploration, env| {
            let mut a = [0.0; 2];
            x.sample(&p, env, &raw, &mut a, &mut rng);
            a
        };
        // Same state, same noise: the action repeats until the interval is over.
        let first = act(&mut x, 0);
        assert_eq!(act(&mut x, 0), first);
        assert_eq!(act(&mut x, 0), first);
        let fourth = act(&mut x, 0);
        assert_ne!(fourth, first, "redrawn after 3 steps");
        // Environments keep their own noise.
        let other = act(&mut x, 1);
        assert_ne!(other, fourth);
        assert_eq!(act(&mut x, 0), fourth);
        x.episode_ended(0);
        assert_ne!(act(&mut x, 0), fourth, "redrawn at the episode start");
        assert_eq!(act(&mut x, 1), other);
    }

    #[test]
    fn gsde_actions_follow_the_marginal_the_learner_scores() {
        // Over many draws the actions have the mean and standard deviation of the head's
        // marginal, and the returned log-probability is the snapshot's own.
        let p = policy(Head::StateDependent { resample_every: 1, squashed: false });
        let raw = row(&p, &[0.5, -0.3, 0.2]);
        let mut x = Exploration::new();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let n = 40_000;
        let (mut sum, mut sq) = ([0.0f64; 2], [0.0f64; 2]);
        for _ in 0..n {
            let mut a = [0.0; 2];
            let lp = x.sample(&p, 0, &raw, &mut a, &mut rng);
            assert!((lp - p.log_prob(&raw, &a)).abs() < 1e-4, "{lp} vs {}", p.log_prob(&raw, &a));
            for j in 0..2 {
                sum[j] += f64::from(a[j]);
                sq[j] += f64::from(a[j]).powi(2);
            }
        }
        for j in 0..2 {
            let (m, ls) = p.gaussian(&raw, j);
            let mean = sum[j] / n as f64;
            let std = (sq[j] / n as f64 - mean * mean).sqrt();
            let want = f64::from(ls.exp());
            assert!((mean - f64::from(m)).abs() < 0.03 * want, "mean {mean} vs {m}");
            assert!((std / want - 1.0).abs() < 0.03, "std {std} vs {want}");
        }
    }

    #[test]
    fn a_squashed_gsde_head_acts_within_bounds_with_the_tanh_correction() {
        let p = policy(Head::StateDependent { resample_every: 0, squashed: true });
        let raw = row(&p, &[2.0, -1.0, 0.5]);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut x = Exploration::new();
        for _ in 0..100 {
            let mut a = [0.0; 2];
            let lp = x.sample(&p, 0, &raw, &mut a, &mut rng);
            assert!(a.iter().all(|v| v.abs() < 1.0));
            assert!((lp - p.log_prob(&raw, &a)).abs() < 1e-3, "{lp} vs {}", p.log_prob(&raw, &a));
        }
    }
}
