//! Synchronous in-process training (`mag learn`): one thread steps K environments with the
//! current policy snapshot (the same pure-Rust forward pass actors use) and hands every step to
//! the [`Trainer`], with the discriminator in the same process as its rewarder. No Zenoh and no
//! lag: the reference mode for learning checks, benchmarks and exact resume.
//!
//! Exact resume: a checkpoint holds the trainer's state plus this run's (sampling RNG, for
//! every environment its episode number and the actions taken in it so far, the environments'
//! exploration noise and a recurrent policy's memories) and the
//! discriminator's. Environments are deterministic, so replaying those actions restores them
//! bit for bit.

use anyhow::Context;
use mag_discriminator::gail::Discriminator;
use mag_discriminator::local::LocalRewarder;
use mag_discriminator::record::DiscRecord;
use mag_learner::trainer::{NoRewarder, Outcome, Trainer, Transition, UpdateRecord};
use mag_protocol::checkpoint::{Checkpoint, CheckpointDir};
use mag_protocol::expert::ExpertSet;
use mag_protocol::exploration::Exploration;
use mag_protocol::snapshot::PolicySnapshot;
use mag_sim::acting::{Acting, Choice};
use mag_sim::env::{Env, VecEnv};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::run_config::RunConfig;
use crate::validation::{self, Validation};

/// Prefix of the discriminator's sections inside a run checkpoint (saved with the trainer, so
/// that both resume from the same update).
const DISC_PREFIX: &str = "disc/";

/// This run's own part of a checkpoint.
#[derive(Serialize, Deserialize)]
struct RunState {
    rng: ChaCha8Rng,
    positions: Vec<(u64, Vec<f32>)>,
}

pub struct SyncRun<E: Env> {
    venv: VecEnv<E>,
    trainer: Trainer,
    rewarder: Option<LocalRewarder>,
    policy: PolicySnapshot,
    /// The learner's updates when `policy` was taken.
    policy_updates: u64,
    /// Each environment's memory and exploration noise, checkpointed in sections of their own
    /// ("memory", "exploration"), so that checkpoints from before them resume.
    acting: Acting,
    state: RunState,
    checkpoints: Option<CheckpointDir>,
    /// The periodic evaluations (`[eval] every`), once attached.
    validation: Option<Validation>,
    /// Their state in the checkpoint resumed from, until they are attached.
    resumed_validation: Option<validation::State>,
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
    /// `checkpoints` when there is one. `expert` is required by the GAIL algorithms.
    pub fn new(
        cfg: &RunConfig,
        envs: Vec<E>,
        expert: Option<ExpertSet>,
        checkpoints: Option<CheckpointDir>,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            !cfg.algorithm.uses_gail() || expert.is_some(),
            "algorithm {:?} needs expert demonstrations",
            cfg.algorithm
        );
        let k = envs.len();
        anyhow::ensure!(k >= 1, "a run needs at least one environment");
        let (od, ad) = (envs[0].obs_dim(), envs[0].act_dim());
        let resumed = match &checkpoints {
            Some(dir) => dir.resume("mag learn")?,
            None => None,
        };
        let trainer = Trainer::new(cfg.trainer(), od, ad, expert.as_ref(), resumed.as_ref())?;
        let disc = match expert {
            Some(e) if cfg.algorithm.uses_gail() => Some(match &resumed {
                Some(ck) => Discriminator::resume(cfg.gail.clone(), e, &disc_checkpoint(ck)?)?,
                None => {
                    Discriminator::new(cfg.gail.clone(), e, mag_protocol::seeds::discriminator(cfg.seed))?
                }
            }),
            _ => None,
        };
        let exploration =
            match resumed.as_ref().and_then(|ck| ck.sections.iter().find(|(n, _)| n == "exploration")) {
                Some((_, bytes)) => {
                    bincode::serde::decode_from_slice(bytes, bincode::config::standard())
                        .context("checkpoint section 'exploration'")?
                        .0
                }
                None => Exploration::new(),
            };
        let (venv, state) = match &resumed {
            Some(ck) => {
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
                (VecEnv::resume(envs, cfg.seed, &positions)?, state)
            }
            None => {
                let state = RunState {
                    rng: ChaCha8Rng::seed_from_u64(mag_protocol::seeds::sampling(cfg.seed)),
                    positions: vec![(0, Vec::new()); k],
                };
                (VecEnv::new(envs, cfg.seed)?, state)
            }
        };
        let resumed_validation = match resumed
            .as_ref()
            .and_then(|ck| ck.sections.iter().find(|(n, _)| n == validation::SECTION))
        {
            Some((_, bytes)) => Some(
                bincode::serde::decode_from_slice(bytes, bincode::config::standard())
                    .with_context(|| format!("checkpoint section '{}'", validation::SECTION))?
                    .0,
            ),
            None => None,
        };
        let policy = trainer.snapshot()?;
        let memory = match resumed.as_ref().and_then(|ck| ck.sections.iter().find(|(n, _)| n == "memory")) {
            Some((_, bytes)) => {
                let memory: Vec<f32> = bincode::serde::decode_from_slice(bytes, bincode::config::standard())
                    .context("checkpoint section 'memory'")?
                    .0;
                anyhow::ensure!(
                    memory.len() == k * policy.memory_size(),
                    "checkpoint section 'memory' holds {} floats, {k} environments of a policy with memory \
                     size {} need {}",
                    memory.len(),
                    policy.memory_size(),
                    k * policy.memory_size()
                );
                memory
            }
            // Checkpoints from before memories were kept are of feed-forward policies.
            None => vec![0.0; k * policy.memory_size()],
        };
        Ok(Self {
            policy_updates: trainer.learner().updates(),
            acting: Acting::new(exploration, memory),
            rewarder: disc.map(LocalRewarder::new),
            policy,
            trainer,
            venv,
            state,
            checkpoints,
            validation: None,
            resumed_validation,
        })
    }

    /// Evaluates the policy every `[eval] every` updates from now on, going on from the
    /// evaluations of the checkpoint the run resumed from; writes into `run_dir`.
    pub fn attach_validation(
        &mut self,
        cfg: &RunConfig,
        scene: &mag_sim::scene::Scene,
        run_dir: &mag_protocol::run_dir::RunDir,
    ) -> anyhow::Result<()> {
        let resumed = self.resumed_validation.take();
        self.validation = Validation::new(cfg, scene, run_dir, resumed, self.trainer.learner().updates())?;
        Ok(())
    }

    /// The periodic evaluations, when attached.
    pub fn validation(&self) -> Option<&Validation> {
        self.validation.as_ref()
    }

    pub fn trainer(&self) -> &Trainer {
        &self.trainer
    }

    pub fn env_steps(&self) -> u64 {
        self.trainer.env_steps()
    }

    pub fn policy(&self) -> &PolicySnapshot {
        &self.policy
    }

    /// One step of every environment, and the trainer's work that falls due after it.
    pub fn step(&mut self) -> anyhow::Result<Option<UpdateRecord>> {
        let (k, od, ad) = (self.venv.len(), self.venv.obs_dim(), self.venv.act_dim());
        let choice = if self.trainer.warming_up() { Choice::Uniform } else { Choice::Policy };
        self.acting.step(&self.policy, &mut self.venv, choice, &mut self.state.rng)?;
        let ms = self.policy.memory_size();
        for i in 0..k {
            let step = self.venv.steps()[i];
            let action = &self.acting.actions()[i * ad..(i + 1) * ad];
            self.trainer.step(
                i,
                Transition {
                    obs: &self.acting.obs_before()[i * od..(i + 1) * od],
                    action,
                    reward: step.reward,
                    flags: step.flags(),
                    final_obs: self.venv.final_obs(i),
                    next_obs: &self.venv.obs()[i * od..(i + 1) * od],
                    memory: &self.acting.memory_before()[i * ms..(i + 1) * ms],
                },
            )?;
            let pos = &mut self.state.positions[i];
            if step.done() {
                *pos = (self.venv.episode(i), Vec::new());
            } else {
                pos.1.extend_from_slice(action);
            }
        }
        let outcome = match &mut self.rewarder {
            Some(r) => self.trainer.poll(r)?,
            None => self.trainer.poll(&mut NoRewarder)?,
        };
        // SAC updates after single steps, between its records: the next step acts with them.
        if self.trainer.learner().updates() != self.policy_updates {
            self.policy_updates = self.trainer.learner().updates();
            self.policy = self.trainer.snapshot()?;
        }
        let Outcome::Updated(record) = outcome else { return Ok(None) };
        if let Some(v) = self.validation.as_mut().filter(|v| v.due(record.updates)) {
            v.check(record.updates, record.env_steps, &self.policy)?;
        }
        if record.checkpoint_due {
            self.save_checkpoint()?;
        }
        Ok(Some(record))
    }

    /// Policy steps the discriminator has trained on over the run (0 without one).
    pub fn disc_policy_steps(&self) -> u64 {
        self.rewarder.as_ref().map_or(0, |r| r.disc.counters().policy_steps)
    }

    /// The discriminator's training pass of the last update, once.
    pub fn take_disc_record(&mut self) -> Option<DiscRecord> {
        let r = self.rewarder.as_mut()?;
        let stats = r.last.take()?;
        Some(DiscRecord { counters: r.disc.counters(), stats })
    }

    /// Ends a run: experience collected since the last PPO update is dropped (see
    /// [`Trainer::finish`]), so that the final checkpoint can be written.
    pub fn finish(&mut self) {
        self.trainer.finish();
    }

    /// Writes a checkpoint now (no-op without a checkpoint folder).
    pub fn save_checkpoint(&mut self) -> anyhow::Result<Option<std::path::PathBuf>> {
        let Some(dir) = &self.checkpoints else { return Ok(None) };
        let mut ck = self.trainer.checkpoint()?;
        if let Some(r) = &self.rewarder {
            let d = r.disc.checkpoint()?;
            ck.sections.push((format!("{DISC_PREFIX}config"), d.config.into_bytes()));
            ck.sections.extend(d.sections.into_iter().map(|(n, b)| (format!("{DISC_PREFIX}{n}"), b)));
        }
        ck.sections.push((
            "run".into(),
            bincode::serde::encode_to_vec(&self.state, bincode::config::standard())
                .context("encoding the run state")?,
        ));
        ck.sections.push((
            "exploration".into(),
            bincode::serde::encode_to_vec(self.acting.exploration(), bincode::config::standard())
                .context("encoding the exploration noise")?,
        ));
        ck.sections.push((
            "memory".into(),
            bincode::serde::encode_to_vec(self.acting.memory(), bincode::config::standard())
                .context("encoding the memories")?,
        ));
        if let Some(v) = &self.validation {
            ck.sections.push((
                validation::SECTION.into(),
                bincode::serde::encode_to_vec(v.state(), bincode::config::standard())
                    .context("encoding the periodic evaluations")?,
            ));
        }
        Ok(Some(dir.save(&ck)?))
    }
}

#[cfg(test)]
mod tests {
    use mag_learner::config::{ExplorationNoise, MemoryConfig, NetConfig};
    use mag_sim::pendulum::{Pendulum, PendulumConfig};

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
        while run.trainer().learner().updates() < updates {
            run.step().unwrap();
        }
    }

    fn ckdir(dir: &std::path::Path, cfg: &RunConfig) -> CheckpointDir {
        mag_protocol::run_dir::RunDir::new(dir).checkpoints(cfg.trainer().method.kind())
    }

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("mag-sync-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_resumed_ppo_run_reaches_exactly_the_weights_of_the_uninterrupted_one() {
        // gSDE's noise is redrawn every 7 steps: the checkpoint falls inside an interval, so the
        // resumed run must continue with the saved noise to match. With memory it falls inside
        // episodes, whose memories the resumed run must continue from.
        let memory = Some(MemoryConfig { size: 16, sequence_length: 8 });
        for (exploration, memory) in [
            (ExplorationNoise::Gaussian, None),
            (ExplorationNoise::Gsde, None),
            (ExplorationNoise::Gaussian, memory),
        ] {
            let mut cfg = small_ppo();
            cfg.ppo.exploration = exploration;
            cfg.ppo.gsde_resample_every = 7;
            cfg.ppo.memory = memory;
            let mut straight = SyncRun::new(&cfg, pendulums(2), None, None).unwrap();
            run_updates(&mut straight, 6);

            let dir = tmp("resume");
            let mut first = SyncRun::new(&cfg, pendulums(2), None, Some(ckdir(&dir, &cfg))).unwrap();
            run_updates(&mut first, 3); // checkpoint_every = 3: saved after update 3
            // Work after the checkpoint is lost with the "crash".
            for _ in 0..50 {
                first.step().unwrap();
            }
            drop(first);
            let mut resumed = SyncRun::new(&cfg, pendulums(2), None, Some(ckdir(&dir, &cfg))).unwrap();
            assert_eq!(resumed.trainer().learner().updates(), 3);
            run_updates(&mut resumed, 6);
            assert_eq!(resumed.policy().weights, straight.policy().weights, "{exploration:?} {memory:?}");
            assert_eq!(resumed.policy().log_std, straight.policy().log_std);
            assert_eq!(resumed.policy().obs_mean, straight.policy().obs_mean);
            assert_eq!(resumed.trainer().episodes(), straight.trainer().episodes());
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }

    /// Evaluations fall every `every` updates, the best is kept, and a run resumed from a
    /// checkpoint taken between two evaluations ends with the rows and the best policy of the
    /// uninterrupted run (the crashed run's later rows dropped, the best restored).
    #[test]
    fn periodic_evaluations_keep_the_best_policy_and_a_resumed_run_keeps_the_same() {
        use mag_protocol::run_dir::RunDir;
        let mut cfg = small_ppo();
        cfg.eval = crate::run_config::EvalConfig { every: 2, episodes: 2, steps: 1 };
        let scene = mag_sim::scene::Scene::load("pendulum").unwrap();
        let start = |dir: &std::path::Path| {
            let run_dir = RunDir::new(dir);
            run_dir.create().unwrap();
            let mut run = SyncRun::new(&cfg, pendulums(2), None, Some(ckdir(dir, &cfg))).unwrap();
            run.attach_validation(&cfg, &scene, &run_dir).unwrap();
            (run, run_dir)
        };
        let straight_dir = tmp("validation-straight");
        let (mut straight, straight_files) = start(&straight_dir);
        run_updates(&mut straight, 6);
        let rows = validation::read(&straight_files.validation()).unwrap();
        assert_eq!(rows.iter().map(|r| r.updates).collect::<Vec<_>>(), [2, 4, 6]);
        let top = rows.iter().map(|r| r.score).fold(f64::NEG_INFINITY, f64::max);
        let best = straight.validation().unwrap().best().unwrap();
        assert_eq!(best.score, top);
        let marked: Vec<u64> = rows.iter().filter(|r| r.best == 1).map(|r| r.updates).collect();
        assert_eq!(marked.last(), Some(&best.updates), "the last row marked best is the best");
        let kept = PolicySnapshot::load(&straight_files.best_policy()).unwrap();
        assert_eq!(&kept, &straight.validation().unwrap().state().best.as_ref().unwrap().1);

        let dir = tmp("validation-resumed");
        let (mut first, _) = start(&dir);
        run_updates(&mut first, 5); // evaluated at 2 and 4, checkpoint after 3
        drop(first);
        let (mut resumed, files) = start(&dir);
        assert_eq!(resumed.trainer().learner().updates(), 3);
        let rows_now = validation::read(&files.validation()).unwrap();
        assert_eq!(rows_now.iter().map(|r| r.updates).collect::<Vec<_>>(), [2], "row 4 was lost work");
        run_updates(&mut resumed, 6);
        let text = |f: &RunDir| std::fs::read_to_string(f.validation()).unwrap();
        assert_eq!(text(&files), text(&straight_files), "the same rows (NaN where Pendulum has no capture)");
        assert_eq!(PolicySnapshot::load(&files.best_policy()).unwrap(), kept);
        std::fs::remove_dir_all(&straight_dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_checkpoint_of_another_network_shape_is_refused_by_name() {
        let dir = tmp("shape");
        let mut run =
            SyncRun::new(&small_ppo(), pendulums(1), None, Some(ckdir(&dir, &small_ppo()))).unwrap();
        run_updates(&mut run, 3);
        let mut other = small_ppo();
        other.ppo.policy.hidden = vec![32, 32];
        let e = SyncRun::new(&other, pendulums(1), None, Some(ckdir(&dir, &other))).err().unwrap();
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
        let mut run = SyncRun::new(&cfg, pendulums(1), None, Some(ckdir(&dir, &cfg))).unwrap();
        while run.env_steps() < 300 {
            run.step().unwrap();
        }
        assert_eq!(run.trainer().learner().updates(), 201);
        run.save_checkpoint().unwrap();
        let weights = run.policy().weights.clone();
        let resumed = SyncRun::new(&cfg, pendulums(1), None, Some(ckdir(&dir, &cfg))).unwrap();
        assert_eq!(resumed.env_steps(), 300);
        assert_eq!(resumed.policy().weights, weights);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
