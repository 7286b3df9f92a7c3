//! `mag learn`: a synchronous in-process training run (no Zenoh), writing a run folder (see
//! [`RunDir`]): `config.toml` (resolved), `metrics.csv`, `disc-metrics.csv` (GAIL and MAG),
//! `checkpoints/`, `policy.magpol` and `summary.json`.
//! Started again on the same folder it resumes from the newest checkpoint.

use std::path::{Path, PathBuf};

use clap::Args;
use indicatif::ProgressBar;
use mag_discriminator::record::DiscRecord;
use mag_learner::trainer::{MetricsLog, UpdateRecord};
use mag_protocol::expert::ExpertSet;
use mag_protocol::run_dir::RunDir;
use mag_protocol::snapshot::PolicySnapshot;
use mag_sim::auv_env::{AuvEnv, AuvModel, Mode};
use mag_sim::env::Env;
use mag_sim::eval::Trace;
use mag_sim::pendulum::Pendulum;
use mag_sim::scene::Scene;

use crate::run_config::{Algorithm, Overrides, RunConfig};
use crate::run_end::{self, FinalTest};
use crate::summary::RunSummary;
use crate::sync_run::SyncRun;

#[derive(Args, Debug)]
pub struct LearnArgs {
    /// Run config (TOML); see `configs/runs/`.
    #[arg(long)]
    config: PathBuf,
    /// Overrides the config's algorithm.
    #[arg(long, value_enum)]
    algorithm: Option<Algorithm>,
    /// Overrides the config's scene.
    #[arg(long)]
    scene: Option<String>,
    /// Overrides the config's env steps.
    #[arg(long)]
    steps: Option<u64>,
    /// Overrides the config's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Overrides the config's number of environments.
    #[arg(long)]
    envs: Option<u32>,
    /// Sets a config value before it is checked: a dotted path and a TOML value, e.g.
    /// `ppo.learning_rate=1e-4` or `ppo.policy.hidden=[64,64]` (repeatable; recorded in the run
    /// folder's `config.toml`). The named flags above win over it.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<crate::setting::Setting>,
    /// Run folder.
    #[arg(long, default_value = "runs/learn")]
    out: PathBuf,
    /// Monte Carlo evaluation of the final policy: episodes (0 to skip).
    #[arg(long, default_value_t = 10)]
    eval_episodes: u32,
    /// Steps per evaluation episode (AUV scenes).
    #[arg(long, default_value_t = 2000)]
    eval_steps: u32,
}

pub fn run(a: LearnArgs) -> anyhow::Result<()> {
    let o = Overrides {
        sets: a.sets,
        algorithm: a.algorithm,
        scene: a.scene,
        steps: a.steps,
        seed: a.seed,
        envs: a.envs,
        actors: None,
    };
    let cfg = RunConfig::load_with(&a.config, &o)?;
    let scene = Scene::load(&cfg.scene)?;
    let test = (a.eval_episodes > 0).then_some(FinalTest { episodes: a.eval_episodes, steps: a.eval_steps });
    let bar = crate::progress::bar(cfg.steps);
    learn(&cfg, &scene, &a.out, test, &bar)?;
    bar.finish_and_clear();
    println!("wrote {}", RunDir::new(&a.out).summary().display());
    Ok(())
}

/// Trains `cfg` in the run folder `out` (resuming from its checkpoints), tests the final
/// policy and writes `summary.json`, showing its env steps on `bar`. Returns the summary and,
/// in AUV scenes, the first test episode's trace.
pub fn learn(
    cfg: &RunConfig,
    scene: &Scene,
    out: &Path,
    test: Option<FinalTest>,
    bar: &ProgressBar,
) -> anyhow::Result<(RunSummary, Option<Trace>)> {
    let run_dir = RunDir::new(out);
    run_end::begin(&run_dir, cfg)?;
    let k = cfg.envs as usize;
    let (policy, summary) = match scene {
        Scene::Auv(sc) => {
            let model = AuvModel::new(sc);
            let envs = (0..k).map(|_| AuvEnv::new(model.clone(), Mode::Training)).collect();
            let expert = if cfg.algorithm.uses_gail() {
                Some(crate::demo::expert_set(cfg, scene, &run_dir)?)
            } else {
                None
            };
            train(cfg, scene, envs, expert, &run_dir, bar)?
        }
        Scene::Pendulum(pc) => {
            anyhow::ensure!(!cfg.algorithm.uses_gail(), "pendulum has no expert: use ppo or sac");
            let envs = (0..k).map(|_| Pendulum::new(pc.clone())).collect();
            train(cfg, scene, envs, None, &run_dir, bar)?
        }
    };
    run_end::conclude(&run_dir, cfg, scene, summary, test.map(|t| (t, policy)))
}

/// Trains to `cfg.steps`, writing metrics, checkpoints, the policy and (with `[eval] every`)
/// the periodic evaluations and the best policy; returns the policy and
/// the run's summary without its evaluation.
fn train<E: Env>(
    cfg: &RunConfig,
    scene: &Scene,
    envs: Vec<E>,
    expert: Option<ExpertSet>,
    run_dir: &RunDir,
    bar: &ProgressBar,
) -> anyhow::Result<(PolicySnapshot, RunSummary)> {
    let ckdir = run_dir.checkpoints(cfg.trainer().method.kind());
    let mut run = SyncRun::new(cfg, envs, expert, Some(ckdir))?;
    run.attach_validation(cfg, scene, run_dir)?;
    let resumed_at = Some(run.env_steps()).filter(|s| *s > 0);
    let (learner_tb, disc_tb) = (run_dir.tensorboard("learner"), run_dir.tensorboard("discriminator"));
    let mut metrics =
        MetricsLog::open(&run_dir.metrics(), &learner_tb, "learner", UpdateRecord::STEP, resumed_at)?;
    let mut disc_metrics = if cfg.algorithm.uses_gail() {
        let at = resumed_at.map(|_| run.disc_policy_steps());
        Some(MetricsLog::open(&run_dir.disc_metrics(), &disc_tb, "discriminator", DiscRecord::STEP, at)?)
    } else {
        None
    };
    bar.set_length(cfg.steps);
    bar.set_position(run.env_steps());
    while !run.trainer().finished() {
        let Some(rec) = run.step()? else { continue };
        metrics.write(&rec.values())?;
        if let (Some(w), Some(d)) = (disc_metrics.as_mut(), run.take_disc_record()) {
            w.write(&d.values())?;
        }
        bar.set_position(rec.env_steps.min(cfg.steps));
        bar.set_message(crate::progress::message(
            rec.policy_version,
            rec.episodes as u64,
            rec.episodic_return,
            rec.capture_rate,
            rec.sps,
        ));
    }
    run.finish();
    run.save_checkpoint()?;
    let policy = run.policy().clone();
    policy.save(&run_dir.policy())?;
    Ok((policy, RunSummary::new(cfg, run.trainer().summary())))
}
