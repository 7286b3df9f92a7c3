//! The learner service (`mag learner`): assembles the actors' chunks into PPO buffers (or SAC's
//! replay) through the [`Trainer`], has them scored by the discriminator service when the method
//! uses GAIL, broadcasts every new policy, checkpoints, and resumes from its run folder when
//! restarted.
//!
//! Threads: the async side receives, validates and books chunks (see [`accounting`]), grants
//! credits, serves the current policy and watches membership; a blocking thread owns the
//! trainer. Between them a bounded channel: while an update runs, chunks wait there, then in the
//! subscriber's FIFO, then the actors' credit windows close, so memory stays bounded however
//! long the learner stalls.
//!
//! Error policy: bad messages are dropped and booked by reason (never an error); transport,
//! trainer and file failures end the service with a [`ServiceError`] after what it had
//! checkpointed, and `mag train` restarts it from there.

pub mod accounting;
mod remote;

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mag_protocol::checkpoint::CheckpointError;
use mag_protocol::codec::{DEFAULT_LIMIT, PROTOCOL_VERSION};
use mag_protocol::expert::ExpertSet;
use mag_protocol::handshake::{self, Answered};
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{Control, Credit, Hello, Ledger, PolicyUpdate, TrajectoryChunk};
use mag_protocol::run_dir::{self, RunDir};
use mag_protocol::snapshot::SnapshotFileError;
use mag_protocol::transport::{
    self, JsonPublisher, Members, Publisher, Server, Session, Subscriber, TransportConfig, TransportError,
};
use serde::Serialize;
use tokio::sync::{mpsc, watch};

use self::accounting::{Accounting, BooksReport, Counts, Verdict};
pub use self::remote::RemoteRewarder;
use crate::trainer::{
    MetricsFileError, MetricsLog, Outcome, Trainer, TrainerConfig, TrainerError, UpdateRecord,
};

/// Everything the learner service is started with.
pub struct LearnerSettings {
    pub trainer: TrainerConfig,
    pub run_dir: RunDir,
    pub transport: TransportConfig,
    pub keys: RunKeys,
    /// Observation and action sizes of the run's actors.
    pub dims: (usize, usize),
    /// Demonstrations for PPO's behavioural-cloning term.
    pub expert: Option<ExpertSet>,
    /// Samples from a policy more than this many versions old are dropped as stale.
    pub max_policy_lag: u64,
    /// Chunks per actor stream granted beyond the last one consumed.
    pub credit_window: u64,
    /// Book what arrives without training (measures sampling alone).
    pub sample_only: bool,
    /// How long one score query waits for the discriminator before warning again.
    pub discriminator_timeout: Duration,
    /// An actor incarnation silent for longer than this is dropped (see [`Leases`]).
    pub lease: Duration,
    /// Hash of the resolved scene config; a joining actor with another is refused.
    pub config_hash: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Trainer(#[from] TrainerError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Metrics(#[from] MetricsFileError),
    #[error(transparent)]
    Policy(#[from] SnapshotFileError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("the trainer thread ended abnormally: {0}")]
    Thread(String),
}

/// The ingest side's metrics (`metrics/learner/0`).
#[derive(Serialize)]
struct IngestMetrics<'a> {
    role: &'static str,
    policy_version: u64,
    members: usize,
    accounting: &'a Accounting,
    balanced: bool,
    /// The learner has told every process to stop: the run is ending (a monitor that then sees
    /// the learner's membership token go knows the run is over).
    stopping: bool,
}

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

type Live = Arc<Mutex<HashMap<String, bool>>>;
/// Actor incarnations whose hello was refused.
type Refusals = Arc<Mutex<HashSet<(u32, u64)>>>;

fn live_members(live: &Live) -> usize {
    live.lock().expect("members lock").values().filter(|v| **v).count()
}

/// The (id, incarnation) of every actor that is a member now.
fn live_actors(live: &Live, keys: &RunKeys) -> std::collections::HashSet<(u32, u64)> {
    let live = live.lock().expect("members lock");
    live.iter()
        .filter(|(_, alive)| **alive)
        .filter_map(|(k, _)| match keys.parse_member(k) {
            Some((Role::Actor, id, inc)) => Some((id, inc)),
            _ => None,
        })
        .collect()
}

/// What the ingest loop woke up for.
enum Wake {
    /// Boxed: a chunk's header fields are several times a ledger's.
    Chunk(Box<transport::Received<TrajectoryChunk>>),
    Ledger(transport::Received<Ledger>),
    Tick,
}

pub async fn run(s: LearnerSettings, mut shutdown: watch::Receiver<bool>) -> Result<(), ServiceError> {
    let keys = s.keys.clone();
    let incarnation = mag_protocol::keys::incarnation();
    s.run_dir.create()?;
    let session = transport::open(&s.transport).await?;
    let _token = transport::declare_token(&session, keys.member(Role::Learner, 0, incarnation)).await?;

    let ckdir = s.run_dir.checkpoints(s.trainer.method.kind());
    let resumed = ckdir.resume("learner")?;
    let mut books = Accounting::new(resumed.is_some(), s.credit_window);
    let (od, ad) = s.dims;
    let trainer = Trainer::new(s.trainer.clone(), od, ad, s.expert.as_ref(), resumed.as_ref())?;
    let first = PolicyUpdate { run: keys.run().to_owned(), snapshot: trainer.snapshot()? };
    tracing::info!("learner at policy version {}, {} env steps", first.snapshot.version, trainer.env_steps());
    let (policy_tx, policy_rx) = watch::channel(first);

    // Serve the current policy to actors that (re)start.
    let server = Server::declare(&session, keys.policy_latest(), 64).await?;
    let serve_rx = policy_rx.clone();
    tokio::spawn(async move {
        while let Ok(q) = server.next().await {
            let msg = serve_rx.borrow().clone();
            if let Err(e) = transport::reply(q, &msg).await {
                tracing::warn!("policy reply: {e}");
            }
        }
    });
    // Handshake: a joining actor's hello is checked against ours; a refused one's chunks are
    // booked as invalid.
    let hello_server = Server::declare(&session, keys.hello(), 64).await?;
    let ours = Hello {
        protocol_version: PROTOCOL_VERSION,
        run: keys.run().to_owned(),
        role: Role::Learner,
        id: 0,
        incarnation,
        obs_dim: od as u32,
        act_dim: ad as u32,
        config_hash: s.config_hash,
    };
    let refused: Refusals = Arc::new(Mutex::new(HashSet::new()));
    let refusing = refused.clone();
    tokio::spawn(async move {
        while let Ok(q) = hello_server.next().await {
            match handshake::answer(q, &ours).await {
                Ok(Answered { verdict: Ok(()), .. }) => {}
                Ok(Answered { theirs, verdict: Err(e) }) => {
                    let who = theirs.as_ref().map_or("an undecodable hello".to_owned(), |h| {
                        format!("{} {} ({:016x})", h.role, h.id, h.incarnation)
                    });
                    tracing::warn!("refused {who}: {e}");
                    if let Some(h) = theirs.filter(|h| h.role == Role::Actor) {
                        refusing.lock().expect("refusals lock").insert((h.id, h.incarnation));
                    }
                }
                Err(e) => tracing::warn!("hello reply: {e}"),
            }
        }
    });
    // Membership: joins and leaves, logged and counted.
    let members = Members::watch(&session, keys.members(), 256).await?;
    let live: Live = Arc::new(Mutex::new(HashMap::new()));
    let live_w = live.clone();
    let mkeys = keys.clone();
    tokio::spawn(async move {
        while let Ok(ev) = members.next().await {
            if let Some((role, id, inc)) = mkeys.parse_member(&ev.key) {
                tracing::info!("{} {role} {id} ({inc:016x})", if ev.joined { "joined:" } else { "left:" });
            }
            live_w.lock().expect("members lock").insert(ev.key, ev.joined);
        }
    });

    let (chunk_tx, chunk_rx) = mpsc::channel::<TrajectoryChunk>(32);
    // Set when the trainer ends: whether it ended well (its steps, or a stop) or with an error.
    let (done_tx, mut done_rx) = watch::channel(None::<bool>);
    let trainer_thread = {
        let ctx = TrainCtx {
            trainer,
            session: session.clone(),
            keys: keys.clone(),
            handle: tokio::runtime::Handle::current(),
            stop: shutdown.clone(),
            ckdir,
            run_dir: s.run_dir.clone(),
            chunks: chunk_rx,
            policy_tx,
            rewarder: RemoteRewarder::new(
                session.clone(),
                keys.clone(),
                shutdown.clone(),
                s.discriminator_timeout.max(Duration::from_secs(1)),
                s.dims,
            ),
            live: live.clone(),
            sample_only: s.sample_only,
        };
        tokio::task::spawn_blocking(move || {
            let result = train_loop(ctx);
            let _ = done_tx.send(Some(result.is_ok()));
            result
        })
    };

    // Ingest: decode, validate, book, grant credit, forward.
    let traj =
        Subscriber::<TrajectoryChunk>::declare(&session, keys.trajectories(), 256, DEFAULT_LIMIT).await?;
    let ledgers = Subscriber::<Ledger>::declare(&session, keys.ledgers(), 256, 1 << 20).await?;
    let control = Publisher::<Control>::declare(&session, keys.control()).await?;
    let metrics = JsonPublisher::declare(&session, keys.metrics(Role::Learner, 0)).await?;
    let mut credit_pubs: HashMap<u32, Publisher<Credit>> = HashMap::new();
    let mut stopped = false;
    let mut stop_sent_at: Option<Instant> = None;
    let mut last_stop: Option<Instant> = None;
    let mut leases = Leases::new(s.lease);
    let mut last_metrics = Instant::now();
    let mut say_stopping = false;
    let mut foreign_warned = HashSet::new();
    loop {
        let wake = tokio::select! {
            r = traj.recv() => Wake::Chunk(Box::new(r?)),
            r = ledgers.recv() => Wake::Ledger(r?),
            _ = done_rx.changed() => Wake::Tick,
            _ = shutdown.changed() => Wake::Tick,
            _ = tokio::time::sleep(Duration::from_millis(500)) => Wake::Tick,
        };
        if *done_rx.borrow() == Some(false) {
            // The trainer failed (a checkpoint that cannot be written, ...): the learner exits
            // with its error to be started again, and the actors, not told to stop, wait for it.
            break;
        }
        if (done_rx.borrow().is_some() || *shutdown.borrow() || stopped) && stop_sent_at.is_none() {
            // The trainer is done (or, on Ctrl-C / SIGTERM, saves and exits): stop taking work,
            // tell the actors, and book what they still send.
            stopped = true;
            stop_sent_at = Some(Instant::now());
            say_stopping = true;
        }
        // The stop is said again every second while draining: one said while a router was down
        // or an actor was cut off would leave that actor waiting for credit that never comes.
        if stop_sent_at.is_some()
            && !*shutdown.borrow()
            && last_stop.is_none_or(|t| t.elapsed() > Duration::from_secs(1))
        {
            control.put(&Control::Stop { reason: "the learner reached its step count".into() }).await?;
            last_stop = Some(Instant::now());
        }
        for (actor, inc) in leases.expired(&mut books, stopped) {
            tracing::warn!(
                "lease expired: actor {actor} ({inc:016x}) silent for over {:?}; its streams are closed",
                s.lease
            );
            control.put(&Control::LeaseExpired { actor, incarnation: inc }).await?;
        }
        if let Wake::Ledger(r) = wake {
            on_ledger(r, &keys, &mut books, &mut leases);
        } else if let Wake::Chunk(r) = wake {
            match r.message {
                Err(e) => books.undecodable(e.reason()),
                // Put on another actor's key: its actor id is not its sender's.
                Ok(c) if r.key != keys.trajectory(c.actor) => {
                    warn_foreign(&mut foreign_warned, &r.key, &c, "key");
                    books.foreign("key", Counts::of(&c));
                }
                Ok(c) => {
                    let problem = if c.run != keys.run() {
                        Some("run".to_owned())
                    } else if refused.lock().expect("refusals lock").contains(&(c.actor, c.incarnation)) {
                        Some("refused".to_owned())
                    } else {
                        let memory = policy_rx.borrow().snapshot.memory_size();
                        c.validate(od as u32, ad as u32, memory).err().map(|e| e.reason().to_owned())
                    };
                    let current = policy_rx.borrow().snapshot.version;
                    let stale = c.policy_version + s.max_policy_lag < current;
                    let verdict = books.admit(&c, problem.as_deref(), stale, stopped);
                    if let Verdict::Foreign(reason) = &verdict {
                        warn_foreign(&mut foreign_warned, &r.key, &c, reason);
                    } else if problem.is_none() {
                        leases.heard(c.actor, c.incarnation, &books);
                    }
                    if verdict == Verdict::Expired && leases.remind(c.actor, c.incarnation) {
                        let notice = Control::LeaseExpired { actor: c.actor, incarnation: c.incarnation };
                        control.put(&notice).await?;
                    }
                    if matches!(verdict, Verdict::Consume | Verdict::Stale) {
                        grant(&session, &keys, &mut credit_pubs, &c, s.credit_window, current).await?;
                    }
                    if verdict == Verdict::Consume {
                        // While the trainer is busy the channel is full; ledgers, the actors'
                        // heartbeats, are still heard meanwhile, so no lease ends for that.
                        loop {
                            tokio::select! {
                                permit = chunk_tx.reserve() => {
                                    match permit {
                                        Ok(p) => p.send(c),
                                        // The trainer has ended; what is left is booked after the stop.
                                        // Whether it ended well decides whether the actors are told
                                        // to stop: wait for its word (sent just after this channel
                                        // closes).
                                        Err(_) => {
                                            let _ = done_rx.wait_for(|d| d.is_some()).await;
                                            stopped = true;
                                        }
                                    }
                                    break;
                                }
                                r = ledgers.recv() => on_ledger(r?, &keys, &mut books, &mut leases),
                            }
                        }
                    }
                }
            }
        }
        if say_stopping || last_metrics.elapsed() > Duration::from_secs(1) {
            last_metrics = Instant::now();
            say_stopping = false;
            let doc = IngestMetrics {
                role: "learner",
                policy_version: policy_rx.borrow().snapshot.version,
                members: live_members(&live),
                accounting: &books,
                balanced: books.balanced(),
                stopping: stop_sent_at.is_some(),
            };
            metrics.put(&doc).await?;
        }
        if let Some(t) = stop_sent_at {
            // Drain what the actors still send after the stop, until every actor still a member
            // has sent its last ledger and every chunk it states has arrived (or 10 s: what is
            // missing then is booked lost at the tail).
            let members = live_actors(&live, &keys);
            if books.settled(|id, inc| members.contains(&(id, inc))) || t.elapsed() > Duration::from_secs(10)
            {
                break;
            }
        }
    }
    drop(chunk_tx);
    let unused = trainer_thread.await.map_err(|e| ServiceError::Thread(e.to_string()))??;
    books.unused(unused);
    books.close();
    run_dir::write_json(&s.run_dir.accounting(), &BooksReport::of(&books))?;
    tracing::info!(
        "accounting balanced: {} ({} steps published, {} consumed)",
        books.balanced(),
        books.published.steps,
        books.consumed.steps
    );
    transport::close(session, transport::CLOSE_TIMEOUT).await?;
    Ok(())
}

/// The learner's leases on actor incarnations: each is renewed by every chunk or ledger heard
/// from it (an actor sends its ledger at least once a second, also while it waits for credit);
/// one silent for longer than the lease is expired in the books and told so. A pause of the
/// learner process itself (SIGSTOP, or a machine too loaded to run it) is seen by a task that
/// ticks every 100 ms: after one, leases count from its end.
struct Leases {
    lease: Duration,
    heard: HashMap<(u32, u64), Instant>,
    reminded: HashMap<(u32, u64), Instant>,
    paused_until: Arc<Mutex<Instant>>,
}

impl Leases {
    fn new(lease: Duration) -> Self {
        let paused_until = Arc::new(Mutex::new(Instant::now()));
        let seen = paused_until.clone();
        tokio::spawn(async move {
            let mut last = Instant::now();
            loop {
                tokio::time::sleep(Duration::from_millis(100)).await;
                let now = Instant::now();
                if now.duration_since(last) > Duration::from_secs(1) {
                    *seen.lock().expect("pause lock") = now;
                }
                last = now;
            }
        });
        Self { lease, heard: HashMap::new(), reminded: HashMap::new(), paused_until }
    }

    fn heard(&mut self, actor: u32, incarnation: u64, books: &Accounting) {
        if !books.is_expired(actor, incarnation) {
            self.heard.insert((actor, incarnation), Instant::now());
        }
    }

    /// Incarnations whose lease ended now (none after the stop: actors are leaving anyway).
    fn expired(&mut self, books: &mut Accounting, stopped: bool) -> Vec<(u32, u64)> {
        if stopped {
            return Vec::new();
        }
        let paused_until = *self.paused_until.lock().expect("pause lock");
        let ended: Vec<_> = self
            .heard
            .iter()
            .filter(|(_, t)| (**t).max(paused_until).elapsed() > self.lease)
            .map(|(k, _)| *k)
            .collect();
        for k in &ended {
            self.heard.remove(k);
            books.expire(k.0, k.1);
            self.reminded.insert(*k, Instant::now());
        }
        ended
    }

    /// Whether to tell an expired incarnation again that it is (at most once a second).
    fn remind(&mut self, actor: u32, incarnation: u64) -> bool {
        let now = Instant::now();
        let last = self.reminded.entry((actor, incarnation)).or_insert(now - Duration::from_secs(2));
        let due = now.duration_since(*last) >= Duration::from_secs(1);
        if due {
            *last = now;
        }
        due
    }
}

/// Says once per key and reason that chunks which cannot be their actor's own arrive there (the
/// books count every one).
fn warn_foreign(warned: &mut HashSet<(String, String)>, key: &str, c: &TrajectoryChunk, reason: &str) {
    if warned.insert((key.to_owned(), reason.to_owned())) {
        tracing::warn!(
            "a chunk on {key} naming actor {} ({:016x}) stream {} seq {} is not its own ({reason}); \
             dropped, and counted under accounting.foreign",
            c.actor,
            c.incarnation,
            c.env,
            c.seq
        );
    }
}

/// Books an actor's ledger, which also renews its lease.
fn on_ledger(r: transport::Received<Ledger>, keys: &RunKeys, books: &mut Accounting, leases: &mut Leases) {
    match r.message {
        Ok(l) if l.run == keys.run() => {
            leases.heard(l.actor, l.incarnation, books);
            books.ledger(&l);
        }
        Ok(l) => tracing::warn!("ledger of another run '{}' on our key; ignored", l.run),
        Err(e) => tracing::warn!("undecodable ledger: {e}"),
    }
}

async fn grant(
    session: &Session,
    keys: &RunKeys,
    pubs: &mut HashMap<u32, Publisher<Credit>>,
    c: &TrajectoryChunk,
    window: u64,
    policy_version: u64,
) -> Result<(), TransportError> {
    if let std::collections::hash_map::Entry::Vacant(e) = pubs.entry(c.actor) {
        e.insert(Publisher::declare(session, keys.credit(c.actor)).await?);
    }
    let credit = Credit {
        run: keys.run().to_owned(),
        actor: c.actor,
        incarnation: c.incarnation,
        env: c.env,
        until_seq: c.seq + 1 + window,
        policy_version,
    };
    pubs[&c.actor].put(&credit).await?;
    Ok(())
}

struct TrainCtx {
    trainer: Trainer,
    session: Session,
    keys: RunKeys,
    handle: tokio::runtime::Handle,
    stop: watch::Receiver<bool>,
    ckdir: mag_protocol::checkpoint::CheckpointDir,
    run_dir: RunDir,
    chunks: mpsc::Receiver<TrajectoryChunk>,
    policy_tx: watch::Sender<PolicyUpdate>,
    rewarder: RemoteRewarder,
    live: Live,
    sample_only: bool,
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
