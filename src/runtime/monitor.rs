//! `mag monitor`: subscribes to every process's metrics of a run and shows a live table. Any
//! Zenoh subscriber in any language can read the same JSON on `mag/<run>/metrics/**`.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use clap::Args;
use mag_protocol::transport::{self, JsonSubscriber};

use super::net::{self, NetArgs};

#[derive(Args, Debug)]
pub struct MonitorArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Seconds between tables.
    #[arg(long, default_value_t = 2.0)]
    pub every: f64,
    /// Stop after this many seconds (0: until Ctrl-C).
    #[arg(long, default_value_t = 0.0)]
    pub duration: f64,
}

fn num(v: &serde_json::Value, k: &str) -> String {
    match v.get(k) {
        Some(serde_json::Value::Number(n)) => {
            let f = n.as_f64().unwrap_or(0.0);
            if f.fract() == 0.0 { format!("{f:.0}") } else { format!("{f:.3}") }
        }
        Some(serde_json::Value::Bool(b)) => b.to_string(),
        _ => "-".into(),
    }
}

pub async fn run(a: MonitorArgs) -> anyhow::Result<()> {
    let keys = a.net.keys()?;
    let mut shutdown = net::shutdown_signal();
    let session = transport::open(&a.net.transport()?).await?;
    let sub = JsonSubscriber::declare(&session, keys.all_metrics(), 256).await?;
    let mut latest: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    let started = Instant::now();
    let mut last = Instant::now();
    loop {
        tokio::select! {
            r = sub.recv() => {
                let (key, doc) = r?;
                match doc {
                    Ok(v) => { latest.insert(key, v); }
                    Err(e) => tracing::warn!("metrics on {key} are not JSON: {e}"),
                }
            }
            _ = tokio::time::sleep(Duration::from_millis(200)) => {}
            _ = shutdown.changed() => break,
        }
        if last.elapsed().as_secs_f64() >= a.every {
            last = Instant::now();
            println!("run {} at {:.0} s", keys.run(), started.elapsed().as_secs_f64());
            let mut table = crate::table::new(&[
                "process",
                "env_steps",
                "sps",
                "episodes",
                "episodic_return",
                "capture_rate",
                "policy_version",
                "disc acc",
                "members",
            ]);
            let mut books = Vec::new();
            for (key, v) in &latest {
                let name = key.rsplit("/metrics/").next().unwrap_or(key);
                let acc = match (
                    v.get("disc_acc_expert").and_then(|x| x.as_f64()),
                    v.get("disc_acc_policy").and_then(|x| x.as_f64()),
                ) {
                    (Some(e), Some(p)) => format!("{:.2}", (e + p) / 2.0),
                    _ => "-".into(),
                };
                table.add_row(vec![
                    name.to_owned(),
                    num(v, "env_steps"),
                    num(v, "sps"),
                    num(v, "episodes"),
                    num(v, "episodic_return"),
                    num(v, "capture_rate"),
                    num(v, "policy_version"),
                    acc,
                    num(v, "members"),
                ]);
                if let Some(acct) = v.get("accounting") {
                    books.push(format!(
                        "  {name} drops: stale {} | invalid {} | lost {} | undecodable {} | balanced {}",
                        acct["stale"]["steps"],
                        acct["invalid"],
                        acct["lost"]["steps"],
                        acct["undecodable"],
                        num(v, "balanced")
                    ));
                }
            }
            println!("{table}");
            for line in books {
                println!("{line}");
            }
        }
        if a.duration > 0.0 && started.elapsed().as_secs_f64() > a.duration {
            break;
        }
    }
    transport::close(session, transport::CLOSE_TIMEOUT).await?;
    Ok(())
}
