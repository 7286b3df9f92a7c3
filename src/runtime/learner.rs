//! `mag learner`: the command line of the learner service, which lives in
//! `mag_learner::service`.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use mag_learner::service::{self, LearnerSettings};
use mag_protocol::books::Limits;
use mag_protocol::run_dir::RunDir;
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_sim::scene::Scene;

use super::net::{self, NetArgs};
use crate::run_config::RunConfig;

#[derive(Args, Debug)]
pub struct LearnerArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Run config.
    #[arg(long)]
    pub config: PathBuf,
    /// Sets a config value before it is checked: a dotted path and a TOML value, e.g.
    /// `ppo.learning_rate=1e-4` or `ppo.policy.hidden=[64,64]` (repeatable; recorded in the run
    /// folder's `config.toml`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<crate::setting::Setting>,
    /// Run folder: checkpoints, metrics, policy, summaries.
    #[arg(long)]
    pub out: PathBuf,
    /// Samples from a policy more than this many versions old are dropped as stale.
    #[arg(long, default_value_t = 4)]
    pub max_policy_lag: u64,
    /// Chunks per actor stream granted beyond the last one consumed.
    #[arg(long, default_value_t = 8)]
    pub credit_window: u64,
    /// Steps one chunk may hold; a longer one is refused (`too_long`). Four times the actors'
    /// default `--chunk-steps`.
    #[arg(long, default_value_t = 256)]
    pub max_chunk_steps: u64,
    /// Chunk streams (actor incarnation and environment) the books keep; a chunk or ledger that
    /// would open one more is refused (`too_many_streams`).
    #[arg(long, default_value_t = 262_144)]
    pub max_streams: usize,
    /// Actor incarnations admitted by their hello (and as many refused) at most.
    #[arg(long, default_value_t = 16_384)]
    pub max_incarnations: usize,
    /// Consume and book chunks without updating (measures sampling throughput alone).
    #[arg(long)]
    pub sample_only: bool,
    /// Seconds to wait for the discriminator before warning again.
    #[arg(long, default_value_t = 10)]
    pub discriminator_timeout: u64,
    /// Seconds an actor may stay silent before the learner drops it (its lease); it then goes
    /// on under a new incarnation. Must exceed the actors' 3 s credit probe.
    #[arg(long, default_value_t = 10.0)]
    pub lease: f64,
}

pub async fn run(a: LearnerArgs) -> anyhow::Result<()> {
    let o = crate::run_config::Overrides { sets: a.sets.clone(), ..Default::default() };
    let cfg = RunConfig::load_with(&a.config, &o)?;
    let scene = Scene::load(&cfg.scene)?;
    scene.auv().context("the distributed runtime trains in AUV scenes")?;
    let run_dir = RunDir::new(&a.out);
    let trainer = cfg.trainer();
    let expert =
        if trainer.method.clones() { Some(crate::demo::expert_set(&cfg, &scene, &run_dir)?) } else { None };
    let settings = LearnerSettings {
        trainer,
        run_dir,
        transport: a.net.transport(mag_protocol::secure::Principal::Learner)?,
        keys: a.net.keys()?,
        dims: (AUV_OBS_DIM, AUV_ACT_DIM),
        expert,
        max_policy_lag: a.max_policy_lag,
        limits: Limits {
            credit_window: a.credit_window,
            chunk_steps: a.max_chunk_steps,
            streams: a.max_streams,
        },
        max_incarnations: a.max_incarnations,
        sample_only: a.sample_only,
        discriminator_timeout: Duration::from_secs(a.discriminator_timeout),
        config_hash: scene.config_hash(),
        lease: Duration::try_from_secs_f64(a.lease)
            .ok()
            .filter(|l| *l > Duration::from_secs(3))
            .with_context(|| format!("--lease {}: seconds above 3 (the actors' credit probe)", a.lease))?,
    };
    Ok(service::run(settings, net::shutdown_signal()).await?)
}
