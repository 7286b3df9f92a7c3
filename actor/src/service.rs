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
use mag_protocol::message::{
    Control, Credit, Hello, Ledger, PolicyUpdate, StreamTally, TERMINATED, TRUNCATED, TrajectoryChunk,
};
use mag_protocol::snapshot::{InvalidSnapshot, PolicySnapshot, Scratch};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_protocol::stats::mean_or_nan;
use mag_protocol::transport::{self, JsonPublisher, Publisher, Subscriber, TransportConfig, TransportError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tokio::sync::watch;

use crate::auv_env::{AuvEnv, AuvModel, Mode};
use crate::config::SceneConfig;
use crate::env::{EnvError, VecEnv};
use crate::snapshot_policy::ShapeMismatch;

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

fn ledger(run: &str, actor: u32, incarnation: u64, last: bool, streams: &[Stream]) -> Ledger {
    Ledger {
        run: run.to_owned(),
        actor,
        incarnation,
        last,
        streams: streams.iter().enumerate().map(|(i, s)| s.tally(i)).collect(),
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
    /// Each environment's exploration noise (gSDE), drawn from `rng`.
    exploration: Exploration,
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
            exploration: Exploration::new(),
            streams,
            running: vec![0.0; k],
        })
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

pub async fn run(a: ActorSettings, mut shutdown: watch::Receiver<bool>) -> Result<(), ActorError> {
    if a.envs == 0 || a.chunk_steps == 0 || a.window == 0 {
        return Err(ActorError::Settings);
    }
    let keys = a.keys.clone();
    let run = keys.run().to_owned();
    let id = a.id.unwrap_or(mag_protocol::keys::incarnation() as u32 & 0x7fff_ffff);
    let session = transport::open(&a.transport).await?;
    let traj = Publisher::<TrajectoryChunk>::declare(&session, keys.trajectory(id)).await?;
    let metrics = JsonPublisher::declare(&session, keys.metrics(Role::Actor, id)).await?;
    let policies = Subscriber::<PolicyUpdate>::declare(&session, keys.policy(), 4, DEFAULT_LIMIT).await?;
    let credits = Subscriber::<Credit>::declare(&session, keys.credit(id), 1024, 4096).await?;
    let ledgers = Publisher::<Ledger>::declare(&session, keys.ledger(id)).await?;
    let control = Subscriber::<Control>::declare(&session, keys.control(), 16, 4096).await?;

    let k = a.envs as usize;
    let model = AuvModel::new(&a.scene);
    let mut life = Life::begin(&session, &a, id, &model).await?;
    let hello = Hello {
        protocol_version: PROTOCOL_VERSION,
        run: run.clone(),
        role: Role::Actor,
        id,
        incarnation: life.incarnation,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        config_hash: a.config_hash,
    };
    match handshake::greet(&session, &keys.hello(), &hello, &mut shutdown).await? {
        None => return Ok(()),
        Some(theirs) => drop(theirs?),
    }
    let Some(mut policy) = fetch_policy(&session, &keys.policy_latest(), &run, &mut shutdown).await? else {
        return Ok(());
    };
    tracing::info!(
        "actor {} (incarnation {:016x}) starts with policy version {}",
        id,
        life.incarnation,
        policy.version
    );
    let (od, ad) = (AUV_OBS_DIM, AUV_ACT_DIM);
    let mut raw = vec![0.0; k * policy.out_width()];
    // Each environment's memory of a recurrent policy, zero at its episode starts.
    let mut memory = vec![0.0; k * policy.memory_size()];
    let mut actions = vec![0.0; k * ad];
    let mut scratch = Scratch::default();
    let mut obs_before = Vec::with_capacity(k * od);
    let mut log_probs = vec![0.0f32; k];
    let mut totals = Totals::default();
    let mut reported_returns = 0;
    let started = Instant::now();
    let mut last_metrics = Instant::now();
    let mut stop_reason = None;
    let mut behind = Behind::default();
    let mut expired = false;

    'run: loop {
        // One chunk's worth of steps for every environment.
        for _ in 0..a.chunk_steps {
            obs_before.clear();
            obs_before.extend_from_slice(life.venv.obs());
            raw.resize(k * policy.out_width(), 0.0);
            // A policy with another memory size starts every environment's memory afresh.
            if memory.len() != k * policy.memory_size() {
                memory = vec![0.0; k * policy.memory_size()];
            }
            let ms = policy.memory_size();
            for (i, s) in life.streams.iter_mut().enumerate().filter(|(_, s)| s.chunk.flags.is_empty()) {
                s.chunk.memory = Floats(memory[i * ms..(i + 1) * ms].to_vec());
            }
            policy.head_outputs(&obs_before, &mut memory, &mut raw, &mut scratch);
            let ow = policy.out_width();
            for i in 0..k {
                log_probs[i] = life.exploration.sample(
                    &policy,
                    i,
                    &raw[i * ow..(i + 1) * ow],
                    &mut actions[i * ad..(i + 1) * ad],
                    &mut life.rng,
                );
            }
            life.venv.step(&actions)?;
            for (i, s) in life.streams.iter_mut().enumerate() {
                let step = life.venv.steps()[i];
                let c = &mut s.chunk;
                c.obs.0.extend_from_slice(&obs_before[i * od..(i + 1) * od]);
                c.actions.0.extend_from_slice(&actions[i * ad..(i + 1) * ad]);
                c.log_probs.0.push(log_probs[i]);
                c.rewards.0.push(step.reward);
                let flags = if step.terminated {
                    TERMINATED
                } else if step.truncated {
                    TRUNCATED
                } else {
                    0
                };
                c.flags.push(flags);
                life.running[i] += f64::from(step.reward);
                if flags != 0 {
                    life.exploration.episode_ended(i);
                    memory[i * ms..(i + 1) * ms].fill(0.0);
                    c.final_obs.0.extend_from_slice(life.venv.final_obs(i));
                    totals.returns.push(life.running[i]);
                    totals.captures += u64::from(step.terminated && step.reward > 0.0);
                    life.running[i] = 0.0;
                }
            }
        }
        // Publish every stream's chunk within its credit window.
        'publish: for i in 0..k {
            let mut idle_seconds = 0;
            loop {
                while let Some(r) = credits.try_recv() {
                    if let Ok(c) = r.message
                        && c.incarnation == life.incarnation
                        && (c.env as usize) < k
                    {
                        let s = &mut life.streams[c.env as usize];
                        s.until_seq = s.until_seq.max(c.until_seq);
                        behind.credit(&c);
                    }
                }
                if life.streams[i].seq < life.streams[i].until_seq {
                    break;
                }
                tokio::select! {
                    r = credits.recv() => {
                        if let Ok(c) = r?.message
                            && c.incarnation == life.incarnation
                            && (c.env as usize) < k
                        {
                            let s = &mut life.streams[c.env as usize];
                            s.until_seq = s.until_seq.max(c.until_seq);
                            behind.credit(&c);
                        }
                    }
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {
                        // The ledger doubles as a heartbeat: the learner's lease on a waiting
                        // actor stays renewed.
                        ledgers.put(&ledger(&run, id, life.incarnation, false, &life.streams)).await?;
                        idle_seconds += 1;
                        if idle_seconds >= 3 {
                            // The learner may have restarted and lost our stream: one more chunk
                            // lets it see us and send credit again.
                            life.streams[i].until_seq = life.streams[i].seq + 1;
                        }
                    }
                    // A learner that has stopped grants no more credit: without this an actor
                    // waited 3 s per stream and sent chunks that trailed everyone's leaving.
                    r = control.recv() => match Told::of(r?.message, id, life.incarnation) {
                        Told::Stop(reason) => {
                            stop_reason = Some(reason);
                            break 'run;
                        }
                        Told::Expired => {
                            expired = true;
                            break 'publish;
                        }
                        Told::Nothing => {}
                    },
                    _ = shutdown.changed() => break 'run,
                }
            }
            let s = &mut life.streams[i];
            let mut c = std::mem::replace(&mut s.chunk, empty_chunk(&run, id, life.incarnation, i as u32));
            c.seq = s.seq;
            c.first_step = s.steps;
            c.first_episode = s.episodes;
            c.policy_version = policy.version;
            c.next_obs = Floats(life.venv.obs()[i * od..(i + 1) * od].to_vec());
            let (n, eps) = (c.steps() as u64, c.flags.iter().filter(|f| **f != 0).count() as u64);
            traj.put(&c).await?;
            s.seq += 1;
            s.steps += n;
            s.episodes += eps;
            totals.steps += n;
            totals.episodes += eps;
            totals.chunks += 1;
        }
        // Swap in the newest policy that arrived.
        while let Some(r) = policies.try_recv() {
            let verdict = r.message.map_err(|e| format!("undecodable: {e}")).and_then(|u| {
                let fits = adoptable(&u, &run, policy.version)?;
                Ok(fits.then_some(u.snapshot))
            });
            match verdict {
                Ok(Some(p)) => policy = p,
                Ok(None) => {}
                Err(why) => {
                    totals.policies_refused += 1;
                    // Every refusal is counted; the log says the first and then every power of
                    // two, so that a flood of them cannot flood it.
                    if totals.policies_refused.is_power_of_two() {
                        tracing::warn!(
                            "actor {id}: policy update on {} refused ({} so far): {why}",
                            r.key,
                            totals.policies_refused
                        );
                    }
                }
            }
        }
        if behind.due(policy.version) {
            let key = keys.policy_latest();
            match transport::query::<PolicyUpdate, PolicyUpdate>(
                &session,
                &key,
                None,
                Duration::from_secs(2),
                DEFAULT_LIMIT,
            )
            .await?
            {
                Some(Ok(u)) if adoptable(&u, &run, policy.version) == Ok(true) => {
                    tracing::info!(
                        "actor {id} missed the broadcast of policy {}; fetched version {}",
                        behind.learner_version,
                        u.snapshot.version
                    );
                    policy = u.snapshot;
                    totals.policy_fetches += 1;
                }
                _ => tracing::warn!("actor {id}: fetching the policy the credits announce failed; retrying"),
            }
            behind.since = None;
        }
        while let Some(r) = control.try_recv() {
            match Told::of(r.message, id, life.incarnation) {
                Told::Stop(reason) => {
                    stop_reason = Some(reason);
                    break 'run;
                }
                Told::Expired => expired = true,
                Told::Nothing => {}
            }
        }
        if std::mem::take(&mut expired) {
            // Frozen past the learner's lease (SIGSTOP, a long partition): what this incarnation
            // holds belongs to streams the learner has closed. Its streams end here; a new
            // incarnation starts from fresh episodes with the current policy.
            tracing::warn!(
                "actor {id}: the learner's lease on incarnation {:016x} expired; discarding what it held",
                life.incarnation
            );
            ledgers.put(&ledger(&run, id, life.incarnation, true, &life.streams)).await?;
            let Some(p) = fetch_policy(&session, &keys.policy_latest(), &run, &mut shutdown).await? else {
                break 'run;
            };
            policy = p;
            life = Life::begin(&session, &a, id, &model).await?;
            behind = Behind::default();
            totals.leases_expired += 1;
            tracing::info!(
                "actor {id} goes on as incarnation {:016x} with policy version {}",
                life.incarnation,
                policy.version
            );
            continue 'run;
        }
        if *shutdown.borrow() {
            break 'run;
        }
        if last_metrics.elapsed() > Duration::from_secs(1) {
            last_metrics = Instant::now();
            let m = ActorMetrics {
                role: "actor",
                id,
                incarnation: format!("{:016x}", life.incarnation),
                env_steps: totals.steps,
                chunks: totals.chunks,
                episodes: totals.episodes,
                captures: totals.captures,
                policy_fetches: totals.policy_fetches,
                leases_expired: totals.leases_expired,
                policies_refused: totals.policies_refused,
                sps: totals.steps as f64 / started.elapsed().as_secs_f64(),
                episodic_return: mean_or_nan(totals.returns[reported_returns..].iter().copied()),
                policy_version: policy.version,
            };
            reported_returns = totals.returns.len();
            metrics.put(&m).await?;
            ledgers.put(&ledger(&run, id, life.incarnation, false, &life.streams)).await?;
        }
    }
    if let Some(reason) = &stop_reason {
        tracing::info!("actor {} stops: {reason}", id);
    }
    // The streams end here: the learner books what it has not received of them as lost.
    ledgers.put(&ledger(&run, id, life.incarnation, true, &life.streams)).await?;
    if let Some(path) = &a.report {
        let streams: Vec<StreamTally> = life.streams.iter().enumerate().map(|(i, s)| s.tally(i)).collect();
        let report = ActorReport {
            id,
            incarnation: format!("{:016x}", life.incarnation),
            published_steps: streams.iter().map(|t| t.steps).sum(),
            published_chunks: streams.iter().map(|t| t.chunks).sum(),
            published_episodes: streams.iter().map(|t| t.episodes).sum(),
            captures: totals.captures,
            policy_fetches: totals.policy_fetches,
            leases_expired: totals.leases_expired,
            policies_refused: totals.policies_refused,
            streams,
        };
        mag_protocol::run_dir::write_json(path, &report)?;
    }
    if stop_reason.is_some() {
        // Told to stop: leave after the learner (which leaves once our last ledger and chunks are
        // in), so that a supervisor that ends a run when its first process exits, such as
        // docker-compose with `--exit-code-from learner`, ends it with the learner's exit code.
        if !transport::until_gone(&session, &keys.members_of(Role::Learner), transport::LEAVE_AFTER_LEARNER)
            .await
        {
            tracing::warn!(
                "actor {id}: the learner is still there {:?} after the stop; leaving",
                transport::LEAVE_AFTER_LEARNER
            );
        }
    } else {
        // Let the last chunks leave the transmission queue before the session closes.
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    transport::close(session, transport::CLOSE_TIMEOUT).await?;
    Ok(())
}
