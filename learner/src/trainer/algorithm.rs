//! The learner a trainer drives: PPO or SAC, made fresh or resumed from a checkpoint.

use mag_protocol::checkpoint::{Checkpoint, CheckpointKind};
use mag_protocol::expert::ExpertSet;
use mag_protocol::snapshot::PolicySnapshot;

use crate::config::{PpoConfig, SacConfig};
use crate::error::LearnerError;
use crate::ppo::{Ppo, Signal};
use crate::sac::Sac;

/// What a trainer trains, with its hyperparameters.
#[derive(Debug, Clone, PartialEq)]
pub enum Method {
    /// PPO on `signals`: the extrinsic reward first, then, when there is a second one, the
    /// reward the trainer's [`super::Rewarder`] scores (GAIL).
    Ppo {
        cfg: PpoConfig,
        signals: Vec<Signal>,
    },
    Sac(SacConfig),
}

impl Method {
    /// The checkpoint kind of this method's learner.
    pub fn kind(&self) -> CheckpointKind {
        match self {
            Method::Ppo { .. } => CheckpointKind::Ppo,
            Method::Sac(_) => CheckpointKind::Sac,
        }
    }

    /// Whether every PPO buffer is scored by a rewarder before its update.
    pub fn scored(&self) -> bool {
        matches!(self, Method::Ppo { signals, .. } if signals.len() > 1)
    }

    /// Whether PPO's behavioural-cloning term reads demonstrations.
    pub fn clones(&self) -> bool {
        matches!(self, Method::Ppo { cfg, .. } if cfg.bc_strength > 0.0)
    }
}

pub enum Learner {
    Ppo(Box<Ppo>),
    Sac(Box<Sac>),
}

impl Learner {
    /// A fresh learner; `expert` feeds PPO's behavioural-cloning term when `bc_strength` > 0.
    pub fn new(
        method: &Method,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        expert: Option<&ExpertSet>,
    ) -> Result<Self, LearnerError> {
        Ok(match method {
            Method::Ppo { cfg, signals } => {
                let ppo = Ppo::new(cfg.clone(), obs_dim, act_dim, signals.clone(), seed)?;
                Learner::Ppo(Box::new(with_demonstrations(ppo, expert)?))
            }
            Method::Sac(cfg) => Learner::Sac(Box::new(Sac::new(cfg.clone(), obs_dim, act_dim, seed)?)),
        })
    }

    /// The learner of checkpoint `ck`, which must fit `method`.
    pub fn resume(
        method: &Method,
        obs_dim: usize,
        act_dim: usize,
        ck: &Checkpoint,
        expert: Option<&ExpertSet>,
    ) -> Result<Self, LearnerError> {
        Ok(match method {
            Method::Ppo { cfg, signals } => {
                let ppo = Ppo::resume(cfg.clone(), obs_dim, act_dim, signals.clone(), ck)?;
                Learner::Ppo(Box::new(with_demonstrations(ppo, expert)?))
            }
            Method::Sac(cfg) => Learner::Sac(Box::new(Sac::resume(cfg.clone(), obs_dim, act_dim, ck)?)),
        })
    }

    pub fn snapshot(&self) -> Result<PolicySnapshot, LearnerError> {
        match self {
            Learner::Ppo(p) => p.snapshot(),
            Learner::Sac(s) => s.snapshot(),
        }
    }

    pub fn checkpoint(&self) -> Result<Checkpoint, LearnerError> {
        match self {
            Learner::Ppo(p) => p.checkpoint(),
            Learner::Sac(s) => s.checkpoint(),
        }
    }

    /// Makes the policy version at least `version`, so that the next update's is above it.
    pub fn raise_policy_version(&mut self, version: u64) {
        match self {
            Learner::Ppo(p) => p.raise_policy_version(version),
            Learner::Sac(s) => s.raise_policy_version(version),
        }
    }

    pub fn updates(&self) -> u64 {
        match self {
            Learner::Ppo(p) => p.counters().updates,
            Learner::Sac(s) => s.counters().updates,
        }
    }

    pub fn policy_version(&self) -> u64 {
        match self {
            Learner::Ppo(p) => p.counters().policy_version,
            Learner::Sac(s) => s.counters().policy_version,
        }
    }
}

fn with_demonstrations(mut ppo: Ppo, expert: Option<&ExpertSet>) -> Result<Ppo, LearnerError> {
    let strength = ppo.config().bc_strength;
    if strength > 0.0 {
        let e = expert.ok_or(LearnerError::NoDemonstrations(strength))?;
        ppo.set_demonstrations(e.obs.clone(), e.actions.clone())?;
    }
    Ok(ppo)
}
