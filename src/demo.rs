//! `mag demo`: record expert demonstrations.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use mag_sim::rollout::{Recording, record};
use mag_sim::scene::Scene;

use crate::run_config::DemoMode;
use mag_sim::config::Start;

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Built-in scene name or path to a scene TOML file.
    #[arg(long, default_value = "scene1")]
    scene: String,
    /// Number of episodes.
    #[arg(long, default_value_t = 50)]
    episodes: u32,
    /// `tracking`: the expert follows the target until the training step limit; `training`:
    /// each episode ends at capture, collision or the step limit.
    #[arg(long, value_enum, default_value = "tracking")]
    mode: DemoMode,
    /// Standard deviation of Gaussian noise added to the actions the environment runs; the
    /// file keeps the expert's own actions, so it also shows how the expert recovers.
    #[arg(long, default_value_t = 0.0)]
    noise: f32,
    /// Start distribution of the episodes instead of the scene's `[episode] start` (`far`,
    /// `near`, `mixed`).
    #[arg(long)]
    start: Option<Start>,
    /// Run seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
    /// Policy that demonstrates.
    #[arg(long, default_value = "expert")]
    policy: String,
}

pub fn run(a: DemoArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.episodes > 0, "--episodes must be at least 1");
    let scene = Scene::load(&a.scene)?;
    let cfg = scene.auv()?;
    let mut policy = crate::policy::resolve(&a.policy, cfg)?;
    let demos = record(
        cfg,
        scene.config_hash(),
        policy.as_mut(),
        Recording {
            episodes: a.episodes,
            seed: a.seed,
            mode: a.mode.env_mode(cfg),
            noise: a.noise,
            start: a.start,
        },
    )
    .with_context(|| format!("recording demonstrations in scene '{}'", cfg.name))?;
    demos.write(&a.out)?;
    let captured = demos.rewards.iter().filter(|r| **r > 0.0).count();
    println!(
        "wrote {}: {} episodes, {} steps, {} of them within the capture distance, scene '{}' (config hash {:016x})",
        a.out.display(),
        demos.episodes(),
        demos.len(),
        captured,
        cfg.name,
        scene.config_hash()
    );
    Ok(())
}

/// The run's expert data: its demonstration files, or expert episodes recorded into the run
/// folder (once; a resumed run reads the same file).
pub fn expert_set(
    cfg: &crate::run_config::RunConfig,
    scene: &Scene,
    run_dir: &mag_protocol::run_dir::RunDir,
) -> anyhow::Result<mag_protocol::expert::ExpertSet> {
    let mut paths = cfg.demos.clone();
    if paths.is_empty() {
        let path = run_dir.demonstrations();
        if !path.exists() {
            record_demonstrations(cfg, scene, &path)?;
        }
        paths.push(path);
    }
    let (od, ad) = (mag_protocol::spaces::AUV_OBS_DIM, mag_protocol::spaces::AUV_ACT_DIM);
    Ok(mag_protocol::expert::ExpertSet::load(&paths, od, ad, scene.config_hash())?)
}

/// Records the run's `demo_episodes` expert episodes (`demo_mode`, `demo_noise`, `demo_start`,
/// seeded from the run seed) into `path`, written whole or not at all.
pub fn record_demonstrations(
    cfg: &crate::run_config::RunConfig,
    scene: &Scene,
    path: &std::path::Path,
) -> anyhow::Result<()> {
    let sc = scene.auv().context("demonstrations are recorded in AUV scenes")?;
    let mut expert = mag_sim::expert::Expert::new(sc);
    let rec = Recording {
        episodes: cfg.demo_episodes,
        seed: mag_protocol::seeds::demonstrations(cfg.seed),
        mode: cfg.demo_mode.env_mode(sc),
        noise: cfg.demo_noise,
        start: cfg.demo_start,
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
