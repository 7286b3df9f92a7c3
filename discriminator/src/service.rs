//! The discriminator service (`mag discriminator`): serves GAIL scoring on the run's score key
//! and trains on every batch it scored, checkpointing as it goes. Training runs on its own
//! thread, so it overlaps the learner's update on the other core.
//!
//! Error policy: a request that does not decode or fit the run is dropped with a warning;
//! transport, training and file failures end the service with a [`ServiceError`] (its last
//! checkpoint stays), and `mag train` restarts it.

use mag_learner::error::LearnerError;
use mag_learner::trainer::{MetricsFileError, MetricsLog};
use mag_protocol::checkpoint::CheckpointError;
use mag_protocol::codec::{DEFAULT_LIMIT, PROTOCOL_VERSION};
use mag_protocol::expert::ExpertSet;
use mag_protocol::floats::Floats;
use mag_protocol::handshake::{self, Refused};
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{Control, Hello, ScoreReply, ScoreRequest};
use mag_protocol::run_dir::RunDir;
use mag_protocol::transport::{self, JsonPublisher, Server, Subscriber, TransportConfig, TransportError};
use tokio::sync::watch;

use crate::config::GailConfig;
use crate::gail::Discriminator;
use crate::record::DiscRecord;

/// Everything the discriminator service is started with.
pub struct DiscriminatorSettings {
    pub gail: GailConfig,
    /// Seed of the initial weights (see `mag_protocol::seeds::discriminator`).
    pub seed: u64,
    pub expert: ExpertSet,
    pub run_dir: RunDir,
    pub transport: TransportConfig,
    pub keys: RunKeys,
    /// Training passes between checkpoints.
    pub checkpoint_every: u64,
    /// Hash of the resolved scene config, checked in the handshake with the learner.
    pub config_hash: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Learner(#[from] LearnerError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Metrics(#[from] MetricsFileError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("the training thread ended abnormally: {0}")]
    Thread(String),
    #[error("the learner refused this discriminator: {0}")]
    Refused(#[from] Refused),
}

pub async fn run(s: DiscriminatorSettings, mut shutdown: watch::Receiver<bool>) -> Result<(), ServiceError> {
    let keys = s.keys;
    let incarnation = mag_protocol::keys::incarnation();
    let (od, ad) = (s.expert.obs_dim, s.expert.act_dim);
    s.run_dir.create()?;
    let ckdir = s.run_dir.disc_checkpoints();
    let mut disc = match ckdir.resume("discriminator")? {
        Some(ck) => Discriminator::resume(s.gail, s.expert, &ck)?,
        None => Discriminator::new(s.gail, s.expert, s.seed)?,
    };
    let resumed_at = Some(disc.counters()).filter(|c| c.version > 0).map(|c| c.policy_steps);
    let mut log = MetricsLog::open(
        &s.run_dir.disc_metrics(),
        &s.run_dir.tensorboard("discriminator"),
        "discriminator",
        DiscRecord::STEP,
        resumed_at,
    )?;
    let session = transport::open(&s.transport).await?;
    let _token = transport::declare_token(&session, keys.member(Role::Discriminator, 0, incarnation)).await?;
    // A discriminator of another build, scene or demonstration shape is told so, once, and
    // exits with both values named, rather than scoring what it cannot read.
    let hello = Hello {
        protocol_version: PROTOCOL_VERSION,
        run: keys.run().to_owned(),
        role: Role::Discriminator,
        id: 0,
        incarnation,
        obs_dim: od as u32,
        act_dim: ad as u32,
        config_hash: s.config_hash,
    };
    match handshake::greet(&session, &keys.hello(Role::Discriminator, 0), &hello, &mut shutdown).await? {
        None => return Ok(()),
        Some(theirs) => drop(theirs?),
    }
    let server = Server::declare(&session, keys.score(), 8).await?;
    let metrics = JsonPublisher::declare(&session, keys.metrics(Role::Discriminator, 0)).await?;
    let control = Subscriber::<Control>::declare(&session, keys.control(), 4, 4096).await?;
    let mut stopped = false;
    loop {
        let q = tokio::select! {
            q = server.next() => q?,
            r = control.recv() => {
                if let Ok(Control::Stop { reason }) = r?.message {
                    tracing::info!("discriminator stops: {reason}");
                    stopped = true;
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
        if req.run != keys.run() || req.obs_dim as usize != od || req.act_dim as usize != ad {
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
        .map_err(|e| ServiceError::Thread(e.to_string()))?;
        disc = d;
        let record = DiscRecord { counters: disc.counters(), stats: stats? };
        log.write(&record.values())?;
        if record.counters.version.is_multiple_of(s.checkpoint_every.max(1)) {
            ckdir.save(&disc.checkpoint()?)?;
        }
        metrics.put(&record).await?;
    }
    ckdir.save(&disc.checkpoint()?)?;
    // Told to stop: leave after the learner, as the actors do (see `mag_actor::service`).
    if stopped
        && !transport::until_gone(&session, &keys.members_of(Role::Learner), transport::LEAVE_AFTER_LEARNER)
            .await
    {
        tracing::warn!(
            "the learner is still there {:?} after the stop; leaving",
            transport::LEAVE_AFTER_LEARNER
        );
    }
    transport::leave(session, "discriminator").await;
    Ok(())
}
