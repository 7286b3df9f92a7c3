//! `mag demo`: record expert demonstrations.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use mag_actor::rollout::record;
use mag_actor::scene::Scene;

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Built-in scene name or path to a scene TOML file.
    #[arg(long, default_value = "scene1")]
    scene: String,
    /// Number of training-mode episodes (each ends at capture, collision or the step limit).
    #[arg(long, default_value_t = 50)]
    episodes: u32,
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
    let demos = record(cfg, scene.config_hash(), policy.as_mut(), a.episodes, a.seed)
        .with_context(|| format!("recording demonstrations in scene '{}'", cfg.name))?;
    demos.write(&a.out)?;
    let captured = demos.terminated.iter().zip(&demos.rewards).filter(|(t, r)| **t && **r > 0.0).count();
    println!(
        "wrote {}: {} episodes, {} steps, {} captures, scene '{}' (config hash {:016x})",
        a.out.display(),
        demos.episodes(),
        demos.len(),
        captured,
        cfg.name,
        scene.config_hash()
    );
    Ok(())
}
