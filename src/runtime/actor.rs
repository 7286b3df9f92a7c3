//! `mag actor`: the command line of the actor process, which lives in `mag_actor::service`.

use std::path::PathBuf;

use clap::Args;
use mag_actor::service::{self, ActorSettings};
use mag_protocol::secure::{Principal, SecureDir};
use mag_sim::scene::Scene;

use super::net::{self, NetArgs};
use crate::run_config::RunConfig;

#[derive(Args, Debug)]
pub struct ActorArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// This actor's id within the run; default: a random one (replicas of one service).
    #[arg(long)]
    pub id: Option<u32>,
    /// Run config (scene and seed are read from it).
    #[arg(long)]
    pub config: PathBuf,
    /// Environments stepped together, their policy outputs computed in one batch.
    #[arg(long, default_value_t = 1)]
    pub envs: u32,
    /// Steps per chunk (ML-Agents' time horizon).
    #[arg(long, default_value_t = 64)]
    pub chunk_steps: u32,
    /// Chunks an environment may send beyond the learner's last credit.
    #[arg(long, default_value_t = 8)]
    pub window: u64,
    /// Write this actor's final counts as JSON here when it exits.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

pub async fn run(a: ActorArgs) -> anyhow::Result<()> {
    let cfg = RunConfig::load(&a.config)?;
    let scene = Scene::load(&cfg.scene)?;
    // Its own identity where its folder holds one, else the certificate every actor shares.
    let principal = match (&a.net.secure, a.id) {
        (Some(dir), Some(id)) => SecureDir::new(dir).actor(id),
        _ => Principal::Actor,
    };
    let settings = ActorSettings {
        scene: scene.auv()?.clone(),
        config_hash: scene.config_hash(),
        seed: cfg.seed,
        id: a.id,
        envs: a.envs,
        chunk_steps: a.chunk_steps,
        window: a.window,
        report: a.report,
        transport: a.net.transport(principal)?,
        keys: a.net.keys()?,
    };
    Ok(service::run(settings, net::shutdown_signal()).await?)
}
