//! The actor process (`mag actor`): K environments acting with the protocol's policy snapshot,
//! publishing trajectory chunks.
//!
//! Before its first step it fetches the current policy from the learner's queryable (and keeps
//! asking until it gets one), so it never acts with weights nobody trained. New policies are
//! swapped in between chunks. Each environment's stream of chunks is numbered within this
//! process start (incarnation) and carries its step and episode counts, so the learner can
//! account for every step; a chunk is sent only within the learner's credit window.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use mag_protocol::codec::{DEFAULT_LIMIT, PROTOCOL_VERSION};
use mag_protocol::exploration::Exploration;
use mag_protocol::floats::Floats;
use mag_protocol::handshake::{self, Refused};
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{Control, Credit, Hello, Ledger, PolicyUpdate, StreamTally, TrajectoryChunk};
use mag_protocol::snapshot::{InvalidSnapshot, PolicySnapshot};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_protocol::stats::mean_or_nan;
use mag_protocol::transport::{self, JsonPublisher, Publisher, Subscriber, TransportConfig, TransportError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tokio::sync::watch;

use mag_sim::acting::{Acting, Choice};
use mag_sim::auv_env::{AuvEnv, AuvModel, Mode};
use mag_sim::config::SceneConfig;
use mag_sim::env::{EnvError, VecEnv};
use mag_sim::snapshot_policy::ShapeMismatch;

/// Everything an actor process is started with.
pub struct ActorSettings {
    pub scene: SceneConfig,
    /// The run seed; the actor's own derives from it, its id and its incarnation.
    pub seed: u64,
    /// This actor's id within the run; `None`: a random one (replicas of one service).
    pub id: Option<u32>,
    /// Environments stepped together, their policy outputs computed in one batch.
    pub envs: u32,
    /// Steps per chunk (ML-Agents' time horizon).
    pub chunk_steps: u32,
    /// Chunks an environment may send beyond the learner's last credit.
    pub window: u64,
    /// Where to write the actor's final counts ([`ActorReport`]) when it exits.
    pub report: Option<PathBuf>,
    pub transport: TransportConfig,
    pub keys: RunKeys,
    /// Hash of the resolved scene config (`Scene::config_hash`), checked in the handshake.
    pub config_hash: u64,
}

/// Error policy: undecodable or foreign messages are skipped with a warning; a policy from the
/// learner that does not fit this actor, a transport failure or a broken environment ends the
/// actor with one of these (`mag train` restarts it).
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    #[error("envs, chunk_steps and window must each be at least 1")]
    Settings,
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("the learner's policy: {0}")]
    InvalidPolicy(#[from] InvalidSnapshot),
    #[error("the learner's policy: {0}")]
    PolicyShape(#[from] ShapeMismatch),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("the learner refused this actor: {0}")]
    Refused(#[from] Refused),
}

/// An actor's metrics on `metrics/actor/<id>`, once a second.
#[derive(Debug, Serialize)]
struct ActorMetrics {
    role: &'static str,
    id: u32,
    incarnation: String,
    env_steps: u64,
    chunks: u64,
    episodes: u64,
    captures: u64,
    /// Policies fetched from `policy/latest` because a credit showed a newer version than the
    /// broadcasts had brought (a lost broadcast).
    policy_fetches: u64,
    leases_expired: u64,
    /// Policy updates refused: of another run, invalid, or of other observation or action sizes.
    policies_refused: u64,
    sps: f64,
    /// Mean return of the episodes finished since the previous metrics (NaN: none).
    episodic_return: f64,
    policy_version: u64,
}

/// What an actor says it published, written when it exits (`actors/actor-<id>.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorReport {
    pub id: u32,
    pub incarnation: String,
    pub published_steps: u64,
    pub published_chunks: u64,
    pub published_episodes: u64,
    pub captures: u64,
    pub policy_fetches: u64,
    /// Times the learner's lease on this actor expired, each ending an incarnation.
    pub leases_expired: u64,
    /// Broadcast policy updates refused (see `metrics/actor/<id>`'s `policies_refused`).
    #[serde(default)]
    pub policies_refused: u64,
    /// Per environment stream of the last incarnation: what it published (its ledger). The
    /// `published_*` counts are their sums.
    pub streams: Vec<StreamTally>,
}

/// One environment's chunk stream.
struct Stream {
    seq: u64,
    steps: u64,
    episodes: u64,
    until_seq: u64,
    chunk: TrajectoryChunk,
}

impl Stream {
    fn tally(&self, env: usize) -> StreamTally {
        StreamTally { env: env as u32, chunks: self.seq, steps: self.steps, episodes: self.episodes }
    }
}

/// The learner's policy version as credits show it, and since when this actor has held an older
/// one: the broadcast it missed is fetched once it is a second late (a broadcast in flight
/// usually arrives before).
#[derive(Default)]
struct Behind {
    learner_version: u64,
    since: Option<Instant>,
}

impl Behind {
    fn credit(&mut self, c: &Credit) {
        self.learner_version = self.learner_version.max(c.policy_version);
    }

    /// Whether to fetch the current policy now.
    fn due(&mut self, held: u64) -> bool {
        if self.learner_version <= held {
            self.since = None;
            return false;
        }
        let since = *self.since.get_or_insert_with(Instant::now);
        since.elapsed() > Duration::from_secs(1)
    }
}

#[derive(Default)]
struct Totals {
    steps: u64,
    chunks: u64,
    episodes: u64,
    captures: u64,
    policy_fetches: u64,
    leases_expired: u64,
    policies_refused: u64,
    returns: Vec<f64>,
}

/// One incarnation of the actor: its member token, environments and chunk streams. A process
/// start begins one; so does an expired lease.
struct Life {
    incarnation: u64,
    _token: transport::LivelinessToken,
    venv: VecEnv<AuvEnv>,
    rng: ChaCha8Rng,
    /// Each environment's memory and exploration noise, drawn from `rng`.
    acting: Acting,
    streams: Vec<Stream>,
    /// Return so far of each environment's episode.
    running: Vec<f64>,
}

impl Life {
    async fn begin(
        session: &transport::Session,
        a: &ActorSettings,
        id: u32,
        model: &Arc<AuvModel>,
    ) -> Result<Self, ActorError> {
        let incarnation = mag_protocol::keys::incarnation();
        let token = transport::declare_token(session, a.keys.member(Role::Actor, id, incarnation)).await?;
        let k = a.envs as usize;
        let seed = mag_protocol::seeds::actor(a.seed, id, incarnation);
        let venv = VecEnv::new((0..k).map(|_| AuvEnv::new(model.clone(), Mode::Training)).collect(), seed)?;
        let streams = (0..k)
            .map(|i| Stream {
                seq: 0,
                steps: 0,
                episodes: 0,
                until_seq: a.window,
                chunk: empty_chunk(a.keys.run(), id, incarnation, i as u32),
            })
            .collect();
        Ok(Self {
            incarnation,
            _token: token,
            venv,
            rng: ChaCha8Rng::seed_from_u64(seed),
            acting: Acting::new(Exploration::new(), Vec::new()),
            streams,
            running: vec![0.0; k],
        })
    }

    fn ledger(&self, run: &str, actor: u32, last: bool) -> Ledger {
        Ledger { run: run.to_owned(), actor, incarnation: self.incarnation, last, streams: self.tallies() }
    }

    fn tallies(&self) -> Vec<StreamTally> {
        self.streams.iter().enumerate().map(|(i, s)| s.tally(i)).collect()
    }

    /// Raises a stream's window by a credit of this incarnation.
    fn credit(&mut self, c: &Credit, behind: &mut Behind) {
        if c.incarnation == self.incarnation && (c.env as usize) < self.streams.len() {
            let s = &mut self.streams[c.env as usize];
            s.until_seq = s.until_seq.max(c.until_seq);
            behind.credit(c);
        }
    }
}

/// What the actor does after an event.
enum Flow {
    Go,
    /// The learner's lease on this incarnation expired: begin another.
    Expired,
    /// Leave: told to stop (with the learner's reason), or shut down (`None`).
    Stop(Option<String>),
}

/// The actor's links to the run.
struct Links {
    session: transport::Session,
    traj: Publisher<TrajectoryChunk>,
    metrics: JsonPublisher,
    policies: Subscriber<PolicyUpdate>,
    credits: Subscriber<Credit>,
    ledgers: Publisher<Ledger>,
    control: Subscriber<Control>,
}

impl Links {
    async fn open(a: &ActorSettings, id: u32) -> Result<Self, ActorError> {
        let keys = &a.keys;
        let session = transport::open(&a.transport).await?;
        Ok(Self {
            traj: Publisher::declare(&session, keys.trajectory(id)).await?,
            metrics: JsonPublisher::declare(&session, keys.metrics(Role::Actor, id)).await?,
            policies: Subscriber::declare(&session, keys.policy(), 4, DEFAULT_LIMIT).await?,
            credits: Subscriber::declare(&session, keys.credit(id), 1024, 4096).await?,
            ledgers: Publisher::declare(&session, keys.ledger(id)).await?,
            control: Subscriber::declare(&session, keys.control(), 16, 4096).await?,
            session,
        })
    }
}

/// A running actor process: one method per event of its loop.
struct Actor {
    a: ActorSettings,
    id: u32,
    links: Links,
    model: Arc<AuvModel>,
    life: Life,
    policy: PolicySnapshot,
    totals: Totals,
    behind: Behind,
    /// Returns already in a metrics message.
    reported_returns: usize,
    started: Instant,
    last_metrics: Instant,
}

/// Runs an actor until the learner says stop or `shutdown` is set.
pub async fn run(a: ActorSettings, mut shutdown: watch::Receiver<bool>) -> Result<(), ActorError> {
    let Some(mut actor) = Actor::join(a, &mut shutdown).await? else { return Ok(()) };
    let stop = actor.serve(&mut shutdown).await?;
    actor.leave(stop).await
}

impl Actor {
    /// Opens the links, says hello and fetches the policy; `None` if shut down meanwhile.
    async fn join(
        a: ActorSettings,
        shutdown: &mut watch::Receiver<bool>,
    ) -> Result<Option<Self>, ActorError> {
        if a.envs == 0 || a.chunk_steps == 0 || a.window == 0 {
            return Err(ActorError::Settings);
        }
        let id = a.id.unwrap_or(mag_protocol::keys::incarnation() as u32 & 0x7fff_ffff);
        let links = Links::open(&a, id).await?;
        let model = AuvModel::new(&a.scene);
        let life = Life::begin(&links.session, &a, id, &model).await?;
        if !greet(&links, &a, id, life.incarnation, shutdown).await? {
            return Ok(None);
        }
        let Some(policy) =
            fetch_policy(&links.session, &a.keys.policy_latest(), a.keys.run(), shutdown).await?
        else {
            return Ok(None);
        };
        tracing::info!(
            "actor {id} (incarnation {:016x}) starts with policy version {}",
            life.incarnation,
            policy.version
        );
        Ok(Some(Self {
            a,
            id,
            links,
            model,
            life,
            policy,
            totals: Totals::default(),
            behind: Behind::default(),
            reported_returns: 0,
            started: Instant::now(),
            last_metrics: Instant::now(),
        }))
    }

    /// Acts, publishes and takes what the learner sent, chunk after chunk, until told to leave.
    async fn serve(&mut self, shutdown: &mut watch::Receiver<bool>) -> Result<Option<String>, ActorError> {
        loop {
            self.act()?;
            let mut expired = false;
            match self.publish(shutdown).await? {
                Flow::Stop(reason) => return Ok(reason),
                Flow::Expired => expired = true,
                Flow::Go => {}
            }
            self.adopt_policies();
            self.fetch_if_behind().await?;
            match self.on_control() {
                Flow::Stop(reason) => return Ok(reason),
                Flow::Expired => expired = true,
                Flow::Go => {}
            }
            if expired {
                if !self.reincarnate(shutdown).await? {
                    return Ok(None);
                }
                continue;
            }
            if *shutdown.borrow() {
                return Ok(None);
            }
            self.report_if_due().await?;
        }
    }

    /// One chunk's worth of steps for every environment, appended to its stream's chunk.
    fn act(&mut self) -> Result<(), ActorError> {
        let (od, ad) = (AUV_OBS_DIM, AUV_ACT_DIM);
        let life = &mut self.life;
        for _ in 0..self.a.chunk_steps {
            life.acting.step(&self.policy, &mut life.venv, Choice::Policy, &mut life.rng)?;
            let ms = self.policy.memory_size();
            for (i, s) in life.streams.iter_mut().enumerate() {
                let step = life.venv.steps()[i];
                let c = &mut s.chunk;
                if c.flags.is_empty() {
                    c.memory = Floats(life.acting.memory_before()[i * ms..(i + 1) * ms].to_vec());
                }
                c.obs.0.extend_from_slice(&life.acting.obs_before()[i * od..(i + 1) * od]);
                c.actions.0.extend_from_slice(&life.acting.actions()[i * ad..(i + 1) * ad]);
                c.log_probs.0.push(life.acting.log_probs()[i]);
                c.rewards.0.push(step.reward);
                c.flags.push(step.flags());
                life.running[i] += f64::from(step.reward);
                if step.done() {
                    c.final_obs.0.extend_from_slice(life.venv.final_obs(i));
                    self.totals.returns.push(life.running[i]);
                    self.totals.captures += u64::from(step.terminated && step.reward > 0.0);
                    life.running[i] = 0.0;
                }
            }
        }
        Ok(())
    }

    /// Publishes every stream's chunk, each once its credit window allows.
    async fn publish(&mut self, shutdown: &mut watch::Receiver<bool>) -> Result<Flow, ActorError> {
        for i in 0..self.life.streams.len() {
            match self.await_credit(i, shutdown).await? {
                Flow::Go => self.send_chunk(i).await?,
                other => return Ok(other),
            }
        }
        Ok(Flow::Go)
    }

    /// Waits until stream `i` may send, hearing the stop meanwhile.
    async fn await_credit(
        &mut self,
        i: usize,
        shutdown: &mut watch::Receiver<bool>,
    ) -> Result<Flow, ActorError> {
        let mut idle_seconds = 0;
        loop {
            while let Some(r) = self.links.credits.try_recv() {
                if let Ok(c) = r.message {
                    self.life.credit(&c, &mut self.behind);
                }
            }
            if self.life.streams[i].seq < self.life.streams[i].until_seq {
                return Ok(Flow::Go);
            }
            tokio::select! {
                r = self.links.credits.recv() => {
                    if let Ok(c) = r?.message {
                        self.life.credit(&c, &mut self.behind);
                    }
                }
                _ = tokio::time::sleep(Duration::from_secs(1)) => {
                    // The ledger doubles as a heartbeat: the learner's lease on a waiting actor
                    // stays renewed.
                    self.links.ledgers.put(&self.life.ledger(self.a.keys.run(), self.id, false)).await?;
                    idle_seconds += 1;
                    if idle_seconds >= 3 {
                        // The learner may have restarted and lost our stream: one more chunk
                        // lets it see us and send credit again.
                        self.life.streams[i].until_seq = self.life.streams[i].seq + 1;
                    }
                }
                // A learner that has stopped grants no more credit: without this an actor
                // waited 3 s per stream and sent chunks that trailed everyone's leaving.
                r = self.links.control.recv() => match Told::of(r?.message, self.id, self.life.incarnation) {
                    Told::Stop(reason) => return Ok(Flow::Stop(Some(reason))),
                    Told::Expired => return Ok(Flow::Expired),
                    Told::Nothing => {}
                },
                _ = shutdown.changed() => return Ok(Flow::Stop(None)),
            }
        }
    }

    /// Sends stream `i`'s chunk and starts its next one.
    async fn send_chunk(&mut self, i: usize) -> Result<(), ActorError> {
        let (run, id, od) = (self.a.keys.run(), self.id, AUV_OBS_DIM);
        let s = &mut self.life.streams[i];
        let mut c = std::mem::replace(&mut s.chunk, empty_chunk(run, id, self.life.incarnation, i as u32));
        c.seq = s.seq;
        c.first_step = s.steps;
        c.first_episode = s.episodes;
        c.policy_version = self.policy.version;
        c.next_obs = Floats(self.life.venv.obs()[i * od..(i + 1) * od].to_vec());
        let (n, eps) = (c.steps() as u64, c.flags.iter().filter(|f| **f != 0).count() as u64);
        self.links.traj.put(&c).await?;
        s.seq += 1;
        s.steps += n;
        s.episodes += eps;
        self.totals.steps += n;
        self.totals.episodes += eps;
        self.totals.chunks += 1;
        Ok(())
    }

    /// Swaps in the newest broadcast policy that arrived; counts and logs the refused ones.
    fn adopt_policies(&mut self) {
        while let Some(r) = self.links.policies.try_recv() {
            let verdict = r.message.map_err(|e| format!("undecodable: {e}")).and_then(|u| {
                let fits = adoptable(&u, self.a.keys.run(), self.policy.version)?;
                Ok(fits.then_some(u.snapshot))
            });
            match verdict {
                Ok(Some(p)) => self.policy = p,
                Ok(None) => {}
                Err(why) => {
                    self.totals.policies_refused += 1;
                    // Every refusal is counted; the log says the first and then every power of
                    // two, so that a flood of them cannot flood it.
                    if self.totals.policies_refused.is_power_of_two() {
                        tracing::warn!(
                            "actor {}: policy update on {} refused ({} so far): {why}",
                            self.id,
                            r.key,
                            self.totals.policies_refused
                        );
                    }
                }
            }
        }
    }

    /// Fetches the policy the credits announce once its broadcast is overdue.
    async fn fetch_if_behind(&mut self) -> Result<(), ActorError> {
        if !self.behind.due(self.policy.version) {
            return Ok(());
        }
        let (id, key) = (self.id, self.a.keys.policy_latest());
        let timeout = Duration::from_secs(2);
        match transport::query::<PolicyUpdate, PolicyUpdate>(
            &self.links.session,
            &key,
            None,
            timeout,
            DEFAULT_LIMIT,
        )
        .await?
        {
            Some(Ok(u)) if adoptable(&u, self.a.keys.run(), self.policy.version) == Ok(true) => {
                tracing::info!(
                    "actor {id} missed the broadcast of policy {}; fetched version {}",
                    self.behind.learner_version,
                    u.snapshot.version
                );
                self.policy = u.snapshot;
                self.totals.policy_fetches += 1;
            }
            _ => tracing::warn!("actor {id}: fetching the policy the credits announce failed; retrying"),
        }
        self.behind.since = None;
        Ok(())
    }

    /// What the control messages that arrived say.
    fn on_control(&mut self) -> Flow {
        let mut flow = Flow::Go;
        while let Some(r) = self.links.control.try_recv() {
            match Told::of(r.message, self.id, self.life.incarnation) {
                Told::Stop(reason) => return Flow::Stop(Some(reason)),
                Told::Expired => flow = Flow::Expired,
                Told::Nothing => {}
            }
        }
        flow
    }

    /// Ends this incarnation and begins the next; `false` if shut down meanwhile.
    ///
    /// Frozen past the learner's lease (SIGSTOP, a long partition): what this incarnation holds
    /// belongs to streams the learner has closed. Its streams end here; a new incarnation starts
    /// from fresh episodes with the current policy.
    async fn reincarnate(&mut self, shutdown: &mut watch::Receiver<bool>) -> Result<bool, ActorError> {
        let (id, run) = (self.id, self.a.keys.run().to_owned());
        tracing::warn!(
            "actor {id}: the learner's lease on incarnation {:016x} expired; discarding what it held",
            self.life.incarnation
        );
        self.links.ledgers.put(&self.life.ledger(&run, id, true)).await?;
        let Some(p) = fetch_policy(&self.links.session, &self.a.keys.policy_latest(), &run, shutdown).await?
        else {
            return Ok(false);
        };
        self.policy = p;
        self.life = Life::begin(&self.links.session, &self.a, id, &self.model).await?;
        // The learner takes chunks of an incarnation that greeted it, and only those.
        if !greet(&self.links, &self.a, id, self.life.incarnation, shutdown).await? {
            return Ok(false);
        }
        self.behind = Behind::default();
        self.totals.leases_expired += 1;
        tracing::info!(
            "actor {id} goes on as incarnation {:016x} with policy version {}",
            self.life.incarnation,
            self.policy.version
        );
        Ok(true)
    }

    /// Metrics and a ledger, once a second.
    async fn report_if_due(&mut self) -> Result<(), ActorError> {
        if self.last_metrics.elapsed() <= Duration::from_secs(1) {
            return Ok(());
        }
        self.last_metrics = Instant::now();
        let t = &self.totals;
        let m = ActorMetrics {
            role: "actor",
            id: self.id,
            incarnation: format!("{:016x}", self.life.incarnation),
            env_steps: t.steps,
            chunks: t.chunks,
            episodes: t.episodes,
            captures: t.captures,
            policy_fetches: t.policy_fetches,
            leases_expired: t.leases_expired,
            policies_refused: t.policies_refused,
            sps: t.steps as f64 / self.started.elapsed().as_secs_f64(),
            episodic_return: mean_or_nan(t.returns[self.reported_returns..].iter().copied()),
            policy_version: self.policy.version,
        };
        self.reported_returns = t.returns.len();
        self.links.metrics.put(&m).await?;
        self.links.ledgers.put(&self.life.ledger(self.a.keys.run(), self.id, false)).await?;
        Ok(())
    }

    /// Ends the streams with a last ledger (the learner books what it has not received of them
    /// as lost), writes the report, and leaves the run.
    async fn leave(self, stop_reason: Option<String>) -> Result<(), ActorError> {
        let id = self.id;
        if let Some(reason) = &stop_reason {
            tracing::info!("actor {id} stops: {reason}");
        }
        self.links.ledgers.put(&self.life.ledger(self.a.keys.run(), id, true)).await?;
        if let Some(path) = &self.a.report {
            mag_protocol::run_dir::write_json(path, &self.report())?;
        }
        let session = self.links.session;
        if stop_reason.is_some() {
            // Told to stop: leave after the learner (which leaves once our last ledger and chunks
            // are in), so that a supervisor that ends a run when its first process exits, such as
            // docker-compose with `--exit-code-from learner`, ends it with the learner's exit code.
            let learners = self.a.keys.members_of(Role::Learner);
            if !transport::until_gone(&session, &learners, transport::LEAVE_AFTER_LEARNER).await {
                tracing::warn!(
                    "actor {id}: the learner is still there {:?} after the stop; leaving",
                    transport::LEAVE_AFTER_LEARNER
                );
            }
        } else {
            // Let the last chunks leave the transmission queue before the session closes.
            tokio::time::sleep(Duration::from_millis(300)).await;
        }
        transport::leave(session, &format!("actor {id}")).await;
        Ok(())
    }

    /// What this actor published, by its own count.
    fn report(&self) -> ActorReport {
        let streams = self.life.tallies();
        ActorReport {
            id: self.id,
            incarnation: format!("{:016x}", self.life.incarnation),
            published_steps: streams.iter().map(|t| t.steps).sum(),
            published_chunks: streams.iter().map(|t| t.chunks).sum(),
            published_episodes: streams.iter().map(|t| t.episodes).sum(),
            captures: self.totals.captures,
            policy_fetches: self.totals.policy_fetches,
            leases_expired: self.totals.leases_expired,
            policies_refused: self.totals.policies_refused,
            streams,
        }
    }
}

/// Says hello for one incarnation on this actor's own key and checks the learner's answer;
/// `false` if shut down meanwhile.
async fn greet(
    links: &Links,
    a: &ActorSettings,
    id: u32,
    incarnation: u64,
    shutdown: &mut watch::Receiver<bool>,
) -> Result<bool, ActorError> {
    let hello = Hello {
        protocol_version: PROTOCOL_VERSION,
        run: a.keys.run().to_owned(),
        role: Role::Actor,
        id,
        incarnation,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        config_hash: a.config_hash,
    };
    match handshake::greet(&links.session, &a.keys.hello(Role::Actor, id), &hello, shutdown).await? {
        None => Ok(false),
        Some(theirs) => {
            theirs?;
            Ok(true)
        }
    }
}

/// What a control message means for this actor incarnation.
enum Told {
    Stop(String),
    Expired,
    Nothing,
}

impl Told {
    fn of(m: Result<Control, mag_protocol::codec::CodecError>, id: u32, incarnation: u64) -> Self {
        match m {
            Ok(Control::Stop { reason }) => Told::Stop(reason),
            Ok(Control::LeaseExpired { actor, incarnation: i }) if actor == id && i == incarnation => {
                Told::Expired
            }
            _ => Told::Nothing,
        }
    }
}

fn empty_chunk(run: &str, actor: u32, incarnation: u64, env: u32) -> TrajectoryChunk {
    TrajectoryChunk {
        run: run.to_owned(),
        actor,
        incarnation,
        env,
        seq: 0,
        first_step: 0,
        first_episode: 0,
        policy_version: 0,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        obs: Floats::default(),
        actions: Floats::default(),
        log_probs: Floats::default(),
        rewards: Floats::default(),
        flags: Vec::new(),
        final_obs: Floats::default(),
        next_obs: Floats::default(),
        memory: Floats::default(),
    }
}

/// Asks the learner for the current policy until it answers (or shutdown).
async fn fetch_policy(
    session: &transport::Session,
    key: &str,
    run: &str,
    shutdown: &mut watch::Receiver<bool>,
) -> Result<Option<PolicySnapshot>, ActorError> {
    loop {
        match handshake::ask::<PolicyUpdate, PolicyUpdate>(session, key, None, shutdown).await? {
            None => return Ok(None),
            Some(Ok(u)) if u.run == run => {
                let s = u.snapshot;
                s.validate()?;
                ShapeMismatch::check(&s, AUV_OBS_DIM, AUV_ACT_DIM)?;
                return Ok(Some(s));
            }
            Some(Ok(u)) => tracing::warn!("policy of another run '{}' on our key; ignored", u.run),
            Some(Err(e)) => tracing::warn!("undecodable policy reply: {e}"),
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Whether to act with a policy update: `Ok(true)` if it is newer than the version `held`,
/// `Ok(false)` if not (versions only grow within a run, as a resumed learner goes on above what
/// its predecessor broadcast: an older one is a reordered or replayed message), and why it is
/// refused if it is of another run, does not validate, or does not take this actor's
/// observations and give its actions (its forward pass would read them wrongly).
fn adoptable(u: &PolicyUpdate, run: &str, held: u64) -> Result<bool, String> {
    if u.run != run {
        return Err(format!("it is of run '{}'", u.run));
    }
    u.snapshot.validate().map_err(|e| e.to_string())?;
    ShapeMismatch::check(&u.snapshot, AUV_OBS_DIM, AUV_ACT_DIM).map_err(|e| e.to_string())?;
    Ok(u.snapshot.version > held)
}
