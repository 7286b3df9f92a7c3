//! The trainer's thread of the learner service: it takes the chunks the ingest admitted, has the
//! buffer scored and trains, broadcasts every new policy, checkpoints, and at the end writes the
//! final checkpoint, the policy file and the learner's summary.

use std::time::{Duration, Instant};

use mag_protocol::checkpoint::CheckpointDir;
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{PolicyUpdate, TrajectoryChunk};
use mag_protocol::run_dir::{self, RunDir};
use mag_protocol::transport::{JsonPublisher, Publisher, Session};
use serde::Serialize;
use tokio::sync::{mpsc, watch};

use super::members::{Live, live_members};
use super::{RemoteRewarder, ServiceError};
use crate::trainer::{MetricsLog, Outcome, Trainer, UpdateRecord};
use mag_protocol::books::Counts;

/// The trainer's metrics (`metrics/learner/1`): an update's record and the run's progress.
#[derive(Serialize)]
struct TrainingMetrics<'a> {
    role: &'static str,
    steps_target: u64,
    members: usize,
    #[serde(flatten)]
    record: &'a UpdateRecord,
}

/// Sampling-only progress (`metrics/learner/1` of a `sample_only` run).
#[derive(Serialize)]
struct SamplingMetrics {
    role: &'static str,
    env_steps: u64,
    steps_target: u64,
    sps: f64,
    sample_only: bool,
}

pub(super) struct TrainCtx {
    pub(super) trainer: Trainer,
    pub(super) session: Session,
    pub(super) keys: RunKeys,
    pub(super) handle: tokio::runtime::Handle,
    pub(super) stop: watch::Receiver<bool>,
    pub(super) ckdir: CheckpointDir,
    pub(super) run_dir: RunDir,
    pub(super) chunks: mpsc::Receiver<TrajectoryChunk>,
    pub(super) policy_tx: watch::Sender<PolicyUpdate>,
    pub(super) rewarder: RemoteRewarder,
    pub(super) live: Live,
    pub(super) sample_only: bool,
}

/// What the learner publishes on its training metrics when a checkpoint save fails.
#[derive(Serialize)]
struct CheckpointFailure {
    role: &'static str,
    /// The file and the error.
    checkpoint_error: String,
}

/// Saves a checkpoint. A save that fails is also published on the training metrics
/// (`checkpoint_error`) before its error stops the learner, which then resumes from the previous
/// checkpoint: a monitor sees why the learner left, and a failed save never passes for done.
fn save_checkpoint(ctx: &mut TrainCtx, metrics: &JsonPublisher) -> Result<(), ServiceError> {
    let ck = ctx.trainer.checkpoint()?;
    let Err(e) = ctx.ckdir.save(&ck) else { return Ok(()) };
    let doc = CheckpointFailure { role: "learner", checkpoint_error: e.to_string() };
    if let Err(pe) = ctx.handle.block_on(metrics.put(&doc)) {
        tracing::warn!("the failed checkpoint save could not be published: {pe}");
    }
    // The process exits with the error next: let the message leave the transmission queue first
    // (as an actor does with its last chunks; longer, as the process may be slowed by a tracer).
    std::thread::sleep(Duration::from_secs(2));
    Err(e.into())
}

/// The trainer's thread: what it returns is what it received but did not train on.
pub(super) type TrainerThread = tokio::task::JoinHandle<Result<Counts, ServiceError>>;

/// Starts the trainer's thread; the receiver is set when it ends: whether it ended well (its
/// steps, or a stop) or with an error.
pub(super) fn spawn(ctx: TrainCtx) -> (TrainerThread, watch::Receiver<Option<bool>>) {
    let (done_tx, done) = watch::channel(None::<bool>);
    let thread = tokio::task::spawn_blocking(move || {
        let result = train_loop(ctx);
        let _ = done_tx.send(Some(result.is_ok()));
        result
    });
    (thread, done)
}

/// Trains until the step count or a stop; returns what it received but did not train on.
fn train_loop(mut ctx: TrainCtx) -> Result<Counts, ServiceError> {
    let (handle, keys) = (ctx.handle.clone(), ctx.keys.clone());
    let publisher = handle.block_on(Publisher::<PolicyUpdate>::declare(&ctx.session, keys.policy()))?;
    let metrics = handle.block_on(JsonPublisher::declare(&ctx.session, keys.metrics(Role::Learner, 1)))?;
    let steps_target = ctx.trainer.config().steps;
    if ctx.sample_only {
        return sample(&mut ctx, &metrics, steps_target);
    }
    let stop = ctx.stop.clone();
    let resumed_at = Some(ctx.trainer.env_steps()).filter(|s| *s > 0);
    let mut log = MetricsLog::open(
        &ctx.run_dir.metrics(),
        &ctx.run_dir.tensorboard("learner"),
        "learner",
        UpdateRecord::STEP,
        resumed_at,
    )?;
    let mut pending = Counts::default();
    while !ctx.trainer.finished() {
        let Some(c) = ctx.chunks.blocking_recv() else { break };
        pending.add(Counts::of(&c));
        if *stop.borrow() {
            break;
        }
        // The actors act with the newest version they were sent: a predecessor's broadcast
        // after its last checkpoint shows here, and the next version goes above it.
        ctx.trainer.raise_policy_version(c.policy_version);
        ctx.trainer.chunk(&c)?;
        if ctx.trainer.pending_steps() == 0 {
            // SAC observes every chunk at once: nothing of it waits.
            pending = Counts::default();
        }
        let record = match ctx.trainer.poll(&mut ctx.rewarder)? {
            Outcome::Collecting => continue,
            Outcome::Interrupted => break,
            Outcome::Updated(r) => r,
        };
        pending = Counts::default();
        let update = PolicyUpdate { run: keys.run().to_owned(), snapshot: ctx.trainer.snapshot()? };
        handle.block_on(publisher.put(&update))?;
        ctx.policy_tx.send_replace(update);
        log.write(&record.values())?;
        let doc = TrainingMetrics {
            role: "learner",
            steps_target,
            members: live_members(&ctx.live),
            record: &record,
        };
        handle.block_on(metrics.put(&doc))?;
        if record.checkpoint_due {
            save_checkpoint(&mut ctx, &metrics)?;
        }
    }
    // A run that reached its steps, or was asked to stop, ends with a checkpoint and the policy.
    ctx.trainer.finish();
    save_checkpoint(&mut ctx, &metrics)?;
    ctx.trainer.snapshot()?.save(&ctx.run_dir.policy())?;
    run_dir::write_json(&ctx.run_dir.learner_summary(), &ctx.trainer.summary())?;
    Ok(drain(&mut ctx.chunks, pending))
}

/// `pending` and every chunk still queued for the trainer: received, never trained on.
fn drain(chunks: &mut mpsc::Receiver<TrajectoryChunk>, mut pending: Counts) -> Counts {
    while let Ok(c) = chunks.try_recv() {
        pending.add(Counts::of(&c));
    }
    pending
}

/// `sample_only`: books and counts what arrives, trains nothing.
fn sample(ctx: &mut TrainCtx, metrics: &JsonPublisher, steps_target: u64) -> Result<Counts, ServiceError> {
    let handle = ctx.handle.clone();
    let started = Instant::now();
    let mut last = Instant::now();
    let mut sampled = 0u64;
    while sampled < steps_target {
        let Some(c) = ctx.chunks.blocking_recv() else { break };
        sampled += c.steps() as u64;
        if last.elapsed() > Duration::from_secs(1) || sampled >= steps_target {
            last = Instant::now();
            let doc = SamplingMetrics {
                role: "learner",
                env_steps: sampled,
                steps_target,
                sps: sampled as f64 / started.elapsed().as_secs_f64(),
                sample_only: true,
            };
            handle.block_on(metrics.put(&doc))?;
        }
    }
    let mut summary = ctx.trainer.summary();
    summary.env_steps = sampled;
    summary.finished = sampled >= steps_target;
    summary.sps = sampled as f64 / started.elapsed().as_secs_f64();
    summary.wall_time_s = started.elapsed().as_secs_f64();
    run_dir::write_json(&ctx.run_dir.learner_summary(), &summary)?;
    Ok(drain(&mut ctx.chunks, Counts::default()))
}
