//! The training core of every run: a [`Trainer`] takes experience (an in-process run's steps or
//! an actor's chunks), owns the update cadence, the checkpoint cadence and the episode
//! statistics, asks a [`Rewarder`] for GAIL rewards before each PPO update, and returns what
//! each update did. It does no I/O: `mag learn` drives it from environments in the same thread,
//! the learner service from chunks that arrive over Zenoh, and both write what it returns.
//!
//! Cadence, the same for both drivers:
//! - PPO updates once `buffer_size` steps are collected, on every step collected since the
//!   previous update; SAC runs the updates due after every single step.
//! - A record (one row of `metrics.csv`) per PPO update, and for SAC per 1000 env steps.
//! - A checkpoint falls due every `checkpoint_every` updates (SAC: thousands of updates).
//! - The run ends once `steps` env steps are collected; a partial PPO buffer is not trained on.
//!
//! Error policy: everything the learner refuses ([`LearnerError`]) and every rewarder failure
//! stops the trainer's caller, which keeps its last checkpoint; a rewarder that answers with the
//! wrong number of rewards is an error too, never a silent misalignment.

mod algorithm;
mod episodes;
mod events;
mod record;
mod rewarder;
mod summary;

use std::time::Instant;

use mag_protocol::checkpoint::Checkpoint;
use mag_protocol::expert::ExpertSet;
use mag_protocol::message::{TERMINATED, TrajectoryChunk};
use mag_protocol::snapshot::PolicySnapshot;
use mag_protocol::stats::Spread;
use serde::{Deserialize, Serialize};

pub use algorithm::{Learner, Method};
pub use episodes::{EpisodeLog, StreamId, Window};
pub use record::{MetricsFileError, MetricsLog, UpdateRecord};
pub use rewarder::{NoRewarder, Rewarder, RewarderError};
pub use summary::TrainingSummary;

use crate::error::LearnerError;
use crate::sac::SacStats;
use crate::segment::Segment;

/// Env steps between two SAC records.
const SAC_RECORD_STEPS: u64 = 1000;
/// The checkpoint section that holds the trainer's own state.
const SECTION: &str = "trainer";

/// A run's training settings.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainerConfig {
    pub method: Method,
    /// Env steps to collect.
    pub steps: u64,
    /// Updates between checkpoints; SAC counts in thousands of updates.
    pub checkpoint_every: u64,
    /// Run seed (the learner's weights and its own generator derive from it).
    pub seed: u64,
}

impl TrainerConfig {
    /// Updates between checkpoints.
    pub fn checkpoint_interval(&self) -> u64 {
        let every = self.checkpoint_every.max(1);
        match self.method {
            Method::Ppo { .. } => every,
            Method::Sac(_) => every * 1000,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TrainerError {
    #[error(transparent)]
    Learner(#[from] LearnerError),
    #[error("the rewarder: {0}")]
    Rewarder(RewarderError),
    #[error("the rewarder gave {found} rewards for a buffer of {expected} steps")]
    RewardCount { found: usize, expected: usize },
    #[error("checkpoint section '{SECTION}': {0}")]
    State(String),
}

/// One step of one environment, for in-process runs.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    pub obs: &'a [f32],
    /// The action as sampled (before the environment's clipping).
    pub action: &'a [f32],
    pub reward: f32,
    /// [`TERMINATED`] / [`mag_protocol::message::TRUNCATED`] bits.
    pub flags: u8,
    /// The observation the step ended in (the episode's final one when it ended).
    pub final_obs: &'a [f32],
    /// The observation the environment goes on from (after a reset, when the episode ended).
    pub next_obs: &'a [f32],
    /// The acting policy's memory before the step (empty for a policy without memory).
    pub memory: &'a [f32],
}

/// What a [`Trainer::poll`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Nothing fell due.
    Collecting,
    Updated(UpdateRecord),
    /// The rewarder was told to stop while it waited; the buffer stays pending.
    Interrupted,
}

/// What the trainer keeps across restarts besides the learner's own state.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct TrainerState {
    episodes: EpisodeLog,
    env_steps: u64,
    /// SAC: the env steps at which the next record falls due.
    next_record: u64,
    wall_time_s: f64,
}

pub struct Trainer {
    cfg: TrainerConfig,
    learner: Learner,
    state: TrainerState,
    /// PPO experience collected since the last update: in-process runs one segment per
    /// environment, the learner service one per chunk.
    segments: Vec<Segment>,
    collected: usize,
    /// SAC: updates run and their last statistics since the previous record.
    sac_updates: u64,
    sac_stats: SacStats,
    /// Updates at the previous checkpoint decision.
    checked_updates: u64,
    started: Instant,
    steps_at_start: u64,
    wall_before: f64,
}

impl Trainer {
    /// A fresh trainer, or the one of `checkpoint` when given. `expert` feeds PPO's
    /// behavioural-cloning term (`bc_strength` > 0).
    pub fn new(
        cfg: TrainerConfig,
        obs_dim: usize,
        act_dim: usize,
        expert: Option<&ExpertSet>,
        checkpoint: Option<&Checkpoint>,
    ) -> Result<Self, TrainerError> {
        let (learner, state) = match checkpoint {
            Some(ck) => {
                let learner = Learner::resume(&cfg.method, obs_dim, act_dim, ck, expert)?;
                let bytes = ck.section(SECTION).map_err(|e| TrainerError::State(e.to_string()))?;
                let state: TrainerState =
                    bincode::serde::decode_from_slice(bytes, bincode::config::standard())
                        .map_err(|e| TrainerError::State(e.to_string()))?
                        .0;
                (learner, state)
            }
            None => {
                let learner = Learner::new(&cfg.method, obs_dim, act_dim, cfg.seed, expert)?;
                (learner, TrainerState { next_record: SAC_RECORD_STEPS, ..TrainerState::default() })
            }
        };
        Ok(Self {
            checked_updates: learner.updates(),
            steps_at_start: state.env_steps,
            wall_before: state.wall_time_s,
            started: Instant::now(),
            cfg,
            learner,
            state,
            segments: Vec::new(),
            collected: 0,
            sac_updates: 0,
            sac_stats: SacStats::default(),
        })
    }

    pub fn config(&self) -> &TrainerConfig {
        &self.cfg
    }

    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// Env steps collected, trained on or pending.
    pub fn env_steps(&self) -> u64 {
        self.state.env_steps
    }

    /// PPO steps collected since the last update.
    pub fn pending_steps(&self) -> usize {
        self.collected
    }

    pub fn episodes(&self) -> &EpisodeLog {
        &self.state.episodes
    }

    /// The run has collected its steps.
    pub fn finished(&self) -> bool {
        self.state.env_steps >= self.cfg.steps
    }

    /// SAC's warm-up, when actions are uniform random rather than the policy's.
    pub fn warming_up(&self) -> bool {
        matches!(&self.learner, Learner::Sac(s) if s.warming_up())
    }

    pub fn snapshot(&self) -> Result<PolicySnapshot, TrainerError> {
        Ok(self.learner.snapshot()?)
    }

    /// One step of in-process environment `env`; its PPO segment grows until the next update.
    pub fn step(&mut self, env: usize, t: Transition<'_>) -> Result<(), TrainerError> {
        self.state.episodes.record((0, 0, env as u32), t.reward, t.flags);
        self.state.env_steps += 1;
        match &mut self.learner {
            Learner::Ppo(_) => {
                if self.segments.len() <= env {
                    self.segments.resize(env + 1, Segment::default());
                }
                let seg = &mut self.segments[env];
                if seg.flags.is_empty() {
                    seg.memory = t.memory.to_vec();
                }
                seg.obs.extend_from_slice(t.obs);
                seg.actions.extend_from_slice(t.action);
                seg.rewards.push(t.reward);
                seg.flags.push(t.flags);
                if t.flags != 0 {
                    seg.final_obs.extend_from_slice(t.final_obs);
                }
                seg.next_obs.clear();
                seg.next_obs.extend_from_slice(t.next_obs);
                self.collected += 1;
            }
            Learner::Sac(_) => {
                self.sac_step(t.obs, t.action, t.reward, t.flags & TERMINATED != 0, t.final_obs)?
            }
        }
        Ok(())
    }

    /// Versions are monotone within a run: the next update's version is above `version` (the
    /// newest one seen on the network, which a resumed learner's predecessor may have broadcast
    /// after its last checkpoint).
    pub fn raise_policy_version(&mut self, version: u64) {
        self.learner.raise_policy_version(version);
    }

    /// A validated chunk of an actor's stream: one PPO segment, or SAC's transitions in order.
    pub fn chunk(&mut self, c: &TrajectoryChunk) -> Result<(), TrainerError> {
        let stream = (c.actor, c.incarnation, c.env);
        let n = c.steps();
        for t in 0..n {
            self.state.episodes.record(stream, c.rewards[t], c.flags[t]);
        }
        self.state.env_steps += n as u64;
        match &self.learner {
            Learner::Ppo(_) => {
                self.segments.push(Segment::from_chunk(c));
                self.collected += n;
            }
            Learner::Sac(_) => {
                let (od, ad) = (c.obs_dim as usize, c.act_dim as usize);
                let mut done = 0;
                for t in 0..n {
                    let next: &[f32] = if c.flags[t] != 0 {
                        done += 1;
                        &c.final_obs[(done - 1) * od..done * od]
                    } else if t + 1 < n {
                        &c.obs[(t + 1) * od..(t + 2) * od]
                    } else {
                        &c.next_obs
                    };
                    let (obs, act) = (&c.obs[t * od..(t + 1) * od], &c.actions[t * ad..(t + 1) * ad]);
                    self.sac_step(obs, act, c.rewards[t], c.flags[t] & TERMINATED != 0, next)?;
                }
            }
        }
        Ok(())
    }

    fn sac_step(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        terminal: bool,
        next_obs: &[f32],
    ) -> Result<(), TrainerError> {
        let Learner::Sac(sac) = &mut self.learner else { unreachable!("SAC steps go to SAC") };
        sac.observe(obs, action, reward, terminal, next_obs)?;
        for _ in 0..sac.updates_due() {
            self.sac_stats = sac.update()?;
            self.sac_updates += 1;
        }
        Ok(())
    }

    /// Runs what fell due after the experience given so far: a PPO update once its buffer is
    /// full (scored by `rewarder` first when the method has a GAIL signal), a SAC record once
    /// its 1000 steps have passed.
    pub fn poll(&mut self, rewarder: &mut dyn Rewarder) -> Result<Outcome, TrainerError> {
        let stats = match &mut self.learner {
            Learner::Ppo(ppo) => {
                if self.collected < ppo.config().buffer_size as usize {
                    return Ok(Outcome::Collecting);
                }
                let mut segs = std::mem::take(&mut self.segments);
                let mut gail = None;
                if self.cfg.method.scored() {
                    let obs: Vec<f32> = segs.iter().flat_map(|s| s.obs.iter().copied()).collect();
                    let actions: Vec<f32> = segs.iter().flat_map(|s| s.actions.iter().copied()).collect();
                    let Some(rewards) = rewarder.rewards(&obs, &actions).map_err(TrainerError::Rewarder)?
                    else {
                        self.segments = segs;
                        return Ok(Outcome::Interrupted);
                    };
                    if rewards.len() != self.collected {
                        return Err(TrainerError::RewardCount {
                            found: rewards.len(),
                            expected: self.collected,
                        });
                    }
                    let mut at = 0;
                    for s in &mut segs {
                        let n = s.steps();
                        s.add_signal(&rewards[at..at + n]);
                        at += n;
                    }
                    gail = Some(rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / rewards.len() as f64);
                }
                self.collected = 0;
                let mut stats = ppo.update(&segs)?.metrics();
                if let Some(mean) = gail {
                    stats.push(("gail_reward_mean".to_string(), mean));
                }
                stats
            }
            Learner::Sac(_) => {
                if self.sac_updates == 0 || self.state.env_steps < self.state.next_record {
                    return Ok(Outcome::Collecting);
                }
                self.state.next_record += SAC_RECORD_STEPS;
                self.sac_updates = 0;
                self.sac_stats.metrics()
            }
        };
        let updates = self.learner.updates();
        let every = self.cfg.checkpoint_interval();
        let checkpoint_due = updates / every > self.checked_updates / every;
        self.checked_updates = updates;
        let window = self.state.episodes.window();
        self.state.wall_time_s = self.wall_time_s();
        Ok(Outcome::Updated(UpdateRecord {
            env_steps: self.state.env_steps,
            updates,
            policy_version: self.learner.policy_version(),
            episodes: window.episodes,
            episodic_return: window.episodic_return,
            capture_rate: window.capture_rate,
            sps: self.sps(),
            wall_time_s: self.state.wall_time_s,
            stats,
            checkpoint_due,
        }))
    }

    fn wall_time_s(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    fn sps(&self) -> f64 {
        (self.state.env_steps - self.steps_at_start) as f64 / self.started.elapsed().as_secs_f64().max(1e-9)
    }

    /// Ends the run: PPO experience collected since the last update is dropped (a run ends at
    /// its step count, not at an update boundary), so the final checkpoint repeats nothing on
    /// resume. Returns the steps dropped.
    pub fn finish(&mut self) -> usize {
        self.segments.clear();
        std::mem::take(&mut self.collected)
    }

    /// The learner's checkpoint with the trainer's own section. PPO checkpoints between updates
    /// only, when no experience is pending, so that a resume repeats nothing.
    pub fn checkpoint(&mut self) -> Result<Checkpoint, TrainerError> {
        if self.collected > 0 {
            return Err(TrainerError::State("a PPO run checkpoints between updates only".into()));
        }
        self.state.wall_time_s = self.wall_time_s();
        let mut ck = self.learner.checkpoint()?;
        let state = bincode::serde::encode_to_vec(&self.state, bincode::config::standard())
            .map_err(|e| TrainerError::State(e.to_string()))?;
        ck.sections.push((SECTION.into(), state));
        Ok(ck)
    }

    pub fn summary(&self) -> TrainingSummary {
        let e = &self.state.episodes;
        TrainingSummary {
            env_steps: self.state.env_steps,
            steps_target: self.cfg.steps,
            finished: self.finished(),
            updates: self.learner.updates(),
            policy_version: self.learner.policy_version(),
            episodes: e.finished(),
            training_reward: Spread::of(e.returns.iter().copied()),
            training_capture_rate: e.capture_rate(),
            wall_time_s: self.wall_time_s(),
            sps: self.sps(),
        }
    }
}

#[cfg(test)]
mod tests {
    use mag_protocol::floats::Floats;
    use mag_protocol::message::TRUNCATED;

    use super::*;
    use crate::config::{NetConfig, PpoConfig, SacConfig};
    use crate::ppo::Signal;

    const OD: usize = 3;

    fn ppo(steps: u64) -> TrainerConfig {
        let cfg = PpoConfig {
            max_steps: steps,
            buffer_size: 64,
            batch_size: 32,
            epochs: 1,
            policy: NetConfig { hidden: vec![8], ..NetConfig::default() },
            critic: NetConfig { hidden: vec![8], ..NetConfig::default() },
            ..PpoConfig::default()
        };
        let signals = vec![Signal { name: "extrinsic".into(), gamma: 0.9, bootstrap_terminals: false }];
        TrainerConfig { method: Method::Ppo { cfg, signals }, steps, checkpoint_every: 2, seed: 3 }
    }

    /// Step `t` of a made-up stream: an episode of 10 steps, truncated, the last one rewarded.
    fn obs(t: usize) -> Vec<f32> {
        (0..OD).map(|i| ((t * 7 + i) % 11) as f32 / 11.0 - 0.5).collect()
    }
    fn flags(t: usize) -> u8 {
        if t % 10 == 9 { TRUNCATED } else { 0 }
    }

    fn chunk(from: usize, n: usize) -> TrajectoryChunk {
        let steps: Vec<usize> = (from..from + n).collect();
        TrajectoryChunk {
            run: "r".into(),
            actor: 1,
            incarnation: 2,
            env: 0,
            seq: (from / n) as u64,
            first_step: from as u64,
            first_episode: (from / 10) as u64,
            policy_version: 0,
            obs_dim: OD as u32,
            act_dim: 1,
            obs: Floats(steps.iter().flat_map(|&t| obs(t)).collect()),
            actions: Floats(steps.iter().map(|&t| (t % 3) as f32 - 1.0).collect()),
            log_probs: Floats(vec![0.0; n]),
            rewards: Floats(steps.iter().map(|&t| if flags(t) != 0 { 1.0 } else { 0.0 }).collect()),
            flags: steps.iter().map(|&t| flags(t)).collect(),
            final_obs: Floats(steps.iter().filter(|&&t| flags(t) != 0).flat_map(|&t| obs(t + 1)).collect()),
            next_obs: Floats(obs(from + n)),
            memory: Floats::default(),
        }
    }

    /// (updates, checkpoint due) of every record of a run fed `total` steps.
    fn records(
        t: &mut Trainer,
        mut feed: impl FnMut(&mut Trainer, usize) -> usize,
        total: usize,
    ) -> Vec<(u64, bool)> {
        let (mut out, mut at) = (Vec::new(), 0);
        while at < total && !t.finished() {
            at += feed(t, at);
            if let Outcome::Updated(r) = t.poll(&mut NoRewarder).unwrap() {
                out.push((r.updates, r.checkpoint_due));
            }
        }
        out
    }

    #[test]
    fn steps_and_chunks_fall_due_alike_and_the_run_ends_at_its_collected_steps() {
        let mut by_steps = Trainer::new(ppo(300), OD, 1, None, None).unwrap();
        let stepped = records(
            &mut by_steps,
            |tr, t| {
                let (o, next) = (obs(t), obs(t + 1));
                let a = [(t % 3) as f32 - 1.0];
                let reward = if flags(t) != 0 { 1.0 } else { 0.0 };
                let tr_ = Transition {
                    obs: &o,
                    action: &a,
                    reward,
                    flags: flags(t),
                    final_obs: &next,
                    next_obs: &next,
                    memory: &[],
                };
                tr.step(0, tr_).unwrap();
                1
            },
            1000,
        );
        let mut by_chunks = Trainer::new(ppo(300), OD, 1, None, None).unwrap();
        let chunked = records(
            &mut by_chunks,
            |tr, t| {
                tr.chunk(&chunk(t, 16)).unwrap();
                16
            },
            1000,
        );
        // 300 steps in 64-step buffers: 4 updates, a checkpoint due after the 2nd and the 4th.
        let expected = vec![(1, false), (2, true), (3, false), (4, true)];
        assert_eq!(stepped, expected);
        assert_eq!(chunked, expected);
        assert_eq!(by_steps.env_steps(), 300);
        assert_eq!(by_chunks.env_steps(), 304, "a chunk is taken whole");
        assert_eq!(by_steps.finish(), 300 - 4 * 64, "the partial buffer is dropped");
        assert_eq!(by_steps.episodes().returns, by_chunks.episodes().returns[..30].to_vec());
        assert!(by_steps.episodes().captures.iter().all(|c| !c), "truncations are no captures");
        let ck = by_steps.checkpoint().unwrap();
        let resumed = Trainer::new(ppo(300), OD, 1, None, Some(&ck)).unwrap();
        assert_eq!(resumed.env_steps(), 300);
        assert_eq!(resumed.episodes(), by_steps.episodes());
    }

    #[test]
    fn sac_records_every_1000_steps_and_checkpoints_every_thousand_updates() {
        let cfg = SacConfig {
            warmup_steps: 100,
            batch_size: 16,
            update_every: 1,
            updates_per_step: 1,
            actor: NetConfig { hidden: vec![8], ..NetConfig::default() },
            critic: NetConfig { hidden: vec![8], ..NetConfig::default() },
            ..SacConfig::default()
        };
        let tc = TrainerConfig { method: Method::Sac(cfg), steps: 2500, checkpoint_every: 1, seed: 1 };
        let mut t = Trainer::new(tc, OD, 1, None, None).unwrap();
        let mut seen = Vec::new();
        for s in 0..2500 {
            let (o, next) = (obs(s), obs(s + 1));
            let tr = Transition {
                obs: &o,
                action: &[0.5],
                reward: 0.0,
                flags: flags(s),
                final_obs: &next,
                next_obs: &next,
                memory: &[],
            };
            t.step(0, tr).unwrap();
            if let Outcome::Updated(r) = t.poll(&mut NoRewarder).unwrap() {
                seen.push((r.env_steps, r.checkpoint_due));
            }
        }
        // One update a step from step 100 on: 901 updates by step 1000, 1901 by step 2000.
        assert_eq!(seen, vec![(1000, false), (2000, true)]);
        assert_eq!(t.learner().updates(), 2401);
    }
}
