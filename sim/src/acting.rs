//! One acting step of K environments with a policy snapshot, as actors and `mag learn` both take
//! it: every environment's observation through the forward pass in one batch, each environment's
//! exploration, the environments' step, and a fresh memory and fresh noise at every episode end.
//! One implementation, so that a policy samples the same way in one process and across many.

use mag_protocol::exploration::Exploration;
use mag_protocol::snapshot::{PolicySnapshot, Scratch};
use rand::Rng;

use crate::env::{Env, EnvError, VecEnv};

/// How a step's actions are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    /// Sampled from the policy with each environment's exploration.
    Policy,
    /// Uniform in [-1, 1] with no forward pass (SAC's warm-up).
    Uniform,
}

/// The acting state of K environments: what persists from step to step (each environment's
/// memory and exploration noise) and the buffers of one step, which the caller reads after it.
#[derive(Debug, Clone, Default)]
pub struct Acting {
    /// Each environment's memory of a recurrent policy (`memory_size` floats), zero at its
    /// episode starts.
    memory: Vec<f32>,
    /// `memory` before the last step.
    memory_before: Vec<f32>,
    /// The observations the last step acted on.
    obs_before: Vec<f32>,
    raw: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    scratch: Scratch,
    exploration: Exploration,
}

impl Acting {
    /// Acting that goes on from each environment's `exploration` noise and `memory` (empty, or
    /// zeros: fresh episodes).
    pub fn new(exploration: Exploration, memory: Vec<f32>) -> Self {
        Self { memory, exploration, ..Self::default() }
    }

    /// Chooses every environment's action and steps them all. An environment whose episode
    /// ended starts the next with zero memory and new noise. A policy of another memory size
    /// than the last starts every environment's memory afresh.
    pub fn step<E: Env, R: Rng>(
        &mut self,
        policy: &PolicySnapshot,
        venv: &mut VecEnv<E>,
        choice: Choice,
        rng: &mut R,
    ) -> Result<(), EnvError> {
        let (k, ad, ms) = (venv.len(), venv.act_dim(), policy.memory_size());
        self.obs_before.clear();
        self.obs_before.extend_from_slice(venv.obs());
        if self.memory.len() != k * ms {
            self.memory = vec![0.0; k * ms];
        }
        self.memory_before.clear();
        self.memory_before.extend_from_slice(&self.memory);
        self.actions.resize(k * ad, 0.0);
        self.log_probs.resize(k, 0.0);
        match choice {
            Choice::Uniform => {
                self.log_probs.fill(0.0);
                for a in &mut self.actions {
                    *a = rng.random_range(-1.0..1.0);
                }
            }
            Choice::Policy => {
                let ow = policy.out_width();
                self.raw.resize(k * ow, 0.0);
                policy.head_outputs(&self.obs_before, &mut self.memory, &mut self.raw, &mut self.scratch);
                for i in 0..k {
                    self.log_probs[i] = self.exploration.sample(
                        policy,
                        i,
                        &self.raw[i * ow..(i + 1) * ow],
                        &mut self.actions[i * ad..(i + 1) * ad],
                        rng,
                    );
                }
            }
        }
        venv.step(&self.actions)?;
        for i in (0..k).filter(|i| venv.steps()[*i].done()) {
            self.exploration.episode_ended(i);
            self.memory[i * ms..(i + 1) * ms].fill(0.0);
        }
        Ok(())
    }

    /// The observations the last step acted on, environment after environment.
    pub fn obs_before(&self) -> &[f32] {
        &self.obs_before
    }

    /// Each environment's memory before the last step (empty for a feed-forward policy).
    pub fn memory_before(&self) -> &[f32] {
        &self.memory_before
    }

    /// The actions of the last step, environment after environment.
    pub fn actions(&self) -> &[f32] {
        &self.actions
    }

    /// Each environment's log-probability of its last action (0 after a uniform choice).
    pub fn log_probs(&self) -> &[f32] {
        &self.log_probs
    }

    /// Each environment's memory now, to checkpoint.
    pub fn memory(&self) -> &[f32] {
        &self.memory
    }

    /// Each environment's exploration noise now, to checkpoint.
    pub fn exploration(&self) -> &Exploration {
        &self.exploration
    }
}
