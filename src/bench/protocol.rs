//! `mag bench protocol`: the Zenoh transport on loopback, throughput and policy-update latency.
//! The forward pass and the codec are micro-benchmarks of their own (`protocol/benches/`).

use std::sync::Arc;
use std::time::{Duration, Instant};

use mag_protocol::codec::{self, DEFAULT_LIMIT};
use mag_protocol::floats::Floats;
use mag_protocol::keys::RunKeys;
use mag_protocol::message::{PolicyUpdate, TrajectoryChunk};
use mag_protocol::snapshot::{Activation, Head, PolicySnapshot};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_protocol::transport::{self, Publisher, Subscriber, TransportConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use mag_protocol::stats::{median, percentile};
/// A 2 x 128 tanh policy for the AUV task with random weights.
pub fn policy_2x128(version: u64) -> PolicySnapshot {
    let mut rng = ChaCha8Rng::seed_from_u64(version);
    let mut s = PolicySnapshot {
        version,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        hidden: vec![128, 128],
        activation: Activation::Tanh,
        memory: None,
        head: Head::Gaussian,
        obs_mean: Floats(vec![0.0; AUV_OBS_DIM]),
        obs_std: Floats(vec![1.0; AUV_OBS_DIM]),
        obs_clip: 5.0,
        weights: Floats::default(),
        log_std: Floats(vec![0.0; AUV_ACT_DIM]),
    };
    s.weights = Floats((0..s.parameter_count()).map(|_| rng.random_range(-0.1..0.1)).collect());
    s
}

fn chunk(steps: usize, seq: u64) -> TrajectoryChunk {
    let mut rng = ChaCha8Rng::seed_from_u64(seq);
    let mut floats = |n: usize| Floats((0..n).map(|_| rng.random_range(-1.0..1.0)).collect());
    TrajectoryChunk {
        run: "bench".into(),
        actor: 0,
        incarnation: 1,
        env: 0,
        seq,
        first_step: 0,
        first_episode: 0,
        policy_version: 1,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        obs: floats(steps * AUV_OBS_DIM),
        actions: floats(steps * AUV_ACT_DIM),
        log_probs: floats(steps),
        rewards: floats(steps),
        flags: vec![0; steps],
        final_obs: Floats::default(),
        next_obs: floats(AUV_OBS_DIM),
        memory: Floats::default(),
    }
}

/// Policy updates published from `from`, each taken by a subscriber in every session of `to`:
/// the encoded size, the number of updates, and every latency in milliseconds.
pub async fn policy_latency(
    from: &transport::Session,
    to: &[transport::Session],
    keys: &RunKeys,
) -> anyhow::Result<(usize, usize, Vec<f64>)> {
    let mut subs = Vec::new();
    for s in to {
        subs.push(Subscriber::<PolicyUpdate>::declare(s, keys.policy(), 16, DEFAULT_LIMIT).await?);
    }
    let policy_pub: Publisher<PolicyUpdate> = Publisher::declare(from, keys.policy()).await?;
    tokio::time::sleep(Duration::from_millis(800)).await;
    let sent: Arc<std::sync::Mutex<Vec<Instant>>> = Arc::default();
    let updates = 200usize;
    let mut latencies = Vec::with_capacity(updates * to.len());
    let mut handles = Vec::new();
    for sub in subs {
        let sent = Arc::clone(&sent);
        handles.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            for _ in 0..updates {
                let r = sub.recv().await?;
                let now = Instant::now();
                let v = r.message?.snapshot.version as usize;
                let t = sent.lock().expect("not poisoned")[v];
                lat.push((now - t).as_secs_f64() * 1e3);
            }
            anyhow::Ok(lat)
        }));
    }
    let mut size = 0;
    for v in 0..updates {
        let update = PolicyUpdate { run: keys.run().into(), snapshot: policy_2x128(v as u64) };
        let bytes = codec::encode(&update)?;
        size = bytes.len();
        sent.lock().expect("not poisoned").push(Instant::now());
        policy_pub.put_bytes(bytes).await?;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    for h in handles {
        latencies.extend(h.await??);
    }
    Ok((size, updates, latencies))
}

pub fn run(repeats: usize) -> anyhow::Result<()> {
    anyhow::ensure!(repeats > 0, "--repeats must be at least 1");
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(loopback(repeats))
}

async fn loopback(repeats: usize) -> anyhow::Result<()> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let a = transport::open(&TransportConfig {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..Default::default()
    })
    .await?;
    let connect = || TransportConfig { connect: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() };
    let b = transport::open(&connect()).await?;
    let keys = RunKeys::new("bench")?;

    // Throughput: chunks of 256 transitions from one publisher to one subscriber.
    let steps = 256;
    let chunks = 2000u64;
    let sub: Subscriber<TrajectoryChunk> =
        Subscriber::declare(&b, keys.trajectories(), 256, DEFAULT_LIMIT).await?;
    let publ: Arc<Publisher<TrajectoryChunk>> = Arc::new(Publisher::declare(&a, keys.trajectory(0)).await?);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let encoded: Arc<Vec<Vec<u8>>> =
        Arc::new((0..16).map(|i| codec::encode(&chunk(steps, i)).expect("encodes")).collect());
    let mut rates = Vec::new();
    for _ in 0..repeats {
        let t0 = Instant::now();
        // A blocked put waits on its thread, so the sender runs in its own task.
        let (publ, encoded) = (Arc::clone(&publ), Arc::clone(&encoded));
        let sending = tokio::spawn(async move {
            for i in 0..chunks {
                publ.put_bytes(encoded[(i % 16) as usize].clone()).await?;
            }
            anyhow::Ok(())
        });
        let mut got = 0u64;
        while got < chunks {
            let r = sub.recv().await?;
            r.message?;
            got += 1;
        }
        sending.await??;
        rates.push((chunks * steps as u64) as f64 / t0.elapsed().as_secs_f64());
    }
    let throughput = median(rates);

    // Latency: a policy update to 8 subscribers, each in its own session.
    let mut sessions = Vec::new();
    for _ in 0..8 {
        sessions.push(transport::open(&connect()).await?);
    }
    let (size, updates, mut latencies) = policy_latency(&a, &sessions, &keys).await?;
    println!("bench protocol: Zenoh on loopback, {repeats} repeats");
    let mut t = crate::table::new(&["measure", "value", "unit"]);
    t.add_row(vec![
        format!("one publisher to one subscriber, chunks of {steps} transitions (decoded), median"),
        format!("{throughput:.0}"),
        "transitions/s".into(),
    ]);
    for (name, p) in [("p50", 0.5), ("p99", 0.99), ("max", 1.0)] {
        t.add_row(vec![
            format!("policy update ({size} bytes) to 8 subscribers, {updates} updates, latency {name}"),
            format!("{:.3}", percentile(&mut latencies, p)),
            "ms".into(),
        ]);
    }
    println!("{t}");
    for s in sessions {
        transport::close(s, Duration::from_secs(5)).await?;
    }
    transport::close(b, Duration::from_secs(5)).await?;
    transport::close(a, Duration::from_secs(5)).await?;
    Ok(())
}
