//! `mag learner`: assembles the actors' chunks into PPO buffers (or SAC's replay), has them
//! scored by the discriminator when the algorithm uses GAIL, updates, broadcasts the policy,
//! checkpoints, and resumes from its run folder when restarted.
//!
//! Threads: the async side receives, validates and books chunks (see [`super::accounting`]),
//! grants credits, serves the current policy and watches membership; a blocking thread owns
//! the burn learner. Between them a bounded channel: while an update runs, chunks wait there,
//! then in the subscriber's FIFO, then the actors' credit windows close, so memory stays bounded
//! however long the learner stalls.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use mag_actor::eval::Spread;
use mag_actor::scene::Scene;
use mag_learner::segment::Segment;
use mag_protocol::checkpoint::CheckpointDir;
use mag_protocol::codec::DEFAULT_LIMIT;
use mag_protocol::floats::Floats;
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{
    Control, Credit, PolicyUpdate, ScoreReply, ScoreRequest, TERMINATED, TrajectoryChunk,
};
use mag_protocol::snapshot::PolicySnapshot;
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_protocol::transport::{self, JsonPublisher, Members, Publisher, Server, Subscriber};
use serde::{Deserialize, Serialize};
use serde_json::json;
use tokio::sync::{mpsc, watch};

use super::accounting::{Accounting, Counts, Verdict};
use super::net::{self, NetArgs};
use crate::algorithm::Learner;
use crate::run_config::RunConfig;

#[derive(Args, Debug)]
pub struct LearnerArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Run config.
    #[arg(long)]
    pub config: PathBuf,
    /// Run folder: checkpoints, metrics, policy, summaries.
    #[arg(long)]
    pub out: PathBuf,
    /// Samples from a policy more than this many versions old are dropped as stale.
    #[arg(long, default_value_t = 4)]
    pub max_policy_lag: u64,
    /// Chunks per actor stream granted beyond the last one consumed.
    #[arg(long, default_value_t = 8)]
    pub credit_window: u64,
    /// Consume and book chunks without updating (measures sampling throughput alone).
    #[arg(long)]
    pub sample_only: bool,
    /// Seconds to wait for the discriminator before warning again.
    #[arg(long, default_value_t = 10)]
    pub discriminator_timeout: u64,
}

/// What the learner keeps across restarts besides the burn learner's own state.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Books {
    returns: Vec<f64>,
    captures: Vec<bool>,
    wall_time_s: f64,
}

/// Per actor stream: the running episode's return.
type Running = HashMap<(u32, u64, u32), f64>;

pub async fn run(a: LearnerArgs) -> anyhow::Result<()> {
    let cfg = RunConfig::load(&a.config)?;
    let scene = Scene::load(&cfg.scene)?;
    scene.auv().context("the distributed runtime trains in AUV scenes")?;
    let keys = a.net.keys()?;
    let incarnation = net::incarnation();
    let mut shutdown = net::shutdown_signal();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let session = transport::open(&a.net.transport()?).await?;
    let _token = transport::declare_token(&session, keys.member(Role::Learner, 0, incarnation)).await?;

    // The learner itself, resumed when its folder holds a checkpoint.
    let ckdir = CheckpointDir::new(a.out.join("checkpoints"), Learner::kind(&cfg), 2);
    let expert = if cfg.ppo.bc_strength > 0.0 && cfg.algorithm.on_policy() {
        Some(crate::learn::expert_set(&cfg, &scene, scene.auv()?, &a.out)?)
    } else {
        None
    };
    let (od, ad) = (AUV_OBS_DIM, AUV_ACT_DIM);
    let (learner, books) = match ckdir.load_latest()? {
        Some(l) => {
            for s in &l.skipped {
                tracing::warn!("skipped a damaged checkpoint: {s}");
            }
            tracing::info!("learner resumes from {}", l.path.display());
            let ck = l.checkpoint;
            let learner = Learner::resume(&cfg, od, ad, &ck, expert.as_ref())?;
            let books: Books =
                serde_json::from_slice(ck.section("books")?).context("checkpoint section 'books'")?;
            (learner, books)
        }
        None => {
            let learner = Learner::new(&cfg, od, ad, expert.as_ref())?;
            (learner, Books::default())
        }
    };
    let first = PolicyUpdate { run: keys.run().to_owned(), snapshot: learner.snapshot()? };
    tracing::info!("learner at policy version {}, {} env steps", first.snapshot.version, learner.env_steps());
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
    // Membership: joins and leaves, logged and counted.
    let members = Members::watch(&session, keys.members(), 256).await?;
    let live = Arc::new(Mutex::new(HashMap::<String, bool>::new()));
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
    let (done_tx, mut done_rx) = watch::channel(false);
    let trainer = {
        let cfg = cfg.clone();
        let session = session.clone();
        let keys = keys.clone();
        let out = a.out.clone();
        let handle = tokio::runtime::Handle::current();
        let stop = shutdown.clone();
        let disc_timeout = Duration::from_secs(a.discriminator_timeout.max(1));
        let sample_only = a.sample_only;
        let live = live.clone();
        tokio::task::spawn_blocking(move || {
            let result = train_loop(TrainCtx {
                cfg,
                learner,
                books,
                ckdir,
                chunks: chunk_rx,
                policy_tx,
                session,
                keys,
                out,
                handle,
                stop,
                disc_timeout,
                live,
                sample_only,
            });
            let _ = done_tx.send(true);
            result
        })
    };

    // Ingest: decode, validate, book, grant credit, forward.
    let traj =
        Subscriber::<TrajectoryChunk>::declare(&session, keys.trajectories(), 256, DEFAULT_LIMIT).await?;
    let control = Publisher::<Control>::declare(&session, keys.control()).await?;
    let metrics = JsonPublisher::declare(&session, keys.metrics(Role::Learner, 0)).await?;
    let mut credit_pubs: HashMap<u32, Publisher<Credit>> = HashMap::new();
    let mut books = Accounting::default();
    let mut stopped = false;
    let mut stop_sent_at: Option<Instant> = None;
    let mut last_metrics = Instant::now();
    let mut last_chunk = Instant::now();
    let mut trainer = Some(trainer);
    loop {
        let msg = tokio::select! {
            r = traj.recv() => Some(r?),
            _ = done_rx.changed() => None,
            _ = shutdown.changed() => None,
            _ = tokio::time::sleep(Duration::from_millis(500)) => None,
        };
        if (*done_rx.borrow() || *shutdown.borrow() || stopped) && stop_sent_at.is_none() {
            // The trainer is done (or, on Ctrl-C / SIGTERM, saves and exits): stop taking work,
            // tell the actors, and book what they still send.
            stopped = true;
            if !*shutdown.borrow() {
                control.put(&Control::Stop { reason: "the learner reached its step count".into() }).await?;
            }
            stop_sent_at = Some(Instant::now());
        }
        if let Some(r) = msg {
            last_chunk = Instant::now();
            match r.message {
                Err(e) => books.undecodable(e.reason()),
                Ok(c) => {
                    let problem = if c.run != keys.run() {
                        Some("run".to_owned())
                    } else {
                        c.validate(od as u32, ad as u32).err().map(|e| e.reason().to_owned())
                    };
                    let current = policy_rx.borrow().snapshot.version;
                    let stale = c.policy_version + a.max_policy_lag < current;
                    let verdict = books.admit(&c, problem.as_deref(), stale, stopped);
                    if matches!(verdict, Verdict::Consume | Verdict::Stale) {
                        grant(&session, &keys, &mut credit_pubs, &c, a.credit_window).await?;
                    }
                    if verdict == Verdict::Consume && chunk_tx.send(c).await.is_err() {
                        // The trainer has ended; what is left is booked after the stop.
                        stopped = true;
                    }
                }
            }
        }
        if last_metrics.elapsed() > Duration::from_secs(1) {
            last_metrics = Instant::now();
            let members = live.lock().expect("members lock").values().filter(|v| **v).count();
            let p = &policy_rx.borrow().snapshot;
            metrics
                .put(&json!({
                    "role": "learner", "policy_version": p.version, "members": members,
                    "accounting": &books, "balanced": books.balanced(),
                }))
                .await?;
        }
        if let Some(t) = stop_sent_at {
            // Drain what the actors still send after the stop, until they have left and nothing
            // has arrived for a while (their last chunks may trail their leaving).
            let actors_left = !live
                .lock()
                .expect("members lock")
                .iter()
                .any(|(k, alive)| *alive && k.contains("/member/actor/"));
            let quiet = last_chunk.elapsed() > Duration::from_millis(700);
            if (actors_left && quiet && t.elapsed() > Duration::from_millis(500))
                || t.elapsed() > Duration::from_secs(10)
            {
                break;
            }
        }
    }
    drop(chunk_tx);
    if let Some(t) = trainer.take() {
        let unused = t.await.context("trainer thread")??;
        books.unused(unused);
    }
    let path = a.out.join("accounting.json");
    let report = json!({ "accounting": &books, "balanced": books.balanced() });
    std::fs::write(&path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", path.display()))?;
    tracing::info!(
        "accounting balanced: {} ({} steps published, {} consumed)",
        books.balanced(),
        books.published.steps,
        books.consumed.steps
    );
    transport::close(session, net::CLOSE_TIMEOUT).await?;
    Ok(())
}

async fn grant(
    session: &transport::Session,
    keys: &RunKeys,
    pubs: &mut HashMap<u32, Publisher<Credit>>,
    c: &TrajectoryChunk,
    window: u64,
) -> anyhow::Result<()> {
    if let std::collections::hash_map::Entry::Vacant(e) = pubs.entry(c.actor) {
        e.insert(Publisher::declare(session, keys.credit(c.actor)).await?);
    }
    let credit = Credit {
        run: keys.run().to_owned(),
        actor: c.actor,
        incarnation: c.incarnation,
        env: c.env,
        until_seq: c.seq + 1 + window,
    };
    pubs[&c.actor].put(&credit).await?;
    Ok(())
}

struct TrainCtx {
    cfg: RunConfig,
    learner: Learner,
    books: Books,
    ckdir: CheckpointDir,
    chunks: mpsc::Receiver<TrajectoryChunk>,
    policy_tx: watch::Sender<PolicyUpdate>,
    session: transport::Session,
    keys: RunKeys,
    out: PathBuf,
    handle: tokio::runtime::Handle,
    stop: watch::Receiver<bool>,
    disc_timeout: Duration,
    live: Arc<Mutex<HashMap<String, bool>>>,
    sample_only: bool,
}

/// Asks the discriminator to score a buffer, waiting (with a warning) while it is missing.
fn score(ctx: &TrainCtx, obs: Vec<f32>, actions: Vec<f32>, id: u64) -> anyhow::Result<Option<Vec<f32>>> {
    let n = obs.len() / AUV_OBS_DIM;
    let req = ScoreRequest {
        run: ctx.keys.run().to_owned(),
        request_id: id,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        obs: Floats(obs),
        actions: Floats(actions),
    };
    loop {
        if *ctx.stop.borrow() {
            return Ok(None);
        }
        let reply = ctx.handle.block_on(transport::query::<ScoreRequest, ScoreReply>(
            &ctx.session,
            &ctx.keys.score(),
            Some(&req),
            ctx.disc_timeout,
            DEFAULT_LIMIT,
        ))?;
        match reply {
            Some(Ok(r)) if r.request_id == id && r.rewards.len() == n => return Ok(Some(r.rewards.0)),
            Some(Ok(r)) => tracing::warn!(
                "discriminator reply {} of {} rewards does not fit; asking again",
                r.request_id,
                r.rewards.len()
            ),
            Some(Err(e)) => tracing::warn!("undecodable discriminator reply: {e}"),
            None => tracing::warn!(
                "no discriminator answered on {} within {:?}; waiting for it (training pauses)",
                ctx.keys.score(),
                ctx.disc_timeout
            ),
        }
    }
}

fn publish(
    ctx: &TrainCtx,
    publisher: &Publisher<PolicyUpdate>,
    snapshot: PolicySnapshot,
) -> anyhow::Result<()> {
    let update = PolicyUpdate { run: ctx.keys.run().to_owned(), snapshot };
    ctx.handle.block_on(publisher.put(&update))?;
    ctx.policy_tx.send_replace(update);
    Ok(())
}

fn save(ctx: &TrainCtx, books: &Books) -> anyhow::Result<()> {
    let mut ck = ctx.learner.checkpoint()?;
    ck.sections.push(("books".into(), serde_json::to_vec(books)?));
    ctx.ckdir.save(&ck)?;
    Ok(())
}

/// Trains until the step count or a stop; returns what it received but did not train on.
fn train_loop(mut ctx: TrainCtx) -> anyhow::Result<Counts> {
    let publisher =
        ctx.handle.block_on(Publisher::<PolicyUpdate>::declare(&ctx.session, ctx.keys.policy()))?;
    let metrics =
        ctx.handle.block_on(JsonPublisher::declare(&ctx.session, ctx.keys.metrics(Role::Learner, 1)))?;
    let started = Instant::now();
    let wall_before = ctx.books.wall_time_s;
    let mut books = std::mem::take(&mut ctx.books);
    let mut running: Running = HashMap::new();
    let mut segments: Vec<Segment> = Vec::new();
    let mut pending = Counts::default();
    let mut collected = 0usize;
    let mut csv = CsvLog::open(&ctx.out.join("metrics.csv"), ctx.learner.env_steps() > 0)?;
    let steps_target = ctx.cfg.steps;
    let steps_at_start = ctx.learner.env_steps();
    let mut request = 0u64;
    let mut last_publish = Instant::now();
    let mut sampled = 0u64;
    while ctx.learner.env_steps() < steps_target && sampled < steps_target {
        let Some(c) = ctx.chunks.blocking_recv() else { break };
        if *ctx.stop.borrow() {
            break;
        }
        if ctx.sample_only {
            sampled += c.steps() as u64;
            if last_publish.elapsed() > Duration::from_secs(1) || sampled >= steps_target {
                last_publish = Instant::now();
                let rate = sampled as f64 / started.elapsed().as_secs_f64();
                let doc = json!({ "role": "learner", "env_steps": sampled, "steps_target": steps_target, "steps_per_s": rate, "sample_only": true });
                ctx.handle.block_on(metrics.put(&doc))?;
            }
            continue;
        }
        // Episode returns of what is trained on.
        let key = (c.actor, c.incarnation, c.env);
        let r = running.entry(key).or_insert(0.0);
        for (t, f) in c.flags.iter().enumerate() {
            *r += f64::from(c.rewards[t]);
            if *f != 0 {
                books.returns.push(*r);
                books.captures.push(*f & TERMINATED != 0 && c.rewards[t] > 0.0);
                *r = 0.0;
            }
        }
        let mut metrics_row: Option<Vec<(String, f64)>> = None;
        match &mut ctx.learner {
            Learner::Ppo(ppo) => {
                collected += c.steps();
                pending.add(Counts::of(&c));
                segments.push(Segment::from_chunk(&c));
                if collected < ppo.config().buffer_size as usize {
                    continue;
                }
                let mut segs = std::mem::take(&mut segments);
                collected = 0;
                let mut row = Vec::new();
                if ctx.cfg.algorithm.uses_gail() {
                    let obs: Vec<f32> = segs.iter().flat_map(|s| s.obs.iter().copied()).collect();
                    let actions: Vec<f32> = segs.iter().flat_map(|s| s.actions.iter().copied()).collect();
                    request += 1;
                    let Some(rewards) = score(&ctx, obs, actions, request)? else { break };
                    let mut at = 0;
                    for s in &mut segs {
                        let n = s.steps();
                        s.add_signal(&rewards[at..at + n]);
                        at += n;
                    }
                    row.push((
                        "gail_reward_mean".to_string(),
                        rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / rewards.len() as f64,
                    ));
                }
                let Learner::Ppo(ppo) = &mut ctx.learner else { unreachable!() };
                let st = ppo.update(&segs)?;
                pending = Counts::default();
                row.extend(st.metrics());
                metrics_row = Some(row);
            }
            Learner::Sac(sac) => {
                let (od, n) = (AUV_OBS_DIM, c.steps());
                let mut done_at = 0;
                for t in 0..n {
                    let obs = &c.obs[t * od..(t + 1) * od];
                    let next: &[f32] = if c.flags[t] != 0 {
                        done_at += 1;
                        &c.final_obs[(done_at - 1) * od..done_at * od]
                    } else if t + 1 < n {
                        &c.obs[(t + 1) * od..(t + 2) * od]
                    } else {
                        &c.next_obs
                    };
                    let act = &c.actions[t * AUV_ACT_DIM..(t + 1) * AUV_ACT_DIM];
                    sac.observe(obs, act, c.rewards[t], c.flags[t] & TERMINATED != 0, next)?;
                    for _ in 0..sac.updates_due() {
                        sac.update()?;
                    }
                }
                if last_publish.elapsed() > Duration::from_millis(500) {
                    metrics_row = Some(vec![("sac_updates".to_string(), sac.counters().updates as f64)]);
                }
            }
        }
        let Some(row) = metrics_row else { continue };
        last_publish = Instant::now();
        let snapshot = ctx.learner.snapshot()?;
        let version = snapshot.version;
        publish(&ctx, &publisher, snapshot)?;
        books.wall_time_s = wall_before + started.elapsed().as_secs_f64();
        let env_steps = ctx.learner.env_steps();
        let recent = books.returns.len().saturating_sub(20);
        let (ret, cap) = (&books.returns[recent..], &books.captures[recent..]);
        let mean = |v: &mut dyn ExactSizeIterator<Item = f64>| {
            let n = v.len();
            if n == 0 { f64::NAN } else { v.sum::<f64>() / n as f64 }
        };
        let return_mean = mean(&mut ret.iter().copied());
        let capture_rate = mean(&mut cap.iter().map(|&c| f64::from(u8::from(c))));
        let steps_per_s = (env_steps - steps_at_start) as f64 / started.elapsed().as_secs_f64();
        csv.row(env_steps, version, books.returns.len(), return_mean, capture_rate, &row)?;
        let members = ctx.live.lock().expect("members lock").values().filter(|v| **v).count();
        let mut doc = json!({
            "role": "learner", "env_steps": env_steps, "steps_target": steps_target, "policy_version": version,
            "episodes": books.returns.len(), "return_mean": return_mean, "capture_rate": capture_rate,
            "steps_per_s": steps_per_s, "members": members,
        });
        for (k, v) in &row {
            doc[k] = json!(v);
        }
        ctx.handle.block_on(metrics.put(&doc))?;
        if version % ctx.cfg.checkpoint_every.max(1) == 0 {
            save(&ctx, &books)?;
        }
    }
    books.wall_time_s = wall_before + started.elapsed().as_secs_f64();
    // A run that reached its steps, or was asked to stop, ends with a checkpoint and the policy.
    save(&ctx, &books)?;
    let snapshot = ctx.learner.snapshot()?;
    snapshot.save(&ctx.out.join("policy.magpol"))?;
    let summary = json!({
        "algorithm": ctx.cfg.algorithm,
        "scene": ctx.cfg.scene,
        "seed": ctx.cfg.seed,
        "env_steps": ctx.learner.env_steps(),
        "steps_target": steps_target,
        "finished": ctx.learner.env_steps() >= steps_target || sampled >= steps_target,
        "sampled_steps": sampled,
        "steps_per_s": if ctx.sample_only { sampled as f64 } else { (ctx.learner.env_steps() - steps_at_start) as f64 }
            / started.elapsed().as_secs_f64(),
        "policy_version": snapshot.version,
        "episodes": books.returns.len(),
        "training_reward": Spread::of(books.returns.iter().copied()),
        "training_capture_rate": if books.captures.is_empty() { 0.0 } else {
            books.captures.iter().filter(|c| **c).count() as f64 / books.captures.len() as f64 },
        "wall_time_s": books.wall_time_s,
    });
    std::fs::write(ctx.out.join("learner-summary.json"), serde_json::to_string_pretty(&summary)?)?;
    while let Ok(c) = ctx.chunks.try_recv() {
        pending.add(Counts::of(&c));
    }
    Ok(pending)
}

/// `metrics.csv`: one row per update, the header from the first row's names.
struct CsvLog {
    file: std::fs::File,
    header: bool,
}

impl CsvLog {
    fn open(path: &Path, append: bool) -> anyhow::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(append)
            .write(true)
            .truncate(!append)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        Ok(Self { file, header: append })
    }

    fn row(
        &mut self,
        env_steps: u64,
        version: u64,
        episodes: usize,
        return_mean: f64,
        capture_rate: f64,
        stats: &[(String, f64)],
    ) -> anyhow::Result<()> {
        use std::io::Write;
        if !self.header {
            let names: Vec<&str> = stats.iter().map(|(k, _)| k.as_str()).collect();
            writeln!(
                self.file,
                "env_steps,policy_version,episodes,episode_return_mean,capture_rate,{}",
                names.join(",")
            )?;
            self.header = true;
        }
        let vals: Vec<String> = stats.iter().map(|(_, v)| v.to_string()).collect();
        writeln!(
            self.file,
            "{env_steps},{version},{episodes},{return_mean},{capture_rate},{}",
            vals.join(",")
        )?;
        Ok(())
    }
}
