//! `mag learn`: a synchronous in-process training run (no Zenoh), writing a run folder (see
//! [`RunDir`]): `config.toml` (resolved), `metrics.csv`, `disc-metrics.csv` (GAIL and MAG),
//! `checkpoints/`, `policy.magpol` and `summary.json`.
//! Started again on the same folder it resumes from the newest checkpoint.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use indicatif::ProgressBar;
use mag_actor::auv_env::{AuvEnv, AuvModel, Mode};
use mag_actor::env::Env;
use mag_actor::eval::Trace;
use mag_actor::pendulum::Pendulum;
use mag_actor::scene::Scene;
use mag_discriminator::record::DiscRecord;
use mag_learner::trainer::{MetricsLog, UpdateRecord};
use mag_protocol::expert::ExpertSet;
use mag_protocol::run_dir::{self, RunDir};
use mag_protocol::snapshot::{PolicySnapshot, Scratch};
use mag_protocol::stats::Spread;

use crate::run_config::{Algorithm, Overrides, RunConfig};
use crate::summary::{Evaluation, RunSummary};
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
        algorithm: a.algorithm,
        scene: a.scene,
        steps: a.steps,
        seed: a.seed,
        envs: a.envs,
        actors: None,
    };
    let cfg = RunConfig::load_with(&a.config, &o)?;
    let scene = Scene::load(&cfg.scene)?;
    let eval = (a.eval_episodes > 0).then_some(Eval { episodes: a.eval_episodes, steps: a.eval_steps });
    let bar = crate::progress::bar(cfg.steps);
    learn(&cfg, &scene, &a.out, eval, &bar)?;
    bar.finish_and_clear();
    println!("wrote {}", RunDir::new(&a.out).summary().display());
    Ok(())
}

/// The final tracking test of a run: episodes of `steps` steps from the run's evaluation seed
/// (`mag_protocol::seeds::evaluation`).
#[derive(Debug, Clone, Copy)]
pub struct Eval {
    pub episodes: u32,
    pub steps: u32,
}

/// Trains `cfg` in the run folder `out` (resuming from its checkpoints), evaluates the final
/// policy and writes `summary.json`, showing its env steps on `bar`. Returns the summary and,
/// in AUV scenes, the first evaluation episode's trace.
pub fn learn(
    cfg: &RunConfig,
    scene: &Scene,
    out: &Path,
    eval: Option<Eval>,
    bar: &ProgressBar,
) -> anyhow::Result<(RunSummary, Option<Trace>)> {
    let run_dir = RunDir::new(out);
    run_dir.create()?;
    let k = cfg.envs as usize;
    let (summary, trace) = match scene {
        Scene::Auv(sc) => {
            let model = AuvModel::new(sc);
            let envs = (0..k).map(|_| AuvEnv::new(model.clone(), Mode::Training)).collect();
            let expert = if cfg.algorithm.uses_gail() {
                Some(crate::demo::expert_set(cfg, scene, &run_dir)?)
            } else {
                None
            };
            let (policy, mut summary) = train(cfg, envs, expert, &run_dir, bar)?;
            let mut trace = None;
            if let Some(e) = eval {
                let tests = crate::eval::final_evaluation(
                    scene,
                    policy,
                    e.episodes,
                    e.steps,
                    mag_protocol::seeds::evaluation(cfg.seed),
                )?;
                summary.set_tests(tests.tracking, tests.paper_style);
                trace = Some(tests.first);
            }
            (summary, trace)
        }
        Scene::Pendulum(pc) => {
            let envs = (0..k).map(|_| Pendulum::new(pc.clone())).collect();
            anyhow::ensure!(!cfg.algorithm.uses_gail(), "pendulum has no expert: use ppo or sac");
            let (policy, mut summary) = train(cfg, envs, None, &run_dir, bar)?;
            if let Some(e) = eval {
                let returns = deterministic_returns(
                    &policy,
                    Pendulum::new(pc.clone()),
                    e.episodes,
                    mag_protocol::seeds::evaluation(cfg.seed),
                )?;
                let s = Spread::of(returns.iter().copied());
                println!("evaluation: mean return {:.1} over {} episodes", s.mean, returns.len());
                summary.evaluation = Some(Evaluation::Returns { episodes: returns.len(), returns: s });
            }
            (summary, None)
        }
    };
    run_dir::write_json(&run_dir.summary(), &summary)?;
    Ok((summary, trace))
}

/// Trains to `cfg.steps`, writing metrics, checkpoints and the policy; returns the policy and
/// the run's summary without its evaluation.
fn train<E: Env>(
    cfg: &RunConfig,
    envs: Vec<E>,
    expert: Option<ExpertSet>,
    run_dir: &RunDir,
    bar: &ProgressBar,
) -> anyhow::Result<(PolicySnapshot, RunSummary)> {
    std::fs::write(run_dir.config(), cfg.to_toml())
        .with_context(|| format!("writing {}", run_dir.config().display()))?;
    let ckdir = run_dir.checkpoints(cfg.trainer().method.kind());
    let mut run = SyncRun::new(cfg, envs, expert, Some(ckdir))?;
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

/// Returns of the deterministic policy over `episodes` episodes.
pub fn deterministic_returns<E: Env>(
    policy: &PolicySnapshot,
    mut env: E,
    episodes: u32,
    seed: u64,
) -> anyhow::Result<Vec<f64>> {
    let mut obs = vec![0.0; env.obs_dim()];
    let mut act = vec![0.0; env.act_dim()];
    let mut scratch = Scratch::default();
    let mut returns = Vec::new();
    let mut memory = vec![0.0; policy.memory_size()];
    for i in 0..episodes {
        env.reset(mag_actor::env::episode_seed(seed, 0, u64::from(i)), &mut obs)?;
        memory.fill(0.0);
        let mut ret = 0.0;
        loop {
            policy.mean_action(&obs, &mut memory, &mut act, &mut scratch);
            let s = env.step(&act, &mut obs)?;
            ret += f64::from(s.reward);
            if s.done() {
                break;
            }
        }
        returns.push(ret);
    }
    Ok(returns)
}
