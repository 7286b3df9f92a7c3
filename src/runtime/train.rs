//! `mag train`: the one-command local run. Starts the learner, the discriminator (when the
//! algorithm uses GAIL) and N actor processes of this same binary on an embedded Zenoh (peers
//! on a loopback endpoint, no multicast, no router), supervises them (a crashed actor,
//! discriminator or learner is started again; the learner resumes from its checkpoint), shows
//! progress, and writes the run folder with a final Monte Carlo evaluation in `summary.json`.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use mag_actor::scene::Scene;
use mag_protocol::snapshot::PolicySnapshot;
use mag_protocol::transport::{self, JsonSubscriber, Mode, TransportConfig};
use serde_json::json;

use super::net;
use crate::run_config::{Overrides, RunConfig};

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Run config (TOML); see `configs/runs/`.
    #[arg(long)]
    pub config: PathBuf,
    /// Overrides the config's scene.
    #[arg(long)]
    pub scene: Option<String>,
    /// Overrides the config's env steps.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Overrides the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Actor processes (default: the config's `actors`).
    #[arg(long)]
    pub actors: Option<u32>,
    /// Run folder.
    #[arg(long, default_value = "runs/train")]
    pub out: PathBuf,
    /// Run id (keys live under `mag/<run>/`); default: the run folder's name.
    #[arg(long)]
    pub run: Option<String>,
    /// Actors sample and the learner only books what arrives (no updates): measures sampling.
    #[arg(long)]
    pub sample_only: bool,
    /// Loopback port the learner listens on (0: a free one).
    #[arg(long, default_value_t = 0)]
    pub port: u16,
    /// Monte Carlo evaluation of the final policy: episodes (0 to skip).
    #[arg(long, default_value_t = 10)]
    pub eval_episodes: u32,
    /// Steps per evaluation episode.
    #[arg(long, default_value_t = 2000)]
    pub eval_steps: u32,
}

/// A supervised child process.
struct Proc {
    name: String,
    args: Vec<String>,
    child: Option<Child>,
    restarts: u32,
    log: PathBuf,
}

impl Proc {
    fn new(name: &str, args: Vec<String>, logs: &Path) -> Self {
        Self { name: name.to_owned(), args, child: None, restarts: 0, log: logs.join(format!("{name}.log")) }
    }

    fn start(&mut self) -> anyhow::Result<()> {
        let exe = std::env::current_exe().context("locating the mag binary")?;
        let log = std::fs::OpenOptions::new().create(true).append(true).open(&self.log)?;
        let mut cmd = Command::new(exe);
        cmd.args(&self.args).stdin(Stdio::null()).stdout(log.try_clone()?).stderr(log);
        // SAFETY: prctl(2) between fork and exec touches no memory of the parent. It makes the
        // child get SIGTERM (and write its final checkpoint) if this supervisor dies, so no
        // process of a run outlives it.
        unsafe {
            cmd.pre_exec(|| {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) == -1 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = cmd.spawn().with_context(|| format!("starting {}", self.name))?;
        self.child = Some(child);
        Ok(())
    }

    /// The exit status if the process has ended since the last look.
    fn ended(&mut self) -> Option<std::process::ExitStatus> {
        let status = self.child.as_mut()?.try_wait().ok().flatten()?;
        self.child = None;
        Some(status)
    }

    fn signal(&self, sig: i32) {
        if let Some(c) = &self.child {
            // SAFETY: kill(2) on a child we own; at worst the pid has exited and it fails.
            unsafe {
                libc::kill(c.id() as i32, sig);
            }
        }
    }

    /// SIGTERM, then SIGKILL after `grace`.
    fn stop(&mut self, grace: Duration) {
        self.signal(libc::SIGTERM);
        let t = Instant::now();
        while self.child.is_some() && t.elapsed() < grace {
            if self.ended().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

pub async fn run(a: TrainArgs) -> anyhow::Result<()> {
    // Listening from the start: a signal while the demonstrations are recorded still stops the
    // run cleanly.
    let mut shutdown = net::shutdown_signal();
    let o = Overrides {
        scene: a.scene.clone(),
        steps: a.steps,
        seed: a.seed,
        actors: a.actors,
        ..Overrides::default()
    };
    let cfg = RunConfig::load_with(&a.config, &o)?;
    let scene = Scene::load(&cfg.scene)?;
    let sc = scene.auv().context("mag train runs the AUV scenes (use mag learn for pendulum)")?.clone();
    let out = a.out.clone();
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    std::fs::create_dir_all(out.join("actors"))?;
    let config_path = out.join("config.toml");
    std::fs::write(&config_path, cfg.to_toml())?;
    if cfg.algorithm.uses_gail() {
        crate::learn::expert_set(&cfg, &scene, &sc, &out)?;
    }
    let run_id = a.run.clone().unwrap_or_else(|| {
        out.file_name().map_or("train".into(), |n| {
            n.to_string_lossy()
                .chars()
                .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
                .collect()
        })
    });
    let port = if a.port == 0 { free_port()? } else { a.port };
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let s = |v: &str| v.to_owned();
    let common = |extra: &[String]| -> Vec<String> {
        let mut v = vec![s("--run"), run_id.clone(), s("--config"), config_path.display().to_string()];
        v.extend_from_slice(extra);
        v
    };
    let mut learner_args = common(&[s("--out"), out.display().to_string(), s("--listen"), endpoint.clone()]);
    if a.sample_only {
        learner_args.push(s("--sample-only"));
    }
    let mut learner = Proc::new("learner", [vec![s("learner")], learner_args].concat(), &logs);
    let mut disc = (cfg.algorithm.uses_gail() && !a.sample_only).then(|| {
        Proc::new(
            "discriminator",
            [
                vec![s("discriminator")],
                common(&[s("--out"), out.display().to_string(), s("--connect"), endpoint.clone()]),
            ]
            .concat(),
            &logs,
        )
    });
    let mut actors: Vec<Proc> = (0..cfg.actors)
        .map(|i| {
            let report = out.join("actors").join(format!("actor-{i}.json"));
            Proc::new(
                &format!("actor-{i}"),
                [
                    vec![s("actor"), s("--id"), i.to_string()],
                    common(&[s("--connect"), endpoint.clone(), s("--report"), report.display().to_string()]),
                ]
                .concat(),
                &logs,
            )
        })
        .collect();
    let started = Instant::now();
    learner.start()?;
    // Peers connect once the learner listens.
    let addr = format!("127.0.0.1:{port}");
    let t = Instant::now();
    while std::net::TcpStream::connect(&addr).is_err() {
        if let Some(st) = learner.ended() {
            anyhow::bail!("the learner exited at start ({st}); see {}", learner.log.display());
        }
        anyhow::ensure!(
            t.elapsed() < Duration::from_secs(60),
            "the learner did not listen on {endpoint} within 60 s"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    if let Some(d) = &mut disc {
        d.start()?;
    }
    for p in &mut actors {
        p.start()?;
    }
    eprintln!(
        "mag train: run '{run_id}', {:?} on {}, {} steps, {} actor(s), seed {}; logs in {}",
        cfg.algorithm,
        cfg.scene,
        cfg.steps,
        cfg.actors,
        cfg.seed,
        logs.display()
    );

    let tc =
        TransportConfig { mode: Mode::Peer, connect: vec![endpoint.clone()], ..TransportConfig::default() };
    let session = transport::open(&tc).await?;
    let keys = mag_protocol::keys::RunKeys::new(&run_id).map_err(|e| anyhow::anyhow!("run id: {e}"))?;
    let metrics =
        JsonSubscriber::declare(&session, keys.metrics(mag_protocol::keys::Role::Learner, 1), 64).await?;
    let mut last_line = Instant::now();
    let mut latest = serde_json::Value::Null;
    let mut interrupted = false;
    loop {
        tokio::select! {
            r = metrics.recv() => { if let (_, Ok(v)) = r? { latest = v; } }
            _ = tokio::time::sleep(Duration::from_millis(200)) => {}
            _ = shutdown.changed() => { interrupted = true; }
        }
        if interrupted {
            eprintln!(
                "mag train: interrupted; stopping every process (the learner writes a final checkpoint)"
            );
            break;
        }
        if let Some(st) = learner.ended() {
            let finished = std::fs::read_to_string(out.join("learner-summary.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .is_some_and(|v| v["finished"] == json!(true));
            if st.success() && finished {
                break;
            }
            learner.restarts += 1;
            anyhow::ensure!(
                learner.restarts <= 5,
                "the learner failed {} times; see {}",
                learner.restarts,
                learner.log.display()
            );
            eprintln!("mag train: the learner ended ({st}); restarting it from its checkpoint");
            learner.start()?;
        }
        for p in actors.iter_mut().chain(disc.iter_mut()) {
            if let Some(st) = p.ended() {
                if st.success() {
                    // A clean exit: it was told to stop (the learner finished).
                    continue;
                }
                p.restarts += 1;
                anyhow::ensure!(
                    p.restarts <= 20,
                    "{} failed {} times; see {}",
                    p.name,
                    p.restarts,
                    p.log.display()
                );
                eprintln!("mag train: {} ended ({st}); restarting it", p.name);
                p.start()?;
            }
        }
        if last_line.elapsed() > Duration::from_secs(2) && latest.is_object() {
            last_line = Instant::now();
            let f = |k: &str| latest[k].as_f64().unwrap_or(f64::NAN);
            let target = f("steps_target");
            let done = f("env_steps");
            let width = 24usize;
            let filled = ((done / target).clamp(0.0, 1.0) * width as f64) as usize;
            eprintln!(
                "[{}{}] {:>7.0}/{:.0} steps | {:>5.0} episodes | return {:>7.3} | capture {:>4.2} | {:>6.0} steps/s | policy v{:.0}",
                "#".repeat(filled),
                "-".repeat(width - filled),
                done,
                target,
                f("episodes"),
                f("return_mean"),
                f("capture_rate"),
                f("steps_per_s"),
                f("policy_version")
            );
        }
    }
    // Learner done (or interrupted): the actors got Control::Stop; give them time to leave.
    let grace = Duration::from_secs(10);
    if interrupted {
        // Everyone at once: actors and discriminator exit on SIGTERM, the learner after its
        // final checkpoint.
        for p in actors.iter().chain(disc.iter()) {
            p.signal(libc::SIGTERM);
        }
        learner.stop(grace);
    }
    let t = Instant::now();
    while actors.iter().any(|p| p.child.is_some()) && t.elapsed() < grace {
        for p in &mut actors {
            p.ended();
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    for p in actors.iter_mut().chain(disc.iter_mut()) {
        p.stop(Duration::from_secs(5));
    }
    learner.stop(grace);
    transport::close(session, net::CLOSE_TIMEOUT).await?;
    let wall = started.elapsed().as_secs_f64();

    let read = |name: &str| -> serde_json::Value {
        std::fs::read_to_string(out.join(name))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(json!(null))
    };
    let mut summary = read("learner-summary.json");
    if !summary.is_object() {
        anyhow::bail!("the learner wrote no summary; see {}", learner.log.display());
    }
    summary["accounting"] = read("accounting.json");
    summary["actors"] = json!(cfg.actors);
    summary["restarts"] = json!({
        "learner": learner.restarts,
        "discriminator": disc.as_ref().map_or(0, |d| d.restarts),
        "actors": actors.iter().map(|p| p.restarts).sum::<u32>(),
    });
    summary["run_wall_time_s"] = json!(wall);
    summary["interrupted"] = json!(interrupted);
    if a.eval_episodes > 0 && !interrupted && !a.sample_only {
        let snap = PolicySnapshot::load(&out.join("policy.magpol"))?;
        summary["evaluation"] =
            crate::eval::final_evaluation(&scene, snap, a.eval_episodes, a.eval_steps, cfg.seed + 1000)?.0;
    }
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)?;
    eprintln!("mag train: {} env steps in {wall:.1} s; wrote {}", summary["env_steps"], path.display());
    Ok(())
}
