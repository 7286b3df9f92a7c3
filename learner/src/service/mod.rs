//! The learner service (`mag learner`): assembles the actors' chunks into PPO buffers (or SAC's
//! replay) through the [`Trainer`], has them scored by the discriminator service when the method
//! uses GAIL, broadcasts every new policy, checkpoints, and resumes from its run folder when
//! restarted.
//!
//! Threads: the async side receives, validates and books chunks (see [`mag_protocol::books`]), grants
//! credits, serves the current policy and watches membership; a blocking thread owns the
//! trainer. Between them a bounded channel: while an update runs, chunks wait there, then in the
//! subscriber's queue, then the actors' credit windows close, so memory stays bounded however
//! long the learner stalls. The queue sheds what it cannot hold (booked as a gap) rather than
//! hold up Zenoh's receive threads, which the trainer's score queries need.
//!
//! Error policy: bad messages are dropped and booked by reason (never an error); transport,
//! trainer and file failures end the service with a [`ServiceError`] after what it had
//! checkpointed, and `mag train` restarts it from there.

mod leases;
mod members;
mod remote;
mod training;

use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};

use mag_protocol::checkpoint::CheckpointError;
use mag_protocol::codec::PROTOCOL_VERSION;
use mag_protocol::expert::ExpertSet;
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{Control, Credit, Hello, Ledger, PolicyUpdate, TrajectoryChunk};
use mag_protocol::run_dir::{self, RunDir};
use mag_protocol::snapshot::SnapshotFileError;
use mag_protocol::transport::{
    self, JsonPublisher, Publisher, Session, Subscriber, TransportConfig, TransportError,
};
use serde::Serialize;
use tokio::sync::{mpsc, watch};

use self::leases::Leases;
use self::members::{Admissions, Live, SharedAdmissions, Standing, live_actors, live_members};
pub use self::remote::RemoteRewarder;
use self::training::{TrainCtx, TrainerThread};
use crate::trainer::{MetricsFileError, Trainer, TrainerConfig, TrainerError};
use mag_protocol::books::{Accounting, BooksReport, Counts, Limits, Verdict};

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
    /// The credit window, and what the books believe and keep.
    pub limits: Limits,
    /// Actor incarnations admitted (and refused) at most, each by its hello.
    pub max_incarnations: usize,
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

/// Chunks (and ledgers) that wait for the ingest at most; more are shed. Honest actors have at
/// most their credit window in flight per stream, so a run whose streams times the window exceed
/// it loses chunks while an update runs (booked lost, never trained on).
const INGEST_QUEUE: usize = 1024;

/// The largest encoded chunk of `limits.chunk_steps` steps and twice as many more (so that a
/// chunk a little too long is read and refused by name, `too_long`), of these sizes and this
/// memory: the decoder's bound, so a longer message is dropped as `too_large` unread.
fn chunk_bytes(limits: &Limits, (od, ad): (usize, usize), memory: usize) -> usize {
    let per_step = 2 * od + ad + 3;
    let floats = 2 * limits.chunk_steps as usize * per_step + od + memory;
    4 * floats + 4096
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

/// Runs the learner until its steps are trained and the actors' last chunks are booked, or until
/// `shutdown`, then writes its books.
pub async fn run(s: LearnerSettings, shutdown: watch::Receiver<bool>) -> Result<(), ServiceError> {
    let (mut ingest, trainer_thread) = Ingest::start(s, shutdown).await?;
    ingest.serve().await?;
    ingest.finish(trainer_thread).await
}

/// What the ingest loop woke up for.
enum Wake {
    /// Boxed: a chunk's header fields are several times a ledger's.
    Chunk(Box<transport::Received<TrajectoryChunk>>),
    Ledger(transport::Received<Ledger>),
    Tick,
}

/// Where the learner is in ending a run.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Taking work.
    Running,
    /// The trainer has ended (its chunk channel closed): the next tick decides whether the run
    /// stops or the learner fails.
    TrainerGone,
    /// Told every process to stop at `since` (said again every second, last at `said`); what
    /// arrives is booked after the stop until the actors are drained.
    Draining { since: Instant, said: Option<Instant> },
}

impl Phase {
    /// Whether work is no longer taken.
    fn stopped(self) -> bool {
        self != Phase::Running
    }
}

/// The learner's ingest: decodes, validates and books chunks and ledgers, grants credits,
/// forwards admitted chunks to the trainer's thread, keeps leases, and ends the run.
struct Ingest {
    keys: RunKeys,
    run_dir: RunDir,
    dims: (usize, usize),
    max_policy_lag: u64,
    credit_window: u64,
    /// The newest policy version a chunk may carry beyond the learner's own: a resumed
    /// learner's predecessor may have broadcast up to a checkpoint interval past its last
    /// checkpoint.
    predecessor_reach: u64,
    lease: Duration,
    session: Session,
    _token: transport::LivelinessToken,
    traj: Subscriber<TrajectoryChunk>,
    ledgers: Subscriber<Ledger>,
    control: Publisher<Control>,
    metrics: JsonPublisher,
    credit_pubs: HashMap<u32, Publisher<Credit>>,
    books: Accounting,
    leases: Leases,
    policy: watch::Receiver<PolicyUpdate>,
    admissions: SharedAdmissions,
    live: Live,
    /// Chunks for the trainer's thread; dropped at the end.
    chunks: Option<mpsc::Sender<TrajectoryChunk>>,
    /// Set when the trainer ends: whether it ended well (its steps, or a stop) or with an error.
    trainer_done: watch::Receiver<Option<bool>>,
    shutdown: watch::Receiver<bool>,
    phase: Phase,
    /// Publish the ingest metrics at the next chance (the stop has just begun).
    say_now: bool,
    last_metrics: Instant,
    foreign_warned: HashSet<(String, String)>,
}

impl Ingest {
    /// Joins the run, resumes the trainer from the run folder's checkpoints, starts the servers
    /// and the trainer's thread.
    async fn start(
        s: LearnerSettings,
        shutdown: watch::Receiver<bool>,
    ) -> Result<(Self, TrainerThread), ServiceError> {
        let keys = s.keys.clone();
        let incarnation = mag_protocol::keys::incarnation();
        s.run_dir.create()?;
        let session = transport::open(&s.transport).await?;
        let token = transport::declare_token(&session, keys.member(Role::Learner, 0, incarnation)).await?;

        let ckdir = s.run_dir.checkpoints(s.trainer.method.kind());
        let resumed = ckdir.resume("learner")?;
        let (od, ad) = s.dims;
        let trainer = Trainer::new(s.trainer.clone(), od, ad, s.expert.as_ref(), resumed.as_ref())?;
        let first = PolicyUpdate { run: keys.run().to_owned(), snapshot: trainer.snapshot()? };
        tracing::info!(
            "learner at policy version {}, {} env steps",
            first.snapshot.version,
            trainer.env_steps()
        );
        let first_version = first.snapshot.version;
        let (policy_tx, policy) = watch::channel(first);
        members::serve_policy(&session, &keys, policy.clone()).await?;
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
        let admissions = Admissions::load(s.run_dir.admissions(), s.max_incarnations)?;
        let admissions = std::sync::Arc::new(std::sync::Mutex::new(admissions));
        members::answer_hellos(&session, &keys, ours, admissions.clone()).await?;
        let live = members::watch_members(&session, &keys).await?;

        let (chunk_tx, chunk_rx) = mpsc::channel::<TrajectoryChunk>(32);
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
        let (trainer_thread, trainer_done) = training::spawn(ctx);
        let chunk_limit = chunk_bytes(&s.limits, s.dims, policy.borrow().snapshot.memory_size());
        let ingest = Self {
            // Any actor may put on these: a flood is shed here, never waited for (see
            // `transport`), and what a shed chunk leaves is a gap, booked lost.
            traj: Subscriber::declare_shedding(&session, keys.trajectories(), INGEST_QUEUE, chunk_limit)
                .await?,
            ledgers: Subscriber::declare_shedding(&session, keys.ledgers(), INGEST_QUEUE, 1 << 20).await?,
            control: Publisher::declare(&session, keys.control()).await?,
            metrics: JsonPublisher::declare(&session, keys.metrics(Role::Learner, 0)).await?,
            credit_pubs: HashMap::new(),
            books: Accounting::new(resumed.is_some(), s.limits),
            predecessor_reach: if resumed.is_some() {
                first_version.saturating_add(s.trainer.checkpoint_interval())
            } else {
                0
            },
            leases: Leases::new(s.lease),
            keys,
            run_dir: s.run_dir,
            dims: s.dims,
            max_policy_lag: s.max_policy_lag,
            credit_window: s.limits.credit_window,
            lease: s.lease,
            session,
            _token: token,
            policy,
            admissions,
            live,
            chunks: Some(chunk_tx),
            trainer_done,
            shutdown,
            phase: Phase::Running,
            say_now: false,
            last_metrics: Instant::now(),
            foreign_warned: HashSet::new(),
        };
        Ok((ingest, trainer_thread))
    }

    /// Takes chunks and ledgers until the run has ended and the actors are drained, or the
    /// trainer failed.
    async fn serve(&mut self) -> Result<(), ServiceError> {
        loop {
            let wake = tokio::select! {
                r = self.traj.recv() => Wake::Chunk(Box::new(r?)),
                r = self.ledgers.recv() => Wake::Ledger(r?),
                _ = self.trainer_done.changed() => Wake::Tick,
                _ = self.shutdown.changed() => Wake::Tick,
                _ = tokio::time::sleep(Duration::from_millis(500)) => Wake::Tick,
            };
            if *self.trainer_done.borrow() == Some(false) {
                // The trainer failed (a checkpoint that cannot be written, ...): the learner exits
                // with its error to be started again, and the actors, not told to stop, wait for it.
                return Ok(());
            }
            self.tick().await?;
            match wake {
                Wake::Chunk(r) => self.on_chunk(*r).await?,
                Wake::Ledger(r) => self.on_ledger(r),
                Wake::Tick => {}
            }
            self.publish_metrics().await?;
            if self.drained() {
                return Ok(());
            }
        }
    }

    /// The stop and the leases: what falls due whatever woke the ingest.
    async fn tick(&mut self) -> Result<(), ServiceError> {
        let shutdown = *self.shutdown.borrow();
        let ending = self.trainer_done.borrow().is_some() || shutdown || self.phase == Phase::TrainerGone;
        if ending && !matches!(self.phase, Phase::Draining { .. }) {
            // The trainer is done (or, on Ctrl-C / SIGTERM, saves and exits): stop taking work,
            // tell the actors, and book what they still send.
            self.phase = Phase::Draining { since: Instant::now(), said: None };
            self.say_now = true;
        }
        // The stop is said again every second while draining: one said while a router was down
        // or an actor was cut off would leave that actor waiting for credit that never comes.
        if let Phase::Draining { said, .. } = &mut self.phase
            && !shutdown
            && said.is_none_or(|t| t.elapsed() > Duration::from_secs(1))
        {
            self.control.put(&Control::Stop { reason: "the learner reached its step count".into() }).await?;
            *said = Some(Instant::now());
        }
        // Ledgers that arrived while this loop was held up renew their leases before any lease is
        // judged: a put blocked on a cut-off peer (Zenoh closes that link after its timeout) once
        // held it 12 s, and an actor on another host that had sent a ledger every second expired.
        while let Some(r) = self.ledgers.try_recv() {
            self.on_ledger(r);
        }
        for (actor, inc) in self.leases.expired(&mut self.books, self.phase.stopped()) {
            tracing::warn!(
                "lease expired: actor {actor} ({inc:016x}) silent for over {:?}; its streams are closed",
                self.lease
            );
            self.control.put(&Control::LeaseExpired { actor, incarnation: inc }).await?;
        }
        Ok(())
    }

    /// Books a chunk by its verdict; grants credit for it and forwards it to the trainer when
    /// it is consumed.
    async fn on_chunk(&mut self, r: transport::Received<TrajectoryChunk>) -> Result<(), ServiceError> {
        let c = match r.message {
            Err(e) => {
                self.books.undecodable(e.reason());
                // The first and then every power of two, so that a flood cannot flood the log.
                let n: u64 = self.books.undecodable.values().sum();
                if n.is_power_of_two() {
                    tracing::warn!("an undecodable chunk on {} ({n} so far): {e}", r.key);
                }
                return Ok(());
            }
            Ok(c) => c,
        };
        // Put on another actor's key: its actor id is not its sender's.
        if r.key != self.keys.trajectory(c.actor) {
            warn_foreign(&mut self.foreign_warned, &r.key, &c, "key");
            self.books.foreign("key", Counts::of(&c));
            return Ok(());
        }
        let current = self.policy.borrow().snapshot.version;
        let standing = self.admissions.lock().expect("admissions lock").standing(c.actor, c.incarnation);
        let refusal = match standing {
            Standing::Unknown => Some("no_hello"),
            Standing::Refused => Some("refused"),
            // Not a version this learner (or its predecessor) can have issued: taken, it would
            // lift the learner's own past it.
            Standing::Admitted if c.policy_version > current.max(self.predecessor_reach) => {
                Some("policy_ahead")
            }
            Standing::Admitted => None,
        };
        if let Some(reason) = refusal {
            warn_foreign(&mut self.foreign_warned, &r.key, &c, reason);
            self.books.foreign(reason, Counts::of(&c));
            return Ok(());
        }
        let problem = self.problem(&c);
        let stale = c.policy_version.saturating_add(self.max_policy_lag) < current;
        let verdict = self.books.admit(&c, problem.as_deref(), stale, self.phase.stopped());
        if let Verdict::Foreign(reason) = &verdict {
            warn_foreign(&mut self.foreign_warned, &r.key, &c, reason);
        } else if problem.is_none() {
            self.leases.heard(c.actor, c.incarnation, &self.books);
        }
        if verdict == Verdict::Expired && self.leases.remind(c.actor, c.incarnation) {
            let notice = Control::LeaseExpired { actor: c.actor, incarnation: c.incarnation };
            self.control.put(&notice).await?;
        }
        if matches!(verdict, Verdict::Consume | Verdict::Stale) {
            grant(&self.session, &self.keys, &mut self.credit_pubs, &c, self.credit_window, current).await?;
        }
        if verdict == Verdict::Consume {
            self.forward(c).await?;
        }
        Ok(())
    }

    /// Why a chunk of an admitted actor cannot be trained on, if it cannot: of another run, or
    /// not of this run's shapes.
    fn problem(&self, c: &TrajectoryChunk) -> Option<String> {
        let (od, ad) = self.dims;
        if c.run != self.keys.run() {
            Some("run".to_owned())
        } else {
            let memory = self.policy.borrow().snapshot.memory_size();
            c.validate(od as u32, ad as u32, memory).err().map(|e| e.reason().to_owned())
        }
    }

    /// Hands a consumed chunk to the trainer. While the trainer is busy the channel is full;
    /// ledgers, the actors' heartbeats, are still heard meanwhile, so no lease ends for that.
    async fn forward(&mut self, c: TrajectoryChunk) -> Result<(), ServiceError> {
        let Some(tx) = self.chunks.clone() else { return Ok(()) };
        loop {
            tokio::select! {
                permit = tx.reserve() => {
                    match permit {
                        Ok(p) => p.send(c),
                        // The trainer has ended; what is left is booked after the stop. Whether
                        // it ended well decides whether the actors are told to stop: wait for its
                        // word (sent just after this channel closes).
                        Err(_) => {
                            let _ = self.trainer_done.wait_for(|d| d.is_some()).await;
                            if self.phase == Phase::Running {
                                self.phase = Phase::TrainerGone;
                            }
                        }
                    }
                    return Ok(());
                }
                r = self.ledgers.recv() => self.on_ledger(r?),
            }
        }
    }

    /// Books an actor's ledger, which also renews its lease: one on its own key, of this run,
    /// of an admitted incarnation; any other is counted by reason in `ledgers_refused`.
    fn on_ledger(&mut self, r: transport::Received<Ledger>) {
        let l = match r.message {
            Ok(l) => l,
            Err(_) => return self.books.refuse_ledger("undecodable"),
        };
        let standing = || self.admissions.lock().expect("admissions lock").standing(l.actor, l.incarnation);
        let refusal = if r.key != self.keys.ledger(l.actor) {
            Some("key")
        } else if l.run != self.keys.run() {
            Some("run")
        } else if standing() != Standing::Admitted {
            Some("no_hello")
        } else {
            None
        };
        match refusal {
            Some(reason) => self.books.refuse_ledger(reason),
            None => {
                self.leases.heard(l.actor, l.incarnation, &self.books);
                self.books.ledger(&l);
            }
        }
    }

    /// The ingest metrics, once a second and when the stop begins.
    async fn publish_metrics(&mut self) -> Result<(), ServiceError> {
        if !self.say_now && self.last_metrics.elapsed() <= Duration::from_secs(1) {
            return Ok(());
        }
        self.last_metrics = Instant::now();
        self.say_now = false;
        self.books.shed = self.traj.shed() + self.ledgers.shed();
        let doc = IngestMetrics {
            role: "learner",
            policy_version: self.policy.borrow().snapshot.version,
            members: live_members(&self.live),
            accounting: &self.books,
            balanced: self.books.balanced(),
            stopping: matches!(self.phase, Phase::Draining { .. }),
        };
        self.metrics.put(&doc).await?;
        Ok(())
    }

    /// Whether the drain after the stop is over: every actor still a member has sent its last
    /// ledger and every chunk it states has arrived (or 10 s have passed: what is missing then
    /// is booked lost at the tail).
    fn drained(&self) -> bool {
        let Phase::Draining { since, .. } = self.phase else { return false };
        let members = live_actors(&self.live, &self.keys);
        self.books.settled(|id, inc| members.contains(&(id, inc)))
            || since.elapsed() > Duration::from_secs(10)
    }

    /// Waits for the trainer's thread, closes the books and writes them, and leaves the run.
    async fn finish(mut self, trainer_thread: TrainerThread) -> Result<(), ServiceError> {
        self.chunks = None;
        let unused = trainer_thread.await.map_err(|e| ServiceError::Thread(e.to_string()))??;
        self.books.unused(unused);
        self.books.shed = self.traj.shed() + self.ledgers.shed();
        self.books.close();
        run_dir::write_json(&self.run_dir.accounting(), &BooksReport::of(&self.books))?;
        tracing::info!(
            "accounting balanced: {} ({} steps published, {} consumed)",
            self.books.balanced(),
            self.books.published.steps,
            self.books.consumed.steps
        );
        transport::leave(self.session, "learner").await;
        Ok(())
    }
}

/// Says once per key and reason that chunks which cannot be their actor's own arrive there (the
/// books count every one).
fn warn_foreign(warned: &mut HashSet<(String, String)>, key: &str, c: &TrajectoryChunk, reason: &str) {
    // Keys are the sender's choice: past a few hundred, a flood is not logged further.
    if warned.len() < 256 && warned.insert((key.to_owned(), reason.to_owned())) {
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
        until_seq: c.seq.saturating_add(1).saturating_add(window),
        policy_version,
    };
    pubs[&c.actor].put(&credit).await?;
    Ok(())
}
