//! `mag discriminator`: serves GAIL scoring on the run's score key and trains on every batch
//! it scored (one Adam step per PPO minibatch equivalent), checkpointing as it goes. Training
//! runs on its own thread, so it overlaps the learner's update on the other core.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use mag_actor::scene::Scene;
use mag_discriminator::expert::ExpertSet;
use mag_discriminator::gail::Discriminator;
use mag_protocol::checkpoint::{CheckpointDir, CheckpointKind};
use mag_protocol::codec::DEFAULT_LIMIT;
use mag_protocol::floats::Floats;
use mag_protocol::keys::Role;
use mag_protocol::message::{Control, ScoreReply, ScoreRequest};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_protocol::transport::{self, JsonPublisher, Server, Subscriber};
use serde_json::json;

use super::net::{self, NetArgs};
use crate::run_config::RunConfig;

#[derive(Args, Debug)]
pub struct DiscriminatorArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Run config (its `[gail]` section and scene).
    #[arg(long)]
    pub config: PathBuf,
    /// Folder for the discriminator's checkpoints (`disc-checkpoints/` inside it).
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
    let keys = a.net.keys()?;
    let incarnation = net::incarnation();
    let mut shutdown = net::shutdown_signal();
    let expert = if a.demos.is_empty() {
        crate::learn::expert_set(&cfg, &scene, scene.auv()?, &a.out)?
    } else {
        ExpertSet::load(&a.demos, AUV_OBS_DIM, AUV_ACT_DIM, scene.config_hash())?
    };
    let ckdir = CheckpointDir::new(a.out.join("disc-checkpoints"), CheckpointKind::Discriminator, 2);
    let mut disc = match ckdir.load_latest()? {
        Some(l) => {
            tracing::info!("discriminator resumes from {}", l.path.display());
            Discriminator::resume(cfg.gail.clone(), expert, &l.checkpoint)?
        }
        None => Discriminator::new(cfg.gail.clone(), expert, cfg.seed ^ 0xd15c)?,
    };
    let session = transport::open(&a.net.transport()?).await?;
    let _token = transport::declare_token(&session, keys.member(Role::Discriminator, 0, incarnation)).await?;
    let server = Server::declare(&session, keys.score(), 8).await?;
    let metrics = JsonPublisher::declare(&session, keys.metrics(Role::Discriminator, 0)).await?;
    let control = Subscriber::<Control>::declare(&session, keys.control(), 4, 4096).await?;
    let started = Instant::now();
    let mut scored_steps = 0u64;
    loop {
        let q = tokio::select! {
            q = server.next() => q?,
            r = control.recv() => {
                if let Ok(Control::Stop { reason }) = r?.message {
                    tracing::info!("discriminator stops: {reason}");
                    break;
                }
                continue;
            }
            _ = shutdown.changed() => break,
        };
        let req: ScoreRequest = match transport::query_payload(&q, DEFAULT_LIMIT) {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!("undecodable score request dropped: {e}");
                continue;
            }
        };
        if req.run != keys.run() || req.obs_dim as usize != AUV_OBS_DIM || req.act_dim as usize != AUV_ACT_DIM
        {
            tracing::warn!(
                "score request of run '{}' with sizes {}/{} refused",
                req.run,
                req.obs_dim,
                req.act_dim
            );
            continue;
        }
        let scored = match disc.score(&req.obs, &req.actions) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("score request {} refused: {e}", req.request_id);
                continue;
            }
        };
        scored_steps += scored.rewards.len() as u64;
        let reply = ScoreReply {
            request_id: req.request_id,
            discriminator_version: scored.version,
            rewards: Floats(scored.rewards),
        };
        transport::reply(q, &reply).await?;
        // Train on the batch just scored, off the async threads.
        let (obs, actions) = (req.obs.0, req.actions.0);
        let (d, stats) = tokio::task::spawn_blocking(move || {
            let stats = disc.train(&obs, &actions);
            (disc, stats)
        })
        .await
        .context("discriminator training thread")?;
        disc = d;
        let stats = stats?;
        let c = disc.counters();
        if c.version % a.checkpoint_every.max(1) == 0 {
            ckdir.save(&disc.checkpoint()?)?;
        }
        let mut doc = serde_json::to_value(&stats)?;
        doc["role"] = json!("discriminator");
        doc["version"] = json!(c.version);
        doc["scored_steps"] = json!(scored_steps);
        doc["uptime_s"] = json!(started.elapsed().as_secs_f64());
        metrics.put(&doc).await?;
    }
    ckdir.save(&disc.checkpoint()?)?;
    transport::close(session, net::CLOSE_TIMEOUT).await?;
    Ok(())
}
