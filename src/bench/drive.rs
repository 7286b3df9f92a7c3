//! `mag bench drive`: the latency of `mag drive` on loopback, from a vehicle's observation put
//! to its command received, one observation in flight at a time (a control loop's pattern),
//! with a 2 x 128 policy of the AUV's shape.

use std::time::{Duration, Instant};

use mag_protocol::keys::RunKeys;
use mag_protocol::spaces::AUV_OBS_DIM;
use mag_protocol::stats::percentile;
use mag_protocol::transport::{self, BytesPublisher, BytesSubscriber, TransportConfig};
use mag_protocol::vehicle;
use tokio::sync::watch;

use crate::runtime::drive::{Controller, serve};

pub fn run(samples: usize) -> anyhow::Result<()> {
    anyhow::ensure!(samples >= 100, "--samples must be at least 100");
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(loopback(samples))
}

async fn loopback(samples: usize) -> anyhow::Result<()> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let driver =
        transport::open(&TransportConfig { listen: vec![endpoint.clone()], ..Default::default() }).await?;
    let car = transport::open(&TransportConfig { connect: vec![endpoint], ..Default::default() }).await?;
    let keys = RunKeys::new("bench-drive")?;
    let (stop_tx, stop) = watch::channel(false);
    let serving = {
        let keys = keys.clone();
        tokio::spawn(async move {
            let mut c = Controller::new(super::protocol::policy_2x128(1), 16);
            serve(&driver, &keys, 0, &mut c, stop).await?;
            transport::close(driver, transport::CLOSE_TIMEOUT).await?;
            anyhow::Ok(c.stats)
        })
    };
    let commands = BytesSubscriber::declare(&car, keys.vehicle("v0", "command"), 16, 64).await?;
    let observations = BytesPublisher::declare(&car, keys.vehicle("v0", "observation")).await?;
    anyhow::ensure!(
        observations.wait_for_subscribers(Duration::from_secs(10)).await?,
        "mag drive is never seen"
    );
    let obs: Vec<f32> = (0..AUV_OBS_DIM).map(|i| (i as f32 * 0.37).sin()).collect();
    let warmup = 200;
    let mut micros = Vec::with_capacity(samples);
    for seq in 1..=(warmup + samples) as u64 {
        let t0 = Instant::now();
        observations.put(vehicle::encode(seq, &obs)).await?;
        let (_, bytes) = tokio::time::timeout(Duration::from_secs(5), commands.recv()).await??;
        let mut action = Vec::new();
        anyhow::ensure!(
            vehicle::decode(&bytes, 2, &mut action)? == seq,
            "a command answers another observation"
        );
        if seq > warmup as u64 {
            micros.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    let _ = stop_tx.send(true);
    let stats = serving.await??;
    transport::close(car, transport::CLOSE_TIMEOUT).await?;
    let (p50, p99) = (percentile(&mut micros, 0.5), percentile(&mut micros, 0.99));
    let max = micros.iter().cloned().fold(0.0, f64::max);
    let mut t = crate::table::new(&["mag drive on loopback", "value"]);
    t.add_row(vec!["observations answered".to_string(), stats.commands.to_string()]);
    t.add_row(vec!["latency p50 (us)".to_string(), format!("{p50:.0}")]);
    t.add_row(vec!["latency p99 (us)".to_string(), format!("{p99:.0}")]);
    t.add_row(vec!["latency max (us)".to_string(), format!("{max:.0}")]);
    println!("{t}");
    Ok(())
}
