//! `mag monitor`: subscribes to every process's metrics of a run and shows a live table, with
//! the curves of episodic return and capture rate over env steps, and leaves when the run ends
//! (the learner said it is stopping, then its membership token went). Any Zenoh subscriber in
//! any language can read the same JSON on `mag/<run>/metrics/**` (`examples/monitor.py`).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use clap::Args;
use mag_protocol::keys::Role;
use mag_protocol::transport::{self, JsonSubscriber, Members};

use super::net::{self, NetArgs};

#[derive(Args, Debug)]
pub struct MonitorArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Seconds between tables.
    #[arg(long, default_value_t = 2.0)]
    pub every: f64,
    /// Stop after this many seconds (0: until the run ends or Ctrl-C).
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

/// Columns of the curves: points kept (older ones are merged two by two).
const CURVE_WIDTH: usize = 60;

/// A quantity over env steps, drawn as one line of block characters from its min to its max.
#[derive(Default)]
struct Curve {
    /// (env steps, value) of every update seen, NaN (no episode ended) left out.
    points: Vec<(f64, f64)>,
}

impl Curve {
    fn push(&mut self, steps: f64, value: Option<f64>) {
        if let Some(v) = value.filter(|v| v.is_finite()) {
            self.points.push((steps, v));
        }
    }

    /// `name  min ▁▂▄█ max  (first .. last env steps)`, or None before the first point.
    fn line(&self, name: &str) -> Option<String> {
        const BARS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];
        let (first, last) = (self.points.first()?, self.points.last()?);
        // Mean of the points falling in each column, so that a long run still fits one line.
        let n = self.points.len().min(CURVE_WIDTH);
        let cols: Vec<f64> = (0..n)
            .map(|c| {
                let part =
                    &self.points[c * self.points.len() / n..((c + 1) * self.points.len() / n).max(c + 1)];
                part.iter().map(|p| p.1).sum::<f64>() / part.len() as f64
            })
            .collect();
        let (lo, hi) =
            cols.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
        let bar = |v: f64| {
            let k = if hi > lo { ((v - lo) / (hi - lo) * 7.0).round() as usize } else { 3 };
            BARS[k.min(7)]
        };
        let drawn: String = cols.iter().map(|v| bar(*v)).collect();
        Some(format!("  {name:<16} {lo:>9.3} {drawn} {hi:.3}  ({:.0} .. {:.0} env steps)", first.0, last.0))
    }
}

pub async fn run(a: MonitorArgs) -> anyhow::Result<()> {
    let keys = a.net.keys()?;
    let mut shutdown = net::shutdown_signal();
    let session = transport::open(&a.net.transport(mag_protocol::secure::Principal::Monitor)?).await?;
    let sub = JsonSubscriber::declare(&session, keys.all_metrics(), 256).await?;
    let members = Members::watch(&session, keys.members(), 256).await?;
    let mut latest: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    let (mut returns, mut captures) = (Curve::default(), Curve::default());
    let mut ended = None;
    // Failed checkpoint saves, kept on screen: the learner restarts and its metrics go on.
    let mut failures: Vec<String> = Vec::new();
    let started = Instant::now();
    let mut last = Instant::now();
    loop {
        tokio::select! {
            r = sub.recv() => {
                let (key, doc) = r?;
                match doc {
                    Ok(v) => {
                        if let Some(e) = v.get("checkpoint_error").and_then(|e| e.as_str()) {
                            let name = key.rsplit("/metrics/").next().unwrap_or(&key);
                            failures.push(format!("  {name}: checkpoint save failed: {e}"));
                            continue;
                        }
                        if key == keys.metrics(Role::Learner, 1) {
                            let steps = v.get("env_steps").and_then(|x| x.as_f64()).unwrap_or(0.0);
                            returns.push(steps, v.get("episodic_return").and_then(|x| x.as_f64()));
                            captures.push(steps, v.get("capture_rate").and_then(|x| x.as_f64()));
                        }
                        latest.insert(key, v);
                    }
                    Err(e) => tracing::warn!("metrics on {key} are not JSON: {e}"),
                }
            }
            ev = members.next() => {
                let ev = ev?;
                let learner = matches!(keys.parse_member(&ev.key), Some((Role::Learner, ..)));
                let stopping = latest
                    .get(&keys.metrics(Role::Learner, 0))
                    .and_then(|v| v.get("stopping"))
                    .and_then(|v| v.as_bool())
                    .unwrap_or(false);
                if learner && !ev.joined && stopping {
                    let trained = latest.get(&keys.metrics(Role::Learner, 1));
                    ended = Some(format!(
                        "run {} ended: the learner stopped it and left at {} env steps, policy version {}",
                        keys.run(),
                        trained.map_or("-".into(), |v| num(v, "env_steps")),
                        trained.map_or("-".into(), |v| num(v, "policy_version")),
                    ));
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
            for line in [returns.line("episodic_return"), captures.line("capture_rate")].into_iter().flatten()
            {
                println!("{line}");
            }
            for line in &failures {
                println!("{line}");
            }
        }
        if let Some(why) = &ended {
            println!("{why}");
            break;
        }
        if a.duration > 0.0 && started.elapsed().as_secs_f64() > a.duration {
            println!("leaving after {:.0} s (--duration)", a.duration);
            break;
        }
    }
    transport::leave(session, "mag monitor").await;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_curve_spans_its_min_to_max_and_fits_one_line_for_a_long_run() {
        let mut c = Curve::default();
        assert_eq!(c.line("r"), None);
        for i in 0..1000 {
            c.push(f64::from(i) * 100.0, Some(f64::from(i)));
            c.push(f64::from(i) * 100.0 + 50.0, Some(f64::NAN));
        }
        let line = c.line("r").unwrap();
        let bars: String = line.chars().filter(|ch| ('▁'..='█').contains(ch)).collect();
        assert_eq!(bars.chars().count(), CURVE_WIDTH, "{line}");
        assert!(bars.starts_with('▁') && bars.ends_with('█'), "{line}");
        assert!(line.contains("(0 .. 99900 env steps)"), "{line}");
    }
}
