//! `mag learn`: a synchronous in-process training run (no Zenoh), writing a run folder:
//! `config.toml` (resolved), `metrics.csv`, `checkpoints/`, `policy.magpol` and `summary.json`.
//! Started again on the same folder it resumes from the newest checkpoint.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use mag_actor::auv_env::{AuvEnv, AuvModel, Mode};
use mag_actor::config::SceneConfig;
use mag_actor::env::Env;
use mag_actor::eval::{Spread, Trace};
use mag_actor::expert::Expert;
use mag_actor::pendulum::Pendulum;
use mag_actor::rollout::{Recording, record};
use mag_actor::scene::Scene;
use mag_discriminator::expert::ExpertSet;
use mag_protocol::snapshot::{PolicySnapshot, Scratch};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use serde_json::json;

use crate::run_config::{Algorithm, Overrides, RunConfig};
use crate::sync_run::{EpisodeWindow, SyncRun, UpdateRecord};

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
    learn(&cfg, &scene, &a.out, eval, Progress::Print)?;
    println!("wrote {}", a.out.join("summary.json").display());
    Ok(())
}

/// The final tracking test of a run: episodes of `steps` steps from seed `cfg.seed + 1000`.
#[derive(Debug, Clone, Copy)]
pub struct Eval {
    pub episodes: u32,
    pub steps: u32,
}

/// Whether a run prints a progress line every few seconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    Print,
    Quiet,
}

/// Trains `cfg` in the run folder `out` (resuming from its checkpoints), evaluates the final
/// policy and writes `summary.json`. Returns the summary and, in AUV scenes, the first
/// evaluation episode's trace.
pub fn learn(
    cfg: &RunConfig,
    scene: &Scene,
    out: &Path,
    eval: Option<Eval>,
    progress: Progress,
) -> anyhow::Result<(serde_json::Value, Option<Trace>)> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let k = cfg.envs as usize;
    let (summary, trace) = match scene {
        Scene::Auv(sc) => {
            let model = AuvModel::new(sc);
            let envs = (0..k).map(|_| AuvEnv::new(model.clone(), Mode::Training)).collect();
            let expert =
                if cfg.algorithm.uses_gail() { Some(expert_set(cfg, scene, sc, out)?) } else { None };
            let (policy, mut summary) = train(cfg, envs, expert, out, progress)?;
            let mut trace = None;
            if let Some(e) = eval {
                let (report, first) =
                    crate::eval::final_evaluation(scene, policy, e.episodes, e.steps, cfg.seed + 1000)?;
                summary["evaluation"] = report;
                trace = Some(first);
            }
            (summary, trace)
        }
        Scene::Pendulum(pc) => {
            let envs = (0..k).map(|_| Pendulum::new(pc.clone())).collect();
            anyhow::ensure!(!cfg.algorithm.uses_gail(), "pendulum has no expert: use ppo or sac");
            let (policy, mut summary) = train(cfg, envs, None, out, progress)?;
            if let Some(e) = eval {
                let returns =
                    deterministic_returns(&policy, Pendulum::new(pc.clone()), e.episodes, cfg.seed + 1000)?;
                let s = Spread::of(returns.iter().copied());
                println!("evaluation: mean return {:.1} over {} episodes", s.mean, returns.len());
                summary["evaluation"] = json!({ "episodes": returns.len(), "return": s });
            }
            (summary, None)
        }
    };
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok((summary, trace))
}

/// Trains to `cfg.steps`, writing metrics, checkpoints and the policy; returns the policy and
/// the training part of the summary.
fn train<E: Env>(
    cfg: &RunConfig,
    envs: Vec<E>,
    expert: Option<ExpertSet>,
    out: &Path,
    progress: Progress,
) -> anyhow::Result<(PolicySnapshot, serde_json::Value)> {
    std::fs::write(out.join("config.toml"), cfg.to_toml())?;
    let mut run = SyncRun::new(cfg.clone(), envs, expert, Some(out.join("checkpoints")))?;
    let metrics_path = out.join("metrics.csv");
    let resumed = run.env_steps() > 0;
    let mut csv = std::fs::OpenOptions::new()
        .create(true)
        .append(resumed)
        .write(true)
        .truncate(!resumed)
        .open(&metrics_path)
        .with_context(|| format!("opening {}", metrics_path.display()))?;
    let mut header = resumed;
    let start = Instant::now();
    let start_steps = run.env_steps();
    let mut last_print = Instant::now();
    // SAC updates every step: log one row per 1000 env steps.
    let every = if cfg.algorithm == Algorithm::Sac { 1000 } else { 1 };
    let mut next_log = run.env_steps() / every * every + every;
    while run.env_steps() < cfg.steps {
        let Some(rec) = run.step()? else { continue };
        if run.env_steps() < next_log {
            continue;
        }
        next_log += every;
        let window = run.episode_window();
        if !header {
            write_header(&mut csv, &rec)?;
            header = true;
        }
        write_row(&mut csv, &rec, &window)?;
        if progress == Progress::Print && last_print.elapsed().as_secs_f64() > 2.0 {
            last_print = Instant::now();
            let rate = (run.env_steps() - start_steps) as f64 / start.elapsed().as_secs_f64();
            eprintln!(
                "steps {:>8} | updates {:>6} | episodes {:>5} | return {:>9.3} | capture {:>5.2} | {:>7.0} steps/s",
                rec.env_steps, rec.updates, window.total, window.return_mean, window.capture_rate, rate
            );
        }
    }
    let wall = start.elapsed().as_secs_f64();
    run.finish();
    run.save_checkpoint()?;
    let policy = run.policy().clone();
    policy.save(&out.join("policy.magpol"))?;
    let e = run.episodes();
    let captures = e.captures.iter().filter(|c| **c).count();
    let summary = json!({
        "algorithm": cfg.algorithm,
        "scene": cfg.scene,
        "seed": cfg.seed,
        "env_steps": run.env_steps(),
        "episodes": e.returns.len(),
        "training_reward": Spread::of(e.returns.iter().copied()),
        "training_capture_rate": if e.returns.is_empty() { 0.0 } else { captures as f64 / e.returns.len() as f64 },
        "wall_time_s": wall,
        "steps_per_s": (run.env_steps() - start_steps) as f64 / wall,
        "policy_version": policy.version,
    });
    Ok((policy, summary))
}

fn write_header(w: &mut impl Write, r: &UpdateRecord) -> anyhow::Result<()> {
    let names: Vec<&str> = r.metrics.iter().map(|(k, _)| k.as_str()).collect();
    writeln!(
        w,
        "env_steps,updates,policy_version,episodes,episode_return_mean,capture_rate,{}",
        names.join(",")
    )?;
    Ok(())
}

fn write_row(w: &mut impl Write, r: &UpdateRecord, e: &EpisodeWindow) -> anyhow::Result<()> {
    let vals: Vec<String> = r.metrics.iter().map(|(_, v)| format!("{v}")).collect();
    writeln!(
        w,
        "{},{},{},{},{},{},{}",
        r.env_steps,
        r.updates,
        r.policy_version,
        e.total,
        e.return_mean,
        e.capture_rate,
        vals.join(",")
    )?;
    Ok(())
}

/// The run's expert data: its demonstration files, or expert episodes recorded into the run
/// folder (once; a resumed run reads the same file).
pub fn expert_set(cfg: &RunConfig, scene: &Scene, sc: &SceneConfig, out: &Path) -> anyhow::Result<ExpertSet> {
    let mut paths = cfg.demos.clone();
    if paths.is_empty() {
        let path = out.join("expert.magdemo");
        if !path.exists() {
            record_demonstrations(cfg, scene, sc, &path)?;
        }
        paths.push(path);
    }
    Ok(ExpertSet::load(&paths, AUV_OBS_DIM, AUV_ACT_DIM, scene.config_hash())?)
}

/// Records the run's `demo_episodes` expert episodes (`demo_mode`, `demo_noise`, seeded from
/// the run seed) into `path`, written whole or not at all.
pub fn record_demonstrations(
    cfg: &RunConfig,
    scene: &Scene,
    sc: &SceneConfig,
    path: &Path,
) -> anyhow::Result<()> {
    let mut expert = Expert::new(sc);
    let rec = Recording {
        episodes: cfg.demo_episodes,
        seed: cfg.seed ^ 0xde70,
        mode: cfg.demo_mode.env_mode(sc),
        noise: cfg.demo_noise,
    };
    let demos = record(sc, scene.config_hash(), &mut expert, rec)?;
    demos.write(path)?;
    tracing::info!(
        "recorded {} expert steps ({} episodes) into {}",
        demos.len(),
        cfg.demo_episodes,
        path.display()
    );
    Ok(())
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
    for i in 0..episodes {
        env.reset(mag_actor::env::episode_seed(seed, 0, u64::from(i)), &mut obs)?;
        let mut ret = 0.0;
        loop {
            policy.mean_action(&obs, &mut act, &mut scratch);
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
