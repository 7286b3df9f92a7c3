//! The learner a run config asks for, made fresh or resumed, behind one type that both the
//! in-process run and the learner process drive.

use mag_discriminator::config::TerminationRemedy;
use mag_discriminator::expert::ExpertSet;
use mag_learner::ppo::{Ppo, Signal};
use mag_learner::sac::Sac;
use mag_protocol::checkpoint::{Checkpoint, CheckpointKind};
use mag_protocol::snapshot::PolicySnapshot;

use crate::run_config::RunConfig;

pub enum Learner {
    Ppo(Box<Ppo>),
    Sac(Box<Sac>),
}

impl Learner {
    /// A fresh learner for `cfg`'s algorithm; `expert` feeds PPO's behavioural-cloning term
    /// when `ppo.bc_strength` is above 0.
    pub fn new(
        cfg: &RunConfig,
        obs_dim: usize,
        act_dim: usize,
        expert: Option<&ExpertSet>,
    ) -> anyhow::Result<Self> {
        Ok(if cfg.algorithm.on_policy() {
            let ppo = Ppo::new(cfg.ppo.clone(), obs_dim, act_dim, signals(cfg), cfg.seed)?;
            Learner::Ppo(Box::new(with_demonstrations(cfg, ppo, expert)?))
        } else {
            Learner::Sac(Box::new(Sac::new(cfg.sac.clone(), obs_dim, act_dim, cfg.seed)?))
        })
    }

    /// The learner of checkpoint `ck`, which must fit `cfg`.
    pub fn resume(
        cfg: &RunConfig,
        obs_dim: usize,
        act_dim: usize,
        ck: &Checkpoint,
        expert: Option<&ExpertSet>,
    ) -> anyhow::Result<Self> {
        Ok(if cfg.algorithm.on_policy() {
            let ppo = Ppo::resume(cfg.ppo.clone(), obs_dim, act_dim, signals(cfg), ck)?;
            Learner::Ppo(Box::new(with_demonstrations(cfg, ppo, expert)?))
        } else {
            Learner::Sac(Box::new(Sac::resume(cfg.sac.clone(), obs_dim, act_dim, ck)?))
        })
    }

    /// The checkpoint kind of `cfg`'s learner.
    pub fn kind(cfg: &RunConfig) -> CheckpointKind {
        if cfg.algorithm.on_policy() { CheckpointKind::Ppo } else { CheckpointKind::Sac }
    }

    pub fn snapshot(&self) -> anyhow::Result<PolicySnapshot> {
        Ok(match self {
            Learner::Ppo(p) => p.snapshot()?,
            Learner::Sac(s) => s.snapshot()?,
        })
    }

    pub fn checkpoint(&self) -> anyhow::Result<Checkpoint> {
        Ok(match self {
            Learner::Ppo(p) => p.checkpoint()?,
            Learner::Sac(s) => s.checkpoint()?,
        })
    }

    pub fn updates(&self) -> u64 {
        match self {
            Learner::Ppo(p) => p.counters().updates,
            Learner::Sac(s) => s.counters().updates,
        }
    }

    pub fn env_steps(&self) -> u64 {
        match self {
            Learner::Ppo(p) => p.counters().env_steps,
            Learner::Sac(s) => s.counters().env_steps,
        }
    }
}

fn with_demonstrations(cfg: &RunConfig, mut ppo: Ppo, expert: Option<&ExpertSet>) -> anyhow::Result<Ppo> {
    if cfg.ppo.bc_strength > 0.0 {
        let e = expert.ok_or_else(|| anyhow::anyhow!("ppo.bc_strength needs expert demonstrations"))?;
        ppo.set_demonstrations(e.obs.clone(), e.actions.clone())?;
    }
    Ok(ppo)
}

/// The reward signals of a PPO run: the extrinsic reward, and GAIL's when it is used.
pub fn signals(cfg: &RunConfig) -> Vec<Signal> {
    let mut s = vec![Signal { name: "extrinsic".into(), gamma: cfg.ppo.gamma, bootstrap_terminals: false }];
    if cfg.algorithm.uses_gail() {
        s.push(Signal {
            name: "gail".into(),
            gamma: cfg.gail.gamma,
            bootstrap_terminals: cfg.gail.termination_remedy == TerminationRemedy::BootstrapTerminals,
        });
    }
    s
}
