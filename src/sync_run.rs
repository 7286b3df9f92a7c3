//! Synchronous in-process training: one thread steps K environments with the current policy
//! snapshot (the same pure-Rust forward pass actors use) and hands the experience to the learner
//! in turn. No Zenoh and no lag: the reference mode for learning checks, benchmarks and exact
//! resume.
//!
//! Exact resume: a checkpoint holds the learner's state plus this run's (sampling RNG, episode
//! statistics, and for every environment its episode number and the actions taken in it so
//! far). Environments are deterministic, so replaying those actions restores them bit for bit.

use std::path::PathBuf;

use anyhow::Context;
use mag_actor::env::{Env, VecEnv};
use mag_discriminator::expert::ExpertSet;
use mag_discriminator::gail::Discriminator;
use mag_learner::sac::SacStats;
use mag_learner::segment::Segment;
use mag_protocol::checkpoint::{Checkpoint, CheckpointDir};
use mag_protocol::message::{TERMINATED, TRUNCATED};
use mag_protocol::snapshot::{PolicySnapshot, Scratch};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::algorithm::Learner;
use crate::run_config::{Algorithm, RunConfig};

/// Checkpoints kept in a run folder.
const KEEP: usize = 2;
/// Prefix of the discriminator's sections inside a run checkpoint (saved with the learner, so
/// that both resume from the same update).
const DISC_PREFIX: &str = "disc/";

/// Every finished episode's return, length and outcome, and the running ones.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    pub returns: Vec<f64>,
    pub lengths: Vec<u32>,
    /// The episode ended in a terminal step with a positive reward (in the AUV scenes: the
    /// target was reached).
    pub captures: Vec<bool>,
    running: Vec<(f64, u32)>,
}

impl EpisodeLog {
    fn new(envs: usize) -> Self {
        Self { running: vec![(0.0, 0); envs], ..Self::default() }
    }

    fn record(&mut self, env: usize, reward: f32, terminated: bool, done: bool) {
        let r = &mut self.running[env];
        r.0 += f64::from(reward);
        r.1 += 1;
        if done {
            self.returns.push(r.0);
            self.lengths.push(r.1);
            self.captures.push(terminated && reward > 0.0);
            *r = (0.0, 0);
        }
    }
}

/// What an update did: counters and the learner's statistics under their usual names.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateRecord {
    pub env_steps: u64,
    pub updates: u64,
    pub policy_version: u64,
    pub metrics: Vec<(String, f64)>,
}

/// Episodes finished since the previous window was taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeWindow {
    /// Episodes finished in all.
    pub total: usize,
    /// Mean return and capture rate of the new ones (NaN when there are none).
    pub return_mean: f64,
    pub capture_rate: f64,
}

#[derive(Serialize, Deserialize)]
struct RunState {
    rng: ChaCha8Rng,
    positions: Vec<(u64, Vec<f32>)>,
    episodes: EpisodeLog,
    env_steps: u64,
    logged_episodes: usize,
}

pub struct SyncRun<E: Env> {
    cfg: RunConfig,
    venv: VecEnv<E>,
    learner: Learner,
    disc: Option<Discriminator>,
    policy: PolicySnapshot,
    scratch: Scratch,
    raw: Vec<f32>,
    actions: Vec<f32>,
    obs_before: Vec<f32>,
    segments: Vec<Segment>,
    state: RunState,
    checkpoints: Option<CheckpointDir>,
}

/// The discriminator's sections of a run checkpoint, as a checkpoint of its own.
fn disc_checkpoint(ck: &Checkpoint) -> anyhow::Result<Checkpoint> {
    let config = String::from_utf8(ck.section(&format!("{DISC_PREFIX}config"))?.to_vec())
        .context("checkpoint section 'disc/config'")?;
    let sections = ck
        .sections
        .iter()
        .filter_map(|(n, b)| n.strip_prefix(DISC_PREFIX).map(|n| (n.to_owned(), b.clone())))
        .collect();
    Ok(Checkpoint { updates: ck.updates, config, sections })
}

impl<E: Env> SyncRun<E> {
    /// A run over `envs` (fresh, reset inside), resumed from the newest checkpoint in
    /// `checkpoint_dir` when there is one. `expert` is required by the GAIL algorithms.
    pub fn new(
        cfg: RunConfig,
        envs: Vec<E>,
        expert: Option<ExpertSet>,
        checkpoint_dir: Option<PathBuf>,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            !cfg.algorithm.uses_gail() || expert.is_some(),
            "algorithm {:?} needs expert demonstrations",
            cfg.algorithm
        );
        let k = envs.len();
        anyhow::ensure!(k >= 1, "a run needs at least one environment");
        let (od, ad) = (envs[0].obs_dim(), envs[0].act_dim());
        let kind = Learner::kind(&cfg);
        let checkpoints = checkpoint_dir.map(|d| CheckpointDir::new(d, kind, KEEP));
        let loaded = match &checkpoints {
            Some(dir) => dir.load_latest()?,
            None => None,
        };
        let (learner, disc, venv, state) = match loaded {
            Some(l) => {
                for s in &l.skipped {
                    tracing::warn!("skipped a damaged checkpoint: {s}");
                }
                tracing::info!("resuming from {}", l.path.display());
                let ck = l.checkpoint;
                let learner = Learner::resume(&cfg, od, ad, &ck, expert.as_ref())?;
                let disc = match expert {
                    Some(e) if cfg.algorithm.uses_gail() => {
                        Some(Discriminator::resume(cfg.gail.clone(), e, &disc_checkpoint(&ck)?)?)
                    }
                    _ => None,
                };
                let state: RunState =
                    bincode::serde::decode_from_slice(ck.section("run")?, bincode::config::standard())
                        .context("checkpoint section 'run'")?
                        .0;
                anyhow::ensure!(
                    state.positions.len() == k,
                    "the checkpoint is of a run with {} environments, this run has {k}",
                    state.positions.len()
                );
                let positions: Vec<(u64, &[f32])> =
                    state.positions.iter().map(|(e, a)| (*e, a.as_slice())).collect();
                let venv = VecEnv::resume(envs, cfg.seed, &positions)?;
                (learner, disc, venv, state)
            }
            None => {
                let learner = Learner::new(&cfg, od, ad, expert.as_ref())?;
                let disc = match expert {
                    Some(e) if cfg.algorithm.uses_gail() => {
                        Some(Discriminator::new(cfg.gail.clone(), e, cfg.seed ^ 0xd15c)?)
                    }
                    _ => None,
                };
                let state = RunState {
                    rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x4143_5400),
                    positions: vec![(0, Vec::new()); k],
                    episodes: EpisodeLog::new(k),
                    env_steps: 0,
                    logged_episodes: 0,
                };
                (learner, disc, VecEnv::new(envs, cfg.seed)?, state)
            }
        };
        let policy = learner.snapshot()?;
        Ok(Self {
            segments: vec![Segment::default(); k],
            raw: vec![0.0; k * policy.out_width()],
            actions: vec![0.0; k * ad],
            obs_before: Vec::with_capacity(k * od),
            scratch: Scratch::default(),
            policy,
            learner,
            disc,
            venv,
            state,
            checkpoints,
            cfg,
        })
    }

    pub fn env_steps(&self) -> u64 {
        self.state.env_steps
    }

    pub fn episodes(&self) -> &EpisodeLog {
        &self.state.episodes
    }

    pub fn policy(&self) -> &PolicySnapshot {
        &self.policy
    }

    /// One step of every environment, and the learner's work that falls due after it.
    pub fn step(&mut self) -> anyhow::Result<Option<UpdateRecord>> {
        let (k, od, ad) = (self.venv.len(), self.venv.obs_dim(), self.venv.act_dim());
        self.obs_before.clear();
        self.obs_before.extend_from_slice(self.venv.obs());
        let warmup = matches!(&self.learner, Learner::Sac(s) if s.warming_up());
        if warmup {
            for a in &mut self.actions {
                *a = self.state.rng.random_range(-1.0..1.0);
            }
        } else {
            self.policy.head_outputs(&self.obs_before, &mut self.raw, &mut self.scratch);
            let ow = self.policy.out_width();
            for i in 0..k {
                self.policy.sample_from(
                    &self.raw[i * ow..(i + 1) * ow],
                    &mut self.actions[i * ad..(i + 1) * ad],
                    &mut self.state.rng,
                );
            }
        }
        self.venv.step(&self.actions)?;
        self.state.env_steps += k as u64;
        for i in 0..k {
            let step = self.venv.steps()[i];
            let action = &self.actions[i * ad..(i + 1) * ad];
            let obs = &self.obs_before[i * od..(i + 1) * od];
            self.state.episodes.record(i, step.reward, step.terminated, step.done());
            let pos = &mut self.state.positions[i];
            if step.done() {
                *pos = (self.venv.episode(i), Vec::new());
            } else {
                pos.1.extend_from_slice(action);
            }
            match &mut self.learner {
                Learner::Ppo(_) => {
                    let seg = &mut self.segments[i];
                    seg.obs.extend_from_slice(obs);
                    seg.actions.extend_from_slice(action);
                    seg.rewards.push(step.reward);
                    let flags = if step.terminated {
                        TERMINATED
                    } else if step.truncated {
                        TRUNCATED
                    } else {
                        0
                    };
                    if flags != 0 {
                        seg.final_obs.extend_from_slice(self.venv.final_obs(i));
                    }
                    seg.flags.push(flags);
                }
                Learner::Sac(sac) => {
                    sac.observe(obs, action, step.reward, step.terminated, self.venv.final_obs(i))?;
                }
            }
        }
        let record = match &mut self.learner {
            Learner::Ppo(ppo) => {
                let collected: usize = self.segments.iter().map(Segment::steps).sum();
                if collected < ppo.config().buffer_size as usize {
                    return Ok(None);
                }
                let mut segs = std::mem::replace(&mut self.segments, vec![Segment::default(); k]);
                for (i, s) in segs.iter_mut().enumerate() {
                    s.next_obs = self.venv.obs()[i * od..(i + 1) * od].to_vec();
                }
                let mut disc_metrics = Vec::new();
                if let Some(disc) = &mut self.disc {
                    // Scored by the current discriminator, then the discriminator trains on
                    // the same policy samples (ML-Agents' order).
                    let (obs, actions): (Vec<f32>, Vec<f32>) = (
                        segs.iter().flat_map(|s| s.obs.iter().copied()).collect(),
                        segs.iter().flat_map(|s| s.actions.iter().copied()).collect(),
                    );
                    let scored = disc.score(&obs, &actions)?;
                    let mut at = 0;
                    for s in &mut segs {
                        let n = s.steps();
                        s.add_signal(&scored.rewards[at..at + n]);
                        at += n;
                    }
                    disc_metrics = disc.train(&obs, &actions)?.metrics();
                }
                let stats = ppo.update(&segs)?;
                let c = ppo.counters();
                let mut metrics = stats.metrics();
                metrics.extend(disc_metrics);
                (c.updates, c.policy_version, metrics)
            }
            Learner::Sac(sac) => {
                let due = sac.updates_due();
                if due == 0 {
                    return Ok(None);
                }
                let mut last = SacStats::default();
                for _ in 0..due {
                    last = sac.update()?;
                }
                let c = sac.counters();
                (c.updates, c.policy_version, last.metrics())
            }
        };
        self.policy = self.learner.snapshot()?;
        let (updates, policy_version, metrics) = record;
        let record = UpdateRecord { env_steps: self.state.env_steps, updates, policy_version, metrics };
        let every = match self.cfg.algorithm {
            Algorithm::Sac => self.cfg.checkpoint_every * 1000,
            _ => self.cfg.checkpoint_every,
        };
        if updates % every == 0 {
            self.save_checkpoint()?;
        }
        Ok(Some(record))
    }

    /// The episodes finished since the previous call (checkpointed, so a resumed run's
    /// windows continue where they were).
    pub fn episode_window(&mut self) -> EpisodeWindow {
        let e = &self.state.episodes;
        let from = self.state.logged_episodes;
        let mean = |v: &mut dyn ExactSizeIterator<Item = f64>| {
            let n = v.len();
            if n == 0 { f64::NAN } else { v.sum::<f64>() / n as f64 }
        };
        let w = EpisodeWindow {
            total: e.returns.len(),
            return_mean: mean(&mut e.returns[from..].iter().copied()),
            capture_rate: mean(&mut e.captures[from..].iter().map(|&c| f64::from(u8::from(c)))),
        };
        self.state.logged_episodes = w.total;
        w
    }

    /// Ends a run: experience collected since the last PPO update is dropped (a run stops at
    /// its step count, not at an update boundary), so that the final checkpoint can be written.
    pub fn finish(&mut self) {
        let k = self.segments.len();
        self.segments = vec![Segment::default(); k];
    }

    /// Writes a checkpoint now (no-op without a checkpoint folder). PPO runs save only between
    /// updates, when no experience is pending, so that a resume repeats nothing.
    pub fn save_checkpoint(&self) -> anyhow::Result<Option<PathBuf>> {
        let Some(dir) = &self.checkpoints else { return Ok(None) };
        if matches!(self.learner, Learner::Ppo(_)) && self.segments.iter().any(|s| s.steps() > 0) {
            anyhow::bail!("a PPO run checkpoints between updates only");
        }
        let mut ck = self.learner.checkpoint()?;
        if let Some(disc) = &self.disc {
            let d = disc.checkpoint()?;
            ck.sections.push((format!("{DISC_PREFIX}config"), d.config.into_bytes()));
            ck.sections.extend(d.sections.into_iter().map(|(n, b)| (format!("{DISC_PREFIX}{n}"), b)));
        }
        ck.sections.push((
            "run".into(),
            bincode::serde::encode_to_vec(&self.state, bincode::config::standard())
                .expect("run state encodes"),
        ));
        debug_assert_eq!(ck.updates, self.learner.updates());
        Ok(Some(dir.save(&ck)?))
    }
}

#[cfg(test)]
mod tests {
    use mag_actor::pendulum::{Pendulum, PendulumConfig};
    use mag_learner::config::NetConfig;

    use super::*;

    fn small_ppo() -> RunConfig {
        let mut cfg =
            RunConfig::parse("algorithm = \"ppo\"\nscene = \"pendulum\"\nsteps = 2000\n", "test").unwrap();
        cfg.ppo.buffer_size = 128;
        cfg.ppo.batch_size = 32;
        cfg.ppo.kl_delta = 0.0;
        cfg.ppo.policy = NetConfig { hidden: vec![16, 16], ..NetConfig::default() };
        cfg.ppo.critic = cfg.ppo.policy.clone();
        cfg.checkpoint_every = 3;
        cfg
    }

    fn pendulums(k: usize) -> Vec<Pendulum> {
        (0..k).map(|_| Pendulum::new(PendulumConfig::default())).collect()
    }

    fn run_updates<E: Env>(run: &mut SyncRun<E>, updates: u64) {
        while run.learner.updates() < updates {
            run.step().unwrap();
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mag-sync-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_resumed_ppo_run_reaches_exactly_the_weights_of_the_uninterrupted_one() {
        let mut straight = SyncRun::new(small_ppo(), pendulums(1), None, None).unwrap();
        run_updates(&mut straight, 6);

        let dir = tmp("resume");
        let mut first = SyncRun::new(small_ppo(), pendulums(1), None, Some(dir.clone())).unwrap();
        run_updates(&mut first, 3); // checkpoint_every = 3: saved after update 3
        // Work after the checkpoint is lost with the "crash".
        for _ in 0..50 {
            first.step().unwrap();
        }
        drop(first);
        let mut resumed = SyncRun::new(small_ppo(), pendulums(1), None, Some(dir.clone())).unwrap();
        assert_eq!(resumed.learner.updates(), 3);
        run_updates(&mut resumed, 6);
        assert_eq!(resumed.policy().weights, straight.policy().weights);
        assert_eq!(resumed.policy().log_std, straight.policy().log_std);
        assert_eq!(resumed.policy().obs_mean, straight.policy().obs_mean);
        assert_eq!(resumed.episodes(), straight.episodes());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_checkpoint_of_another_network_shape_is_refused_by_name() {
        let dir = tmp("shape");
        let mut run = SyncRun::new(small_ppo(), pendulums(1), None, Some(dir.clone())).unwrap();
        run_updates(&mut run, 3);
        let mut other = small_ppo();
        other.ppo.policy.hidden = vec![32, 32];
        let e = SyncRun::new(other, pendulums(1), None, Some(dir.clone())).err().unwrap();
        let text = format!("{e:#}");
        assert!(text.contains("policy network") && text.contains("32"), "{text}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_sac_run_trains_checkpoints_and_resumes() {
        let mut cfg =
            RunConfig::parse("algorithm = \"sac\"\nscene = \"pendulum\"\nsteps = 400\n", "test").unwrap();
        cfg.sac.warmup_steps = 100;
        cfg.sac.batch_size = 32;
        cfg.sac.actor = NetConfig { hidden: vec![16, 16], ..cfg.sac.actor };
        cfg.sac.critic = cfg.sac.actor.clone();
        cfg.checkpoint_every = 1; // every 1000 env steps; saved explicitly below
        let dir = tmp("sac");
        let mut run = SyncRun::new(cfg.clone(), pendulums(1), None, Some(dir.clone())).unwrap();
        while run.env_steps() < 300 {
            run.step().unwrap();
        }
        assert_eq!(run.learner.updates(), 201);
        run.save_checkpoint().unwrap();
        let weights = run.policy().weights.clone();
        let resumed = SyncRun::new(cfg, pendulums(1), None, Some(dir.clone())).unwrap();
        assert_eq!(resumed.env_steps(), 300);
        assert_eq!(resumed.policy().weights, weights);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
