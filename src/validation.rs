//! Periodic evaluation during training (`[eval] every`): the policy of every N-th update is
//! tested on validation seeds, every result is a row of `validation.csv`, and the best policy so
//! far is kept as `policy-best.magpol`, as rl-zoo's evaluation callback does. Learning curves of
//! adversarial imitation are not monotone: MAG on some seeds captures the target and later loses
//! the way of holding it, and the last policy is then not the run's best.
//!
//! The state (the best so far and its policy) travels in the run's checkpoints, so a resumed run
//! keeps exactly the best the uninterrupted one would; rows of updates after the checkpoint it
//! resumed from are dropped from `validation.csv` when it starts.

use std::path::PathBuf;

use anyhow::Context;
use mag_protocol::run_dir::RunDir;
use mag_protocol::snapshot::PolicySnapshot;
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_sim::eval::{EvalSettings, evaluate};
use mag_sim::pendulum::Pendulum;
use mag_sim::scene::Scene;
use mag_sim::snapshot_policy::{SnapshotPolicy, deterministic_returns};
use serde::{Deserialize, Serialize};

use crate::run_config::{EvalConfig, RunConfig};
use crate::summary::Check;

/// Name of the checkpoint section holding [`State`].
pub const SECTION: &str = "validation";

/// What a resumed run needs to go on as the uninterrupted one.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct State {
    /// Updates at the last evaluation (0 before the first).
    pub last_updates: u64,
    /// The best evaluation so far and its policy.
    pub best: Option<(Check, PolicySnapshot)>,
}

/// The periodic evaluations of one run.
pub struct Validation {
    cfg: EvalConfig,
    /// Updates between evaluations (SAC counts in thousands, as checkpoints).
    interval: u64,
    scene: Scene,
    seed: u64,
    csv: PathBuf,
    best_file: PathBuf,
    state: State,
}

impl Validation {
    /// The run's evaluations, or none when `[eval] every` is 0. `resumed` is the state from the
    /// checkpoint the run resumes from; `resumed_updates` that checkpoint's updates.
    pub fn new(
        cfg: &RunConfig,
        scene: &Scene,
        run_dir: &RunDir,
        resumed: Option<State>,
        resumed_updates: u64,
    ) -> anyhow::Result<Option<Self>> {
        if cfg.eval.every == 0 {
            return Ok(None);
        }
        let interval = if cfg.algorithm.on_policy() { cfg.eval.every } else { cfg.eval.every * 1000 };
        let v = Self {
            cfg: cfg.eval.clone(),
            interval,
            scene: scene.clone(),
            seed: mag_protocol::seeds::validation(cfg.seed),
            csv: run_dir.validation(),
            best_file: run_dir.best_policy(),
            state: resumed.unwrap_or_default(),
        };
        v.truncate_after(resumed_updates)?;
        if let Some((_, policy)) = &v.state.best {
            policy.save(&v.best_file)?;
        }
        Ok(Some(v))
    }

    pub fn state(&self) -> &State {
        &self.state
    }

    /// The best evaluation so far.
    pub fn best(&self) -> Option<Check> {
        self.state.best.as_ref().map(|(c, _)| *c)
    }

    /// Whether an update record with `updates` falls on the cadence.
    pub fn due(&self, updates: u64) -> bool {
        updates / self.interval > self.state.last_updates / self.interval
    }

    /// Tests `policy`, appends the result to `validation.csv` and keeps the policy when it is
    /// the best so far.
    pub fn check(&mut self, updates: u64, env_steps: u64, policy: &PolicySnapshot) -> anyhow::Result<Check> {
        let check = self.test(updates, env_steps, policy)?;
        self.state.last_updates = updates;
        let better = self.best().is_none_or(|b| check.score > b.score);
        if better {
            policy.save(&self.best_file)?;
            self.state.best = Some((check, policy.clone()));
        }
        self.append(&check, better)?;
        Ok(check)
    }

    fn test(&self, updates: u64, env_steps: u64, snapshot: &PolicySnapshot) -> anyhow::Result<Check> {
        let (episodes, steps, seed) = (self.cfg.episodes, self.cfg.steps, self.seed);
        let (score, capture_rate, after_capture_d) = match &self.scene {
            Scene::Auv(sc) => {
                let mut policy =
                    SnapshotPolicy::new("validation".into(), snapshot.clone(), AUV_OBS_DIM, AUV_ACT_DIM)
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                let settings = EvalSettings { episodes, steps, seed };
                let (report, _) = evaluate(sc, self.scene.config_hash(), &mut policy, None, settings)
                    .context("the periodic evaluation")?;
                let p = &report.pooled;
                let after = p.after_capture.as_ref().map_or(f64::NAN, |a| a.mean_distance);
                (-p.tracking.mean_distance, p.capture_rate, after)
            }
            Scene::Pendulum(pc) => {
                let returns = deterministic_returns(snapshot, Pendulum::new(pc.clone()), episodes, seed)?;
                (returns.iter().sum::<f64>() / returns.len().max(1) as f64, f64::NAN, f64::NAN)
            }
        };
        Ok(Check { updates, env_steps, score, capture_rate, after_capture_d })
    }

    fn append(&self, c: &Check, best: bool) -> anyhow::Result<()> {
        let err = || format!("writing {}", self.csv.display());
        let fresh = !self.csv.exists();
        let file = std::fs::OpenOptions::new().create(true).append(true).open(&self.csv).with_context(err)?;
        let mut w = csv::WriterBuilder::new().has_headers(fresh).from_writer(file);
        w.serialize(Row::of(c, best)).with_context(err)?;
        w.flush().with_context(err)
    }

    /// Drops the rows of updates after `updates` (work a crash lost, redone by the resumed run).
    fn truncate_after(&self, updates: u64) -> anyhow::Result<()> {
        if !self.csv.exists() {
            return Ok(());
        }
        let rows = read(&self.csv)?;
        let kept: Vec<&Row> = rows.iter().filter(|r| r.updates <= updates).collect();
        if kept.len() == rows.len() {
            return Ok(());
        }
        let err = || format!("writing {}", self.csv.display());
        let mut w = csv::Writer::from_path(&self.csv).with_context(err)?;
        for r in kept {
            w.serialize(r).with_context(err)?;
        }
        w.flush().with_context(err)
    }
}

/// A row of `validation.csv`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub updates: u64,
    pub env_steps: u64,
    pub score: f64,
    pub capture_rate: f64,
    pub after_capture_d: f64,
    /// 1 when this evaluation became the best so far.
    pub best: u8,
}

impl Row {
    /// The evaluation this row records.
    pub fn check(&self) -> Check {
        Check {
            updates: self.updates,
            env_steps: self.env_steps,
            score: self.score,
            capture_rate: self.capture_rate,
            after_capture_d: self.after_capture_d,
        }
    }

    fn of(c: &Check, best: bool) -> Self {
        Row {
            updates: c.updates,
            env_steps: c.env_steps,
            score: c.score,
            capture_rate: c.capture_rate,
            after_capture_d: c.after_capture_d,
            best: u8::from(best),
        }
    }
}

/// The rows of a `validation.csv`.
pub fn read(path: &std::path::Path) -> anyhow::Result<Vec<Row>> {
    let mut r = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    r.deserialize()
        .enumerate()
        .map(|(i, row)| row.with_context(|| format!("{} row {}", path.display(), i + 2)))
        .collect()
}
