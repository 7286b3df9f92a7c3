//! `mag discriminator`: the command line of the discriminator service, which lives in
//! `mag_discriminator::service`.

use std::path::PathBuf;

use clap::Args;
use mag_discriminator::service::{self, DiscriminatorSettings};
use mag_protocol::expert::ExpertSet;
use mag_protocol::run_dir::RunDir;
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_sim::scene::Scene;

use super::net::{self, NetArgs};
use crate::run_config::RunConfig;

#[derive(Args, Debug)]
pub struct DiscriminatorArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Run config (its `[gail]` section and scene).
    #[arg(long)]
    pub config: PathBuf,
    /// Run folder (the discriminator's checkpoints and metrics go into it).
    #[arg(long)]
    pub out: PathBuf,
    /// Demonstration files (repeatable); default: the config's `demos`, else
    /// `<out>/expert.magdemo`, recorded with the expert (`demo_episodes`) if it is not there.
    #[arg(long)]
    pub demos: Vec<PathBuf>,
    /// Training passes between checkpoints.
    #[arg(long, default_value_t = 10)]
    pub checkpoint_every: u64,
}

pub async fn run(a: DiscriminatorArgs) -> anyhow::Result<()> {
    let cfg = RunConfig::load(&a.config)?;
    let scene = Scene::load(&cfg.scene)?;
    let run_dir = RunDir::new(&a.out);
    let expert = if a.demos.is_empty() {
        crate::demo::expert_set(&cfg, &scene, &run_dir)?
    } else {
        ExpertSet::load(&a.demos, AUV_OBS_DIM, AUV_ACT_DIM, scene.config_hash())?
    };
    let settings = DiscriminatorSettings {
        gail: cfg.gail.clone(),
        seed: mag_protocol::seeds::discriminator(cfg.seed),
        expert,
        run_dir,
        transport: a.net.transport(mag_protocol::secure::Principal::Discriminator)?,
        keys: a.net.keys()?,
        checkpoint_every: a.checkpoint_every,
        config_hash: scene.config_hash(),
    };
    Ok(service::run(settings, net::shutdown_signal()).await?)
}
