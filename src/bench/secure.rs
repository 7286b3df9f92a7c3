//! `mag bench secure`: what a secure run costs. Policy-update latency to 8 subscribers through a
//! router on loopback, plain (TCP) and secure (QUIC with client certificates, passwords and the
//! access rules), and the wall time of the shipped MAG config's training, plain and secure,
//! measured in the same run (repeats interleaved, medians).

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use mag_protocol::keys::RunKeys;
use mag_protocol::secure::{Principal, RunCerts};
use mag_protocol::transport::{self, Mode, Secure, TransportConfig};

use mag_protocol::stats::median;
use mag_protocol::stats::percentile;

use super::protocol::policy_latency;

pub fn run(steps: u64, repeats: usize, out: &Path) -> anyhow::Result<()> {
    anyhow::ensure!(repeats > 0, "--repeats must be at least 1");
    anyhow::ensure!(steps >= 4096, "--steps must be at least 4096");
    let _ = std::fs::remove_dir_all(out);
    std::fs::create_dir_all(out)?;
    let certs = crate::certs::make(&out.join("certs"), &[], None, false)?;
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    println!("bench secure: loopback, 2 cores; {repeats} repeat(s) of each, interleaved");
    let mut t = crate::table::new(&["measure", "plain", "secure", "secure / plain"]);
    let mut plain = rt.block_on(latency(None))?;
    let mut secure = rt.block_on(latency(Some(&certs)))?;
    for (name, p) in [("p50", 0.5), ("p99", 0.99)] {
        let (a, b) = (percentile(&mut plain, p), percentile(&mut secure, p));
        t.add_row(vec![
            format!("policy update to 8 subscribers through a router, latency {name} (ms)"),
            format!("{a:.3}"),
            format!("{b:.3}"),
            format!("{:.2}", b / a),
        ]);
    }
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/mag-scene1.toml");
    let (mut walls_plain, mut walls_secure) = (Vec::new(), Vec::new());
    for i in 0..repeats {
        walls_plain.push(train(config, steps, None, &out.join(format!("plain-{i}")))?);
        walls_secure.push(train(config, steps, Some(certs.path()), &out.join(format!("secure-{i}")))?);
    }
    let (a, b) = (median(walls_plain.clone()), median(walls_secure.clone()));
    t.add_row(vec![
        format!("MAG scene 1, {steps} steps, mag train: learner wall_time_s (median)"),
        format!("{a:.1} {walls_plain:.1?}"),
        format!("{b:.1} {walls_secure:.1?}"),
        format!("{:.3}", b / a),
    ]);
    println!("{t}");
    Ok(())
}

/// Latencies (ms) of policy updates from a learner to 8 actors, each a client of one router on
/// loopback; secure with `certs`.
async fn latency(certs: Option<&RunCerts>) -> anyhow::Result<Vec<f64>> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let scheme = if certs.is_some() { mag_protocol::secure::PROTOCOL } else { "tcp" };
    let endpoint = format!("{scheme}/127.0.0.1:{port}");
    let as_ = |p: Principal| certs.map(|c| Secure { dir: c.of(p), principal: p });
    let router = transport::open(&TransportConfig {
        mode: Some(Mode::Router),
        listen: vec![endpoint.clone()],
        secure: as_(Principal::Router),
        ..TransportConfig::default()
    })
    .await?;
    let client = |p: Principal| TransportConfig {
        mode: Some(Mode::Client),
        connect: vec![endpoint.clone()],
        secure: as_(p),
        ..TransportConfig::default()
    };
    let learner = transport::open(&client(Principal::Learner)).await?;
    let mut actors = Vec::new();
    for _ in 0..8 {
        actors.push(transport::open(&client(Principal::Actor)).await?);
    }
    let (_, _, latencies) = policy_latency(&learner, &actors, &RunKeys::new("bench")?).await?;
    for s in actors.into_iter().chain([learner, router]) {
        transport::close(s, Duration::from_secs(5)).await?;
    }
    Ok(latencies)
}

/// The learner's wall time of one `mag train` run, secure with the folder `secure`.
fn train(config: &str, steps: u64, secure: Option<&Path>, out: &Path) -> anyhow::Result<f64> {
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.args(["train", "--config", config, "--steps", &steps.to_string(), "--eval-episodes", "0", "--out"])
        .arg(out);
    if let Some(d) = secure {
        cmd.arg("--secure").arg(d);
    }
    let o = cmd.output()?;
    anyhow::ensure!(o.status.success(), "mag train failed: {}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        mag_protocol::run_dir::read_json(&mag_protocol::run_dir::RunDir::new(out).summary())?;
    anyhow::ensure!(s["accounting"]["balanced"] == true, "the books of {} do not balance", out.display());
    s["wall_time_s"].as_f64().ok_or_else(|| anyhow::anyhow!("{}: no wall_time_s", out.display()))
}
