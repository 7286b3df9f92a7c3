//! `mag demo`: record expert demonstrations.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use mag_actor::rollout::{Recording, record};
use mag_actor::scene::Scene;

use crate::run_config::DemoMode;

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
        Recording { episodes: a.episodes, seed: a.seed, mode: a.mode.env_mode(cfg), noise: a.noise },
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
