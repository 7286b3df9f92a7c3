//! `mag experiment`: the paper's comparison (section 4) in one command. Trains every run of a
//! suite in its own folder (`<out>/runs/<algorithm>-<scene>-<steps>k-seed<n>`), evaluates each
//! trained policy and the expert with the Monte Carlo tracking test, and writes `report.md` with
//! Tables 1-4 and the figures. A run whose folder holds `summary.json` is done and is not redone;
//! an interrupted run resumes from its newest checkpoint, so the command can be stopped and
//! started again at any point. Results already in the folder that were made from another scene
//! or run config than the suite's now are refused, never mixed into the tables.

mod claims;
mod curves;
mod efficiency;
mod figures;
mod grid;
mod interval;
mod paper;
mod provenance;
mod report;
pub(crate) mod results;
mod suite;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, mpsc};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use mag_protocol::demo::Demonstrations;
use mag_protocol::run_dir::{self, RunDir};
use mag_sim::eval::{EvalSettings, evaluate, paper_style};
use mag_sim::expert::Expert;
use mag_sim::scene::Scene;

use crate::run_config::RunConfig;
use crate::run_end::FinalTest;
use crate::summary::ExpertSummary;
pub use provenance::source_commit;
pub use suite::Suite;
use suite::{Spec, algorithm_label};

#[derive(Args, Debug)]
pub struct ExperimentArgs {
    /// `paper`: the paper's lengths (about 40 min on 2 cores with 3 seeds, 65 with 5);
    /// `quick`: a first look in a few minutes.
    #[arg(long, value_enum, default_value = "paper")]
    suite: Suite,
    /// Seeds per run (1..=N).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Also MAG with the paper's memory (an LSTM) in every scene at the long length, for the
    /// report's memory section (about 4 times MAG's training time per run).
    #[arg(long, conflicts_with = "grid")]
    memory: bool,
    /// Scenes, built-in names or scene TOML files; the short runs use the first two.
    #[arg(long = "scene", default_values_t = ["scene1".to_string(), "scene2".to_string(), "scene3".to_string()])]
    scenes: Vec<String>,
    /// Report folder. Default `reports/<suite>`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs trained at the same time (each on one thread). Default: the number of cores.
    #[arg(long)]
    jobs: Option<usize>,
    /// Instead of a suite, any run config over lists of values and seeds, as a grid file says
    /// (see `configs/grids/`). Default report folder `reports/grid-<file name>`.
    #[arg(long, value_name = "FILE.toml", conflicts_with_all = ["suite", "seeds", "scenes"])]
    grid: Option<PathBuf>,
    /// Sets a value in every run's config before it is checked: a dotted path and a TOML value,
    /// e.g. `ppo.learning_rate=1e-4` (repeatable). The suite's own scene, steps, seed and
    /// demonstration count win over it; a grid's values win over it.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<crate::setting::Setting>,
}

/// One unit of work: a training run, the expert's tracking test in a scene for a seed, or the
/// demonstrations the runs of a scene and seed share (recorded with the config of the first).
#[derive(Debug, Clone)]
enum Job {
    Run(Box<Spec>),
    Expert { scene: String, scene_name: String, seed: u64 },
    Demos(Box<Spec>),
}

impl Job {
    /// The file whose presence marks the job done.
    fn done_file(&self, out: &Path) -> PathBuf {
        match self {
            Job::Run(s) => RunDir::new(s.folder(out)).summary(),
            Job::Expert { scene_name, seed, .. } => {
                RunDir::new(expert_folder(out, scene_name, *seed)).summary()
            }
            Job::Demos(s) => suite::demo_file(out, &s.scene_name, s.seed),
        }
    }

    /// Why what the job's folder already holds was made from other inputs than this suite's
    /// (`scene_hash`, the run config), if it was; files not yet written are not stale.
    fn stale(&self, out: &Path, scene_hash: u64) -> Option<String> {
        let hash_of = |summary: &Path| -> Option<String> {
            if !summary.exists() {
                return None;
            }
            let found = match run_dir::read_json::<ExpertSummary>(summary) {
                Ok(s) => s.evaluation.scene_hash,
                Err(e) => return Some(format!("{e}")),
            };
            (found != format!("{scene_hash:016x}"))
                .then(|| format!("{} was made in a scene with hash {found}", summary.display()))
        };
        match self {
            Job::Run(s) => {
                let dir = s.folder(out);
                let cfg = RunDir::new(&dir).config();
                // Compared without the demonstrations' path, which follows how --out is spelt.
                let without_demos = |mut c: RunConfig| {
                    c.demos.clear();
                    c.to_toml()
                };
                if let Ok(text) = std::fs::read_to_string(&cfg) {
                    let same = toml::from_str::<RunConfig>(&text)
                        .is_ok_and(|c| without_demos(c) == without_demos(s.cfg.clone()));
                    if !same {
                        return Some(format!(
                            "{} differs from the suite's config for this run",
                            cfg.display()
                        ));
                    }
                }
                hash_of(&RunDir::new(&dir).summary())
            }
            Job::Expert { scene_name, seed, .. } => {
                hash_of(&RunDir::new(expert_folder(out, scene_name, *seed)).summary())
            }
            Job::Demos(s) => {
                let path = self.done_file(out);
                if !path.exists() {
                    return None;
                }
                match Demonstrations::read(&path) {
                    Err(e) => Some(format!("{}: {e}", path.display())),
                    Ok(d) if d.header.scene_hash != scene_hash => Some(format!(
                        "{} was recorded in a scene with hash {:016x}",
                        path.display(),
                        d.header.scene_hash
                    )),
                    Ok(d) if d.episodes() != u64::from(s.cfg.demo_episodes) => Some(format!(
                        "{} holds {} episodes, not {}",
                        path.display(),
                        d.episodes(),
                        s.cfg.demo_episodes
                    )),
                    Ok(_) => None,
                }
            }
        }
    }

    fn label(&self) -> String {
        match self {
            Job::Run(s) => format!(
                "{}{} {} {}k seed {}",
                algorithm_label(s.algorithm),
                if s.memory { " with memory" } else { "" },
                s.scene_name,
                s.steps / 1000,
                s.seed
            ),
            Job::Expert { scene_name, seed, .. } => format!("expert {scene_name} seed {seed}"),
            Job::Demos(s) => format!("demonstrations {} seed {}", s.scene_name, s.seed),
        }
    }

    fn cost(&self) -> f64 {
        match self {
            Job::Run(s) => s.cost(),
            Job::Expert { .. } => 30.0,
            Job::Demos(s) => s.demo_cost(),
        }
    }
}

pub fn expert_folder(out: &Path, scene_name: &str, seed: u64) -> PathBuf {
    out.join("expert").join(format!("{scene_name}-seed{seed}"))
}

pub fn run(a: ExperimentArgs) -> anyhow::Result<()> {
    provenance::source_commit();
    let jobs_n = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    anyhow::ensure!((1..=256).contains(&jobs_n), "--jobs: {jobs_n} is not in 1..=256");
    if let Some(file) = &a.grid {
        let stem = file.file_stem().map_or("grid".into(), |s| s.to_string_lossy().into_owned());
        let out = a.out.clone().unwrap_or_else(|| PathBuf::from("reports").join(format!("grid-{stem}")));
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        return grid::run(file, &a.sets, &out, jobs_n);
    }
    anyhow::ensure!((1..=100).contains(&a.seeds), "--seeds: {} is not in 1..=100", a.seeds);
    anyhow::ensure!(!a.scenes.is_empty(), "--scene: give at least one scene");
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("reports").join(a.suite.name()));
    let mut scenes = Vec::new();
    let mut hashes = std::collections::HashMap::new();
    for s in &a.scenes {
        let scene = Scene::load(s)?;
        let name =
            scene.auv().with_context(|| format!("--scene {s}: experiments need AUV scenes"))?.name.clone();
        anyhow::ensure!(
            !hashes.contains_key(&name),
            "--scene {s}: a scene named '{name}' is already in the suite"
        );
        hashes.insert(name.clone(), scene.config_hash());
        scenes.push((s.clone(), name));
    }
    let specs = suite::plan(a.suite, &scenes, a.seeds, a.memory, &a.sets)?;
    let len = a.suite.lengths();
    let mut all: Vec<Job> = Vec::new();
    for (scene, scene_name) in &scenes {
        for seed in 1..=a.seeds {
            all.push(Job::Expert { scene: scene.clone(), scene_name: scene_name.clone(), seed });
        }
    }
    for s in &specs {
        let shared = |j: &Job| matches!(j, Job::Demos(d) if d.scene_name == s.scene_name && d.seed == s.seed);
        if s.uses_demos() && !all.iter().any(shared) {
            all.push(Job::Demos(Box::new(s.clone())));
        }
    }
    all.extend(specs.iter().cloned().map(|s| Job::Run(Box::new(s))));
    let stale: Vec<String> = all
        .iter()
        .filter_map(|j| {
            let name = match j {
                Job::Run(s) | Job::Demos(s) => &s.scene_name,
                Job::Expert { scene_name, .. } => scene_name,
            };
            j.stale(&out, hashes[name]).map(|why| format!("{}: {why}", j.label()))
        })
        .collect();
    anyhow::ensure!(
        stale.is_empty(),
        "{}: {} jobs hold results made from other inputs than this suite's (a scene or run config \
         changed since); remove them, or give another --out, to run them again:\n  {}",
        out.display(),
        stale.len(),
        stale.join("\n  ")
    );
    let mut pending: Vec<Job> = all.iter().filter(|j| !j.done_file(&out).exists()).cloned().collect();
    // Demonstrations are recorded for the runs still to do: a finished suite whose `demos/` is not
    // kept (a committed report) is not recorded again.
    let readers: Vec<(String, u64)> = pending
        .iter()
        .filter_map(|j| match j {
            Job::Run(s) if s.uses_demos() => Some((s.scene_name.clone(), s.seed)),
            _ => None,
        })
        .collect();
    pending.retain(|j| match j {
        Job::Demos(d) => readers.iter().any(|(scene, seed)| *scene == d.scene_name && *seed == d.seed),
        _ => true,
    });
    // Demonstrations first, as the runs read them; then the longest first.
    pending.sort_by(|x, y| {
        let demos = |j: &Job| matches!(j, Job::Demos(_));
        demos(y).cmp(&demos(x)).then(y.cost().total_cmp(&x.cost()))
    });
    let demo_jobs = pending.iter().filter(|j| matches!(j, Job::Demos(_))).count();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    println!(
        "suite {}: {} jobs, {} already done, {} to run on {} threads, into {}",
        a.suite.name(),
        all.len(),
        all.len() - pending.len(),
        pending.len(),
        jobs_n,
        out.display()
    );

    let started = Instant::now();
    let total = pending.len();
    let total_cost: f64 = pending.iter().map(Job::cost).sum();
    let queue = Arc::new(Mutex::new(VecDeque::from(pending)));
    // Recordings not yet finished; a run that reads demonstrations waits for them all.
    let recording = Arc::new((Mutex::new(demo_jobs), Condvar::new()));
    let (tx, rx) = mpsc::channel::<(String, f64, f64, anyhow::Result<String>)>();
    // One bar for the suite and one for each run under way.
    let bars = crate::progress::bars();
    let overall = bars.add(
        ProgressBar::new(total as u64).with_style(
            ProgressStyle::with_template("suite [{bar:24}] {pos}/{len} jobs ({elapsed})")
                .expect("the progress template is valid"),
        ),
    );
    let mut workers = Vec::new();
    for _ in 0..jobs_n.min(total.max(1)) {
        let (queue, recording, tx, out) = (queue.clone(), recording.clone(), tx.clone(), out.clone());
        workers.push(std::thread::spawn(move || {
            let (left, changed) = &*recording;
            loop {
                let job = queue.lock().expect("queue lock").pop_front();
                let Some(job) = job else { break };
                if matches!(&job, Job::Run(s) if s.uses_demos()) {
                    let mut n = left.lock().expect("recording lock");
                    while *n > 0 {
                        n = changed.wait(n).expect("recording lock");
                    }
                }
                let t = Instant::now();
                let bar = crate::progress::bar(0);
                bar.set_prefix(format!("{:<24} ", job.label()));
                let r = run_job(&job, &out, len, &bar);
                bar.finish_and_clear();
                if matches!(job, Job::Demos(_)) {
                    *left.lock().expect("recording lock") -= 1;
                    changed.notify_all();
                }
                if tx.send((job.label(), job.cost(), t.elapsed().as_secs_f64(), r)).is_err() {
                    break;
                }
            }
        }));
    }
    drop(tx);
    let mut failed = Vec::new();
    let mut done_cost = 0.0;
    for (done, (label, cost, secs, r)) in rx.iter().enumerate() {
        let elapsed = started.elapsed().as_secs_f64();
        done_cost += cost;
        // Estimated from the planned costs of what is done and what is left.
        let left = elapsed * (total_cost - done_cost).max(0.0) / done_cost.max(1e-9);
        let line = match r {
            Ok(what) => format!(
                "[{:>3}/{total}] {label}: {what} ({secs:.0} s; {:.0} s elapsed, about {:.0} s left)",
                done + 1,
                elapsed,
                left
            ),
            Err(e) => {
                failed.push(label.clone());
                format!("[{:>3}/{total}] {label}: FAILED: {e:#}", done + 1)
            }
        };
        overall.inc(1);
        // Above the bars on a terminal; as plain lines elsewhere, where no bar is drawn.
        if bars.is_hidden() {
            println!("{line}");
        } else {
            bars.println(line)?;
        }
    }
    overall.finish_and_clear();
    for w in workers {
        let _ = w.join();
    }
    let wall = started.elapsed().as_secs_f64();
    // Recorded before the results are read, so that an invocation whose report fails still counts.
    let invocations = provenance::record(&out, (total > 0).then_some(wall))?;
    let res = results::collect(&out, &specs, &scenes, a.seeds)?;
    let path = report::write(&out, a.suite, &res, &invocations)?;
    println!("wrote {} ({:.0} s for the runs of this invocation)", path.display(), wall);
    anyhow::ensure!(
        failed.is_empty(),
        "{} jobs failed: {}; run the command again to retry them",
        failed.len(),
        failed.join(", ")
    );
    Ok(())
}

/// Runs one job to completion in its folder; returns a one-line result.
fn run_job(job: &Job, out: &Path, len: suite::Lengths, bar: &ProgressBar) -> anyhow::Result<String> {
    let done = job.done_file(out);
    let dir = done.parent().expect("a job's file is in a folder");
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    match job {
        Job::Run(spec) => {
            let scene = Scene::load(&spec.scene)?;
            let test = FinalTest { episodes: len.eval_episodes, steps: len.eval_steps };
            let mut cfg = spec.cfg.clone();
            if spec.uses_demos() {
                cfg.demos = vec![suite::demo_file(out, &spec.scene_name, spec.seed)];
            }
            let (summary, trace) = crate::learn::learn(&cfg, &scene, dir, Some(test), bar)?;
            if let Some(t) = trace {
                crate::trace::write_trace(&RunDir::new(dir).trace(), &t)?;
            }
            let test = summary.tracking().context("the run's summary has no tracking test")?;
            Ok(format!(
                "d {:.2} m, CV {}, training reward mean {:.3}, {:.0} s training",
                test.pooled.tracking.mean_distance,
                test.pooled.tracking.collisions,
                summary.training.training_reward.mean,
                summary.training.wall_time_s
            ))
        }
        Job::Expert { scene, seed, .. } => {
            let scene = Scene::load(scene)?;
            let cfg = scene.auv()?;
            let mut expert = Expert::new(cfg);
            let seed = mag_protocol::seeds::evaluation(*seed);
            let settings = EvalSettings { episodes: len.eval_episodes, steps: len.eval_steps, seed };
            let (report, traces) = evaluate(cfg, scene.config_hash(), &mut expert, None, settings)?;
            crate::trace::write_trace(&RunDir::new(dir).trace(), &traces[0])?;
            let (paper, _) = paper_style(cfg, scene.config_hash(), &mut expert, seed)?;
            let line = format!(
                "d {:.2} m, paper-style d {:.2} m",
                report.pooled.tracking.mean_distance, paper.pooled.tracking.mean_distance
            );
            run_dir::write_json(&done, &ExpertSummary { evaluation: report, paper_style: Some(paper) })?;
            Ok(line)
        }
        Job::Demos(spec) => {
            let scene = Scene::load(&spec.scene)?;
            crate::demo::record_demonstrations(&spec.cfg, &scene, &done)?;
            Ok(format!("{} episodes into {}", spec.cfg.demo_episodes, done.display()))
        }
    }
}
