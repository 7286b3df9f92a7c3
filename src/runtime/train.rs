//! `mag train`: the one-command local run. Starts the learner, the discriminator (when the
//! algorithm uses GAIL) and N actor processes of this same binary on an embedded Zenoh (peers
//! on a loopback endpoint, no multicast, no router), supervises them (a crashed actor,
//! discriminator or learner is started again; the learner resumes from its checkpoint), shows
//! progress, and writes the run folder with a final Monte Carlo evaluation in `summary.json`.

use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use mag_learner::trainer::TrainingSummary;
use mag_protocol::books::BooksReport;
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::run_dir::{self, RunDir};
use mag_protocol::secure::{Principal, RunCerts};
use mag_protocol::snapshot::PolicySnapshot;
use mag_protocol::transport::{self, JsonSubscriber, Mode, Secure, TransportConfig};
use mag_sim::scene::Scene;
use nix::sys::prctl;
use nix::sys::signal::{self, Signal};
use nix::unistd::Pid;

use super::net;
use crate::ledger::ReportCheck;
use crate::run_config::{Overrides, RunConfig};
use crate::run_end::{self, FinalTest};
use crate::summary::{Restarts, RunSummary, RuntimeReport};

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
    /// Sets a config value before it is checked: a dotted path and a TOML value, e.g.
    /// `ppo.learning_rate=1e-4` or `ppo.policy.hidden=[64,64]` (repeatable; recorded in the run
    /// folder's `config.toml`). The named flags above win over it.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<crate::setting::Setting>,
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
    /// Seconds an actor may stay silent before the learner drops it (`mag learner --lease`).
    #[arg(long, default_value_t = 10.0)]
    pub lease: f64,
    /// A secure run's folder made by `mag certs`: a router on the loopback port enforces the
    /// access rules, and every process joins it over QUIC (TLS 1.3) with its own folder of it
    /// (actor i with `actor-<i>/` where `mag certs --actors` made it, else the shared `actor/`).
    #[arg(long, value_name = "DIR")]
    pub secure: Option<PathBuf>,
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
    fn new(name: &str, args: Vec<String>, run_dir: &RunDir) -> Self {
        Self { name: name.to_owned(), args, child: None, restarts: 0, log: run_dir.log(name) }
    }

    fn start(&mut self) -> anyhow::Result<()> {
        let exe = std::env::current_exe().context("locating the mag binary")?;
        let log = std::fs::OpenOptions::new().create(true).append(true).open(&self.log)?;
        let mut cmd = Command::new(exe);
        cmd.args(&self.args).stdin(Stdio::null()).stdout(log.try_clone()?).stderr(log);
        // SAFETY: the closure runs between fork and exec and only makes one system call, which
        // touches no memory of the parent. It makes the child get SIGTERM (and write its final
        // checkpoint) if this supervisor dies, so no process of a run outlives it.
        unsafe {
            cmd.pre_exec(|| prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from));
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

    fn signal(&self, sig: Signal) {
        if let Some(c) = &self.child {
            // At worst the child has exited since: then there is nothing to signal.
            let _ = signal::kill(Pid::from_raw(c.id() as i32), sig);
        }
    }

    /// SIGTERM, then SIGKILL after `grace`.
    fn stop(&mut self, grace: Duration) {
        self.signal(Signal::SIGTERM);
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
    let mut sup = Supervisor::prepare(&a)?;
    sup.start().await?;
    let (session, metrics) = sup.monitor().await?;
    let interrupted = sup.watch(&metrics, &mut shutdown).await?;
    sup.stop(interrupted).await;
    // Every process has ended: a session that is slow to close loses nothing of the run.
    transport::leave(session, "mag train's own session").await;
    if let Some(r) = &mut sup.router {
        r.stop(Duration::from_secs(5));
    }
    sup.conclude(&a, interrupted)
}

/// The supervisor of a `mag train` run: its processes, and what it watches them by.
struct Supervisor {
    cfg: RunConfig,
    scene: Scene,
    run_dir: RunDir,
    run_id: String,
    /// Where the learner (plain) or the router (secure) listens.
    endpoint: String,
    secure: Option<PathBuf>,
    learner: Proc,
    disc: Option<Proc>,
    actors: Vec<Proc>,
    router: Option<Proc>,
    started: Instant,
    bar: indicatif::ProgressBar,
}

impl Supervisor {
    /// Reads the config, lays out the run folder (its config and demonstrations) and the
    /// command line of every process.
    fn prepare(a: &TrainArgs) -> anyhow::Result<Self> {
        let o = Overrides {
            sets: a.sets.clone(),
            scene: a.scene.clone(),
            steps: a.steps,
            seed: a.seed,
            actors: a.actors,
            ..Overrides::default()
        };
        let cfg = RunConfig::load_with(&a.config, &o)?;
        let scene = Scene::load(&cfg.scene)?;
        scene.auv().context("mag train runs the AUV scenes (use mag learn for pendulum)")?;
        if cfg.eval.every > 0 {
            tracing::warn!(
                "[eval] every = {}: the periodic evaluations and the best policy are `mag learn`'s; this run \
                 keeps its last policy",
                cfg.eval.every
            );
        }
        let run_dir = RunDir::new(&a.out);
        let logs = run_dir.logs();
        std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
        // Reports of an earlier `mag train` in this folder are of actors this run's books never saw.
        match std::fs::remove_dir_all(run_dir.actors()) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("clearing {}", run_dir.actors().display()));
            }
            _ => {}
        }
        std::fs::create_dir_all(run_dir.actors())
            .with_context(|| format!("creating {}", run_dir.actors().display()))?;
        run_end::begin(&run_dir, &cfg)?;
        if cfg.algorithm.uses_gail() {
            crate::demo::expert_set(&cfg, &scene, &run_dir)?;
        }
        let run_id = a.run.clone().unwrap_or_else(|| run_id_of(&a.out));
        let port = if a.port == 0 { free_port()? } else { a.port };
        // Plain: the learner listens and the others are its peers. Secure: a router listens and
        // everyone is its client, so that its access rules see every message.
        let endpoint = match &a.secure {
            None => format!("tcp/127.0.0.1:{port}"),
            Some(dir) => {
                // A missing file is said now, not in every child's log.
                let certs = RunCerts::new(dir);
                let actors = (0..cfg.actors).map(|i| certs.actor(i));
                let mut principals = vec![Principal::Router, Principal::Learner, Principal::Monitor];
                principals.extend(actors);
                if cfg.algorithm.uses_gail() {
                    principals.push(Principal::Discriminator);
                }
                for p in principals {
                    certs.of(p).settings(p)?;
                }
                format!("quic/127.0.0.1:{port}")
            }
        };
        let procs = Procs::of(a, &cfg, &run_dir, &run_id, &endpoint);
        Ok(Self {
            bar: crate::progress::bar(cfg.steps),
            cfg,
            scene,
            run_dir,
            run_id,
            endpoint,
            secure: a.secure.clone(),
            learner: procs.learner,
            disc: procs.disc,
            actors: procs.actors,
            router: procs.router,
            started: Instant::now(),
        })
    }

    /// Starts the process that listens, waits until it does, then the others.
    async fn start(&mut self) -> anyhow::Result<()> {
        self.started = Instant::now();
        // Peers connect once the learner (or, secure, the router) listens.
        let first = match &mut self.router {
            Some(r) => r,
            None => &mut self.learner,
        };
        first.start()?;
        let addr = self.endpoint.rsplit('/').next().unwrap_or_default().to_owned();
        let t = Instant::now();
        // A QUIC (UDP) listener cannot be probed with a connection: the router says in its log when
        // it listens.
        let listening = |p: &Proc| match p.name.as_str() {
            "router" => std::fs::read_to_string(&p.log).is_ok_and(|l| l.contains(" listening on ")),
            _ => std::net::TcpStream::connect(&addr).is_ok(),
        };
        while !listening(first) {
            if let Some(st) = first.ended() {
                anyhow::bail!("the {} exited at start ({st}); see {}", first.name, first.log.display());
            }
            anyhow::ensure!(
                t.elapsed() < Duration::from_secs(60),
                "the {} did not listen on {} within 60 s",
                first.name,
                self.endpoint
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        if self.router.is_some() {
            self.learner.start()?;
        }
        for p in self.disc.iter_mut().chain(self.actors.iter_mut()) {
            p.start()?;
        }
        let cfg = &self.cfg;
        eprintln!(
            "mag train: run '{}', {:?} on {}, {} steps, {} actor(s), seed {}; logs in {}",
            self.run_id,
            cfg.algorithm,
            cfg.scene,
            cfg.steps,
            cfg.actors,
            cfg.seed,
            self.run_dir.logs().display()
        );
        let secure = self.secure.as_ref().map_or(String::new(), |d| {
            format!(" --secure {}", RunCerts::new(d).of(Principal::Monitor).path().display())
        });
        eprintln!(
            "mag train: watch it with `mag monitor --run {run} --connect {e}{secure}` or \
             `python examples/monitor.py --run {run} --connect {e}`",
            run = self.run_id,
            e = self.endpoint
        );
        Ok(())
    }

    /// Joins the run as a monitor of the learner's training metrics.
    async fn monitor(&self) -> anyhow::Result<(transport::Session, JsonSubscriber)> {
        let tc = TransportConfig {
            mode: Some(if self.secure.is_some() { Mode::Client } else { Mode::Peer }),
            connect: vec![self.endpoint.clone()],
            secure: self.secure.as_ref().map(|d| Secure {
                dir: RunCerts::new(d).of(Principal::Monitor),
                principal: Principal::Monitor,
            }),
            ..TransportConfig::default()
        };
        let session = transport::open(&tc).await?;
        let keys = RunKeys::new(&self.run_id).map_err(|e| anyhow::anyhow!("run id: {e}"))?;
        let metrics = JsonSubscriber::declare(&session, keys.metrics(Role::Learner, 1), 64).await?;
        Ok((session, metrics))
    }

    /// Shows progress and restarts what fails until the learner has finished; `true` if a
    /// signal interrupted the run.
    async fn watch(
        &mut self,
        metrics: &JsonSubscriber,
        shutdown: &mut tokio::sync::watch::Receiver<bool>,
    ) -> anyhow::Result<bool> {
        let mut latest = serde_json::Value::Null;
        loop {
            tokio::select! {
                r = metrics.recv() => { if let (_, Ok(v)) = r? { latest = v; } }
                _ = tokio::time::sleep(Duration::from_millis(200)) => {}
                _ = shutdown.changed() => {
                    self.bar.abandon();
                    eprintln!(
                        "mag train: interrupted; stopping every process (the learner writes a final checkpoint)"
                    );
                    return Ok(true);
                }
            }
            self.restart_router()?;
            if self.on_learner_ended()? {
                return Ok(false);
            }
            self.restart_failed()?;
            self.show(&latest);
        }
    }

    /// A router that ended is started again: every process waits for it (clients retry their
    /// router).
    fn restart_router(&mut self) -> anyhow::Result<()> {
        let Some(r) = &mut self.router else { return Ok(()) };
        let Some(st) = r.ended() else { return Ok(()) };
        r.restarts += 1;
        anyhow::ensure!(r.restarts <= 5, "the router failed {} times; see {}", r.restarts, r.log.display());
        self.bar.suspend(|| eprintln!("mag train: the router ended ({st}); restarting it"));
        r.start()
    }

    /// `true` once the learner has ended having finished the run; a learner that ended
    /// otherwise is started again from its checkpoint.
    fn on_learner_ended(&mut self) -> anyhow::Result<bool> {
        let Some(st) = self.learner.ended() else { return Ok(false) };
        let finished =
            run_dir::read_json::<TrainingSummary>(&self.run_dir.learner_summary()).is_ok_and(|s| s.finished);
        if st.success() && finished {
            return Ok(true);
        }
        let l = &mut self.learner;
        l.restarts += 1;
        anyhow::ensure!(l.restarts <= 5, "the learner failed {} times; see {}", l.restarts, l.log.display());
        self.bar
            .suspend(|| eprintln!("mag train: the learner ended ({st}); restarting it from its checkpoint"));
        self.learner.start()?;
        Ok(false)
    }

    /// Starts again every actor or discriminator that failed; one that exited cleanly was told
    /// to stop (the learner finished).
    fn restart_failed(&mut self) -> anyhow::Result<()> {
        for p in self.actors.iter_mut().chain(self.disc.iter_mut()) {
            let Some(st) = p.ended() else { continue };
            if st.success() {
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
            self.bar.suspend(|| eprintln!("mag train: {} ended ({st}); restarting it", p.name));
            p.start()?;
        }
        Ok(())
    }

    /// The learner's latest training metrics on the progress bar.
    fn show(&self, latest: &serde_json::Value) {
        if !latest.is_object() {
            return;
        }
        let f = |k: &str| latest[k].as_f64().unwrap_or(f64::NAN);
        let n = |k: &str| latest[k].as_u64().unwrap_or(0);
        self.bar.set_position(n("env_steps").min(self.cfg.steps));
        let m = crate::progress::message(
            n("policy_version"),
            n("episodes"),
            f("episodic_return"),
            f("capture_rate"),
            f("sps"),
        );
        self.bar.set_message(m);
    }

    /// Ends every process: after a finished run the actors got `Control::Stop` and are given
    /// time to leave; after an interruption everyone is signalled at once (actors and the
    /// discriminator exit on SIGTERM, the learner after its final checkpoint).
    async fn stop(&mut self, interrupted: bool) {
        self.bar.finish_and_clear();
        let grace = Duration::from_secs(10);
        if interrupted {
            for p in self.actors.iter().chain(self.disc.iter()) {
                p.signal(Signal::SIGTERM);
            }
            self.learner.stop(grace);
        }
        let t = Instant::now();
        while self.actors.iter().any(|p| p.child.is_some()) && t.elapsed() < grace {
            for p in &mut self.actors {
                p.ended();
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        for p in self.actors.iter_mut().chain(self.disc.iter_mut()) {
            p.stop(Duration::from_secs(5));
        }
        self.learner.stop(grace);
    }

    /// The run's summary from what the processes wrote, checked against the actors' reports,
    /// with the final test of the trained policy.
    fn conclude(&self, a: &TrainArgs, interrupted: bool) -> anyhow::Result<()> {
        let wall = self.started.elapsed().as_secs_f64();
        let (run_dir, log) = (&self.run_dir, self.learner.log.display());
        let training = run_dir::read_json::<TrainingSummary>(&run_dir.learner_summary())
            .with_context(|| format!("the learner wrote no summary; see {log}"))?;
        let mut accounting = run_dir::read_json::<BooksReport>(&run_dir.accounting())
            .with_context(|| format!("the learner wrote no books; see {log}"))?;
        let actor_reports = ReportCheck::of(&run_dir.actors(), &accounting.accounting)?;
        for d in &actor_reports.disagreements {
            eprintln!(
                "mag train: actor {} ({}) says it published {:?}, the learner booked {:?}",
                d.actor, d.incarnation, d.actor_says, d.learner_booked
            );
        }
        accounting.balanced &= actor_reports.agrees();
        let mut summary = RunSummary::new(&self.cfg, training);
        summary.runtime = Some(RuntimeReport {
            accounting,
            actor_reports,
            actors: self.cfg.actors,
            restarts: Restarts {
                learner: self.learner.restarts,
                discriminator: self.disc.as_ref().map_or(0, |d| d.restarts),
                actors: self.actors.iter().map(|p| p.restarts).sum::<u32>(),
            },
            run_wall_time_s: wall,
            interrupted,
        });
        let test = if a.eval_episodes > 0 && !interrupted && !a.sample_only {
            let t = FinalTest { episodes: a.eval_episodes, steps: a.eval_steps };
            Some((t, PolicySnapshot::load(&run_dir.policy())?))
        } else {
            None
        };
        let (summary, _) = run_end::conclude(run_dir, &self.cfg, &self.scene, summary, test)?;
        eprintln!(
            "mag train: {} env steps in {wall:.1} s; wrote {}",
            summary.training.env_steps,
            run_dir.summary().display()
        );
        Ok(())
    }
}

/// A run id from the run folder's name: its letters, digits, '-' and '_'.
fn run_id_of(out: &std::path::Path) -> String {
    out.file_name().map_or("train".into(), |n| {
        n.to_string_lossy().chars().filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_').collect()
    })
}

/// Every process of a run, with its command line.
struct Procs {
    learner: Proc,
    disc: Option<Proc>,
    actors: Vec<Proc>,
    router: Option<Proc>,
}

impl Procs {
    fn of(a: &TrainArgs, cfg: &RunConfig, run_dir: &RunDir, run_id: &str, endpoint: &str) -> Self {
        let s = |v: &str| v.to_owned();
        let out = a.out.display().to_string();
        // Each process gets its own folder of a secure run's.
        let certs = a.secure.as_ref().map(RunCerts::new);
        let secure = |p: Principal| match &certs {
            Some(c) => vec![s("--secure"), c.of(p).path().display().to_string()],
            None => Vec::new(),
        };
        let config_path = run_dir.config().display().to_string();
        let common = |p: Principal, extra: &[String]| -> Vec<String> {
            let mut v = vec![s("--run"), s(run_id), s("--config"), config_path.clone()];
            v.extend_from_slice(extra);
            v.extend(secure(p));
            v
        };
        let learner_link = if a.secure.is_some() { s("--connect") } else { s("--listen") };
        let mut learner_args = common(
            Principal::Learner,
            &[s("--out"), out.clone(), learner_link, s(endpoint), s("--lease"), a.lease.to_string()],
        );
        if a.sample_only {
            learner_args.push(s("--sample-only"));
        }
        let learner = Proc::new("learner", [vec![s("learner")], learner_args].concat(), run_dir);
        let disc = (cfg.algorithm.uses_gail() && !a.sample_only).then(|| {
            let args =
                common(Principal::Discriminator, &[s("--out"), out.clone(), s("--connect"), s(endpoint)]);
            Proc::new("discriminator", [vec![s("discriminator")], args].concat(), run_dir)
        });
        let actors = (0..cfg.actors)
            .map(|i| {
                let report = run_dir.actor_report(i).display().to_string();
                let who = certs.as_ref().map_or(Principal::Actor, |c| c.actor(i));
                let args = common(who, &[s("--connect"), s(endpoint), s("--report"), report]);
                Proc::new(
                    &format!("actor-{i}"),
                    [vec![s("actor"), s("--id"), i.to_string()], args].concat(),
                    run_dir,
                )
            })
            .collect();
        let router = certs.is_some().then(|| {
            let args = [vec![s("router"), s("--listen"), s(endpoint)], secure(Principal::Router)].concat();
            Proc::new("router", args, run_dir)
        });
        Self { learner, disc, actors, router }
    }
}
