//! `mag actor`: K environments acting with the protocol's policy snapshot, publishing
//! trajectory chunks.
//!
//! Before its first step it fetches the current policy from the learner's queryable (and keeps
//! asking until it gets one), so it never acts with weights nobody trained. New policies are
//! swapped in between chunks. Each environment's stream of chunks is numbered within this
//! process start (incarnation) and carries its step and episode counts, so the learner can
//! account for every step; a chunk is sent only within the learner's credit window.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use mag_actor::auv_env::{AuvEnv, AuvModel, Mode};
use mag_actor::env::VecEnv;
use mag_actor::scene::Scene;
use mag_protocol::codec::DEFAULT_LIMIT;
use mag_protocol::floats::Floats;
use mag_protocol::keys::Role;
use mag_protocol::message::{Control, Credit, PolicyUpdate, TERMINATED, TRUNCATED, TrajectoryChunk};
use mag_protocol::snapshot::{PolicySnapshot, Scratch};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_protocol::transport::{self, JsonPublisher, Publisher, Subscriber};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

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

/// One environment's chunk stream.
struct Stream {
    seq: u64,
    steps: u64,
    episodes: u64,
    until_seq: u64,
    chunk: TrajectoryChunk,
}

#[derive(Default)]
struct Totals {
    steps: u64,
    chunks: u64,
    episodes: u64,
    captures: u64,
    returns: Vec<f64>,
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
    }
}

/// Asks the learner for the current policy until it answers (or shutdown).
async fn fetch_policy(
    session: &transport::Session,
    key: &str,
    run: &str,
    shutdown: &mut tokio::sync::watch::Receiver<bool>,
) -> anyhow::Result<Option<PolicySnapshot>> {
    let mut warned = Instant::now();
    loop {
        if *shutdown.borrow() {
            return Ok(None);
        }
        match transport::query::<PolicyUpdate, PolicyUpdate>(
            session,
            key,
            None,
            Duration::from_secs(2),
            DEFAULT_LIMIT,
        )
        .await?
        {
            Some(Ok(u)) if u.run == run => {
                let s = u.snapshot;
                s.validate().context("the learner's policy")?;
                anyhow::ensure!(
                    s.obs_dim as usize == AUV_OBS_DIM && s.act_dim as usize == AUV_ACT_DIM,
                    "the learner's policy takes {} observations and gives {} actions; this actor has {AUV_OBS_DIM} and {AUV_ACT_DIM}",
                    s.obs_dim,
                    s.act_dim
                );
                return Ok(Some(s));
            }
            Some(Ok(u)) => tracing::warn!("policy of another run '{}' on our key; ignored", u.run),
            Some(Err(e)) => tracing::warn!("undecodable policy reply: {e}"),
            None => {}
        }
        if warned.elapsed() > Duration::from_secs(10) {
            tracing::warn!("no policy from the learner yet on {key}; still waiting");
            warned = Instant::now();
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

pub async fn run(a: ActorArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.envs >= 1 && a.chunk_steps >= 1 && a.window >= 1,
        "--envs, --chunk-steps and --window must be at least 1"
    );
    let cfg = RunConfig::load(&a.config)?;
    let scene = Scene::load(&cfg.scene)?;
    let sc = scene.auv()?;
    let keys = a.net.keys()?;
    let run = keys.run().to_owned();
    let incarnation = net::incarnation();
    let id = a.id.unwrap_or(incarnation as u32 & 0x7fff_ffff);
    let mut shutdown = net::shutdown_signal();
    let session = transport::open(&a.net.transport()?).await?;
    let _token = transport::declare_token(&session, keys.member(Role::Actor, id, incarnation)).await?;
    let traj = Publisher::<TrajectoryChunk>::declare(&session, keys.trajectory(id)).await?;
    let metrics = JsonPublisher::declare(&session, keys.metrics(Role::Actor, id)).await?;
    let policies = Subscriber::<PolicyUpdate>::declare(&session, keys.policy(), 4, DEFAULT_LIMIT).await?;
    let credits = Subscriber::<Credit>::declare(&session, keys.credit(id), 1024, 4096).await?;
    let control = Subscriber::<Control>::declare(&session, keys.control(), 4, 4096).await?;

    let Some(mut policy) = fetch_policy(&session, &keys.policy_latest(), &run, &mut shutdown).await? else {
        return Ok(());
    };
    tracing::info!(
        "actor {} (incarnation {incarnation:016x}) starts with policy version {}",
        id,
        policy.version
    );
    let k = a.envs as usize;
    let model = AuvModel::new(sc);
    let seed = cfg.seed ^ (u64::from(id) << 40) ^ incarnation;
    let mut venv = VecEnv::new((0..k).map(|_| AuvEnv::new(model.clone(), Mode::Training)).collect(), seed)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut streams: Vec<Stream> = (0..k)
        .map(|i| Stream {
            seq: 0,
            steps: 0,
            episodes: 0,
            until_seq: a.window,
            chunk: empty_chunk(&run, id, incarnation, i as u32),
        })
        .collect();
    let (od, ad) = (AUV_OBS_DIM, AUV_ACT_DIM);
    let mut raw = vec![0.0; k * policy.out_width()];
    let mut actions = vec![0.0; k * ad];
    let mut scratch = Scratch::default();
    let mut obs_before = Vec::with_capacity(k * od);
    let mut log_probs = vec![0.0f32; k];
    let mut totals = Totals::default();
    let mut running = vec![0.0f64; k];
    let started = Instant::now();
    let mut last_metrics = Instant::now();
    let mut stop_reason = None;

    'run: loop {
        // One chunk's worth of steps for every environment.
        for _ in 0..a.chunk_steps {
            obs_before.clear();
            obs_before.extend_from_slice(venv.obs());
            raw.resize(k * policy.out_width(), 0.0);
            policy.head_outputs(&obs_before, &mut raw, &mut scratch);
            let ow = policy.out_width();
            for i in 0..k {
                log_probs[i] = policy.sample_from(
                    &raw[i * ow..(i + 1) * ow],
                    &mut actions[i * ad..(i + 1) * ad],
                    &mut rng,
                );
            }
            venv.step(&actions)?;
            for (i, s) in streams.iter_mut().enumerate() {
                let step = venv.steps()[i];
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
                running[i] += f64::from(step.reward);
                if flags != 0 {
                    c.final_obs.0.extend_from_slice(venv.final_obs(i));
                    totals.returns.push(running[i]);
                    totals.captures += u64::from(step.terminated && step.reward > 0.0);
                    running[i] = 0.0;
                }
            }
        }
        // Publish every stream's chunk within its credit window.
        for i in 0..k {
            loop {
                while let Some(r) = credits.try_recv() {
                    if let Ok(c) = r.message
                        && c.incarnation == incarnation
                        && (c.env as usize) < k
                    {
                        let s = &mut streams[c.env as usize];
                        s.until_seq = s.until_seq.max(c.until_seq);
                    }
                }
                if streams[i].seq < streams[i].until_seq {
                    break;
                }
                tokio::select! {
                    r = credits.recv() => {
                        if let Ok(c) = r?.message
                            && c.incarnation == incarnation
                            && (c.env as usize) < k
                        {
                            let s = &mut streams[c.env as usize];
                            s.until_seq = s.until_seq.max(c.until_seq);
                        }
                    }
                    _ = tokio::time::sleep(Duration::from_secs(3)) => {
                        // The learner may have restarted and lost our stream: one more chunk
                        // lets it see us and send credit again.
                        streams[i].until_seq = streams[i].seq + 1;
                    }
                    // A learner that has stopped grants no more credit: without this an actor
                    // waited 3 s per stream and sent chunks that trailed everyone's leaving.
                    r = control.recv() => {
                        if let Ok(Control::Stop { reason }) = r?.message {
                            stop_reason = Some(reason);
                            break 'run;
                        }
                    }
                    _ = shutdown.changed() => break 'run,
                }
            }
            let s = &mut streams[i];
            let mut c = std::mem::replace(&mut s.chunk, empty_chunk(&run, id, incarnation, i as u32));
            c.seq = s.seq;
            c.first_step = s.steps;
            c.first_episode = s.episodes;
            c.policy_version = policy.version;
            c.next_obs = Floats(venv.obs()[i * od..(i + 1) * od].to_vec());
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
            match r.message {
                // A restarted learner resumes from its checkpoint, maybe behind what we hold: the
                // learner's newest word wins.
                Ok(u)
                    if u.run == run
                        && u.snapshot.validate().is_ok()
                        && u.snapshot.version != policy.version =>
                {
                    policy = u.snapshot;
                }
                Ok(_) => {}
                Err(e) => tracing::warn!("undecodable policy update: {e}"),
            }
        }
        if let Some(r) = control.try_recv()
            && let Ok(Control::Stop { reason }) = r.message
        {
            stop_reason = Some(reason);
            break 'run;
        }
        if *shutdown.borrow() {
            break 'run;
        }
        if last_metrics.elapsed() > Duration::from_secs(1) {
            last_metrics = Instant::now();
            let recent: Vec<f64> = totals.returns.iter().rev().take(20).copied().collect();
            let m = json!({
                "role": "actor", "id": id, "incarnation": format!("{incarnation:016x}"),
                "steps": totals.steps, "chunks": totals.chunks, "episodes": totals.episodes,
                "captures": totals.captures,
                "steps_per_s": totals.steps as f64 / started.elapsed().as_secs_f64(),
                "return_mean": if recent.is_empty() { f64::NAN } else { recent.iter().sum::<f64>() / recent.len() as f64 },
                "policy_version": policy.version,
            });
            metrics.put(&m).await?;
        }
    }
    if let Some(reason) = &stop_reason {
        tracing::info!("actor {} stops: {reason}", id);
    }
    if let Some(path) = &a.report {
        let report = json!({
            "id": id, "incarnation": format!("{incarnation:016x}"),
            "published_steps": totals.steps, "published_chunks": totals.chunks,
            "published_episodes": totals.episodes, "captures": totals.captures,
        });
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    // Let the last chunks leave the transmission queue before the session closes.
    tokio::time::sleep(Duration::from_millis(300)).await;
    transport::close(session, net::CLOSE_TIMEOUT).await?;
    Ok(())
}
