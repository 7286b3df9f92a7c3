//! `mag experiment --grid FILE.toml`: any run config over lists of values and seeds. Every
//! combination of the listed values is trained once per seed with `mag learn`'s in-process
//! trainer, in `<out>/runs/<combination>-seed<n>`, and the results go to `<out>/grid.csv` (a
//! row per run) and `<out>/grid.md` (a row per combination, mean and spread over seeds; in AUV
//! scenes also when its runs first reached the training capture rates the suite's
//! sample-efficiency table times). As in the suite, a finished run is not redone and one made
//! from another config is refused.
//!
//! ```toml
//! config = "../configs/runs/ppo-scene1.toml"  # relative to the grid file
//! seeds = [1, 2, 3]
//! [values]
//! "ppo.learning_rate" = [1e-4, 3e-4]
//! "ppo.epochs" = [3, 10]
//! ```

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::Context;
use indicatif::ProgressBar;
use mag_protocol::run_dir::RunDir;
use mag_protocol::stats::Spread;
use mag_sim::scene::Scene;
use serde::Deserialize;

use super::curves::CurveRun;
use super::efficiency;
use super::provenance::{Invocation, made_by};
use super::results::{MetricRow, read_metrics};
use crate::run_config::{Overrides, RunConfig};
use crate::run_end::FinalTest;
use crate::setting::Setting;
use crate::summary::{Evaluation, RunSummary};

/// A grid file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridFile {
    /// The run config every run starts from, relative to the grid file's folder. Required.
    config: PathBuf,
    /// Seeds each combination is trained with. Default `[1]`.
    #[serde(default = "one_seed")]
    seeds: Vec<u64>,
    /// Dotted config paths and the values each takes, as `--set` takes them; the runs are
    /// every combination. Default none: the config alone.
    #[serde(default)]
    values: BTreeMap<String, Vec<toml::Value>>,
    /// Episodes of the final tracking test (0 skips it). Default 10.
    #[serde(default = "ten")]
    eval_episodes: u32,
    /// Steps per test episode (AUV scenes). Default 2000.
    #[serde(default = "two_thousand")]
    eval_steps: u32,
}

fn one_seed() -> Vec<u64> {
    vec![1]
}
fn ten() -> u32 {
    10
}
fn two_thousand() -> u32 {
    2000
}

/// One run of the grid.
struct GridRun {
    combination: usize,
    /// The combination's settings, in the file's order of paths.
    settings: Vec<Setting>,
    cfg: RunConfig,
}

impl GridRun {
    fn folder(&self, out: &Path) -> PathBuf {
        out.join("runs").join(format!("{:03}-seed{}", self.combination, self.cfg.seed))
    }

    /// Its combination's settings, `path = value, ...`.
    fn label(&self) -> String {
        let settings: Vec<String> =
            self.settings.iter().map(|s| format!("{} = {}", s.path.join("."), shown(&s.value))).collect();
        settings.join(", ")
    }
}

/// Reads a grid file and lays out its runs, every config resolved and checked before any run.
fn plan(file: &Path, sets: &[Setting]) -> anyhow::Result<(GridFile, Vec<GridRun>)> {
    let text = std::fs::read_to_string(file).with_context(|| format!("reading grid {}", file.display()))?;
    let grid: GridFile = toml::from_str(&text).with_context(|| format!("grid {}", file.display()))?;
    anyhow::ensure!(!grid.seeds.is_empty(), "grid {}: seeds: give at least one", file.display());
    if let Some((path, _)) = grid.values.iter().find(|(_, v)| v.is_empty()) {
        anyhow::bail!("grid {}: values.\"{path}\": give at least one value", file.display());
    }
    let config = file.parent().unwrap_or(Path::new(".")).join(&grid.config);
    let mut combinations: Vec<Vec<Setting>> = vec![Vec::new()];
    for (path, values) in &grid.values {
        let parsed: Setting =
            format!("{path}=0").parse().map_err(|e| anyhow::anyhow!("grid {}: {e}", file.display()))?;
        let mut next = Vec::new();
        for c in &combinations {
            for v in values {
                let mut c = c.clone();
                c.push(Setting { path: parsed.path.clone(), value: v.clone() });
                next.push(c);
            }
        }
        combinations = next;
    }
    let mut runs = Vec::new();
    for (combination, settings) in combinations.into_iter().enumerate() {
        for &seed in &grid.seeds {
            let mut all = sets.to_vec();
            all.extend(settings.iter().cloned());
            let o = Overrides { sets: all, seed: Some(seed), ..Overrides::default() };
            let cfg = RunConfig::load_with(&config, &o)
                .with_context(|| format!("grid {}, combination {combination}", file.display()))?;
            runs.push(GridRun { combination, settings: settings.clone(), cfg });
        }
    }
    Ok((grid, runs))
}

/// Trains every run of the grid not done yet on `jobs` threads and writes the tables.
pub fn run(file: &Path, sets: &[Setting], out: &Path, jobs: usize) -> anyhow::Result<()> {
    let (grid, runs) = plan(file, sets)?;
    for r in &runs {
        let dir = RunDir::new(r.folder(out));
        if dir.config().exists() {
            let done = RunConfig::load(&dir.config())?;
            anyhow::ensure!(
                done == r.cfg,
                "{} holds a run of another config than this grid's; remove it, or give another --out",
                r.folder(out).display()
            );
        }
    }
    let pending: VecDeque<&GridRun> =
        runs.iter().filter(|r| !RunDir::new(r.folder(out)).summary().exists()).collect();
    println!(
        "grid {}: {} runs, {} to train on {jobs} threads, into {}",
        file.display(),
        runs.len(),
        pending.len(),
        out.display()
    );
    let test = (grid.eval_episodes > 0)
        .then_some(FinalTest { episodes: grid.eval_episodes, steps: grid.eval_steps });
    let (started, to_train) = (std::time::Instant::now(), pending.len());
    let queue = Mutex::new(pending);
    let failed = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| {
                while let Some(r) = queue.lock().expect("queue lock").pop_front() {
                    let folder = r.folder(out);
                    let result = Scene::load(&r.cfg.scene).map_err(anyhow::Error::from).and_then(|scene| {
                        crate::learn::learn(&r.cfg, &scene, &folder, test, &ProgressBar::hidden())
                    });
                    match result {
                        Ok(_) => println!("done {}", folder.display()),
                        Err(e) => {
                            failed.lock().expect("failed lock").push(format!("{}: {e:#}", folder.display()))
                        }
                    }
                }
            });
        }
    });
    // Recorded before the tables are read, so that an invocation whose tables fail still counts.
    let ran = (to_train > 0).then(|| started.elapsed().as_secs_f64());
    let invocations = super::provenance::record(out, ran)?;
    write_tables(file, &grid, &runs, out, &invocations)?;
    let failed = failed.into_inner().expect("failed lock");
    anyhow::ensure!(
        failed.is_empty(),
        "{} runs failed (the others are kept):\n  {}",
        failed.len(),
        failed.join("\n  ")
    );
    println!("wrote {} and {}", out.join("grid.csv").display(), out.join("grid.md").display());
    Ok(())
}

/// A setting's value as the tables show it: a string without TOML's quotes.
fn shown(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The comment lines that open a grid file, without their `#`: what the grid is for.
fn leading_comment(file: &Path) -> anyhow::Result<String> {
    let text = std::fs::read_to_string(file).with_context(|| format!("reading grid {}", file.display()))?;
    let lines: Vec<&str> = text.lines().map_while(|l| l.strip_prefix('#')).map(str::trim).collect();
    Ok(lines.join(" "))
}

/// What a run's summary gives the tables: the training return, and the final test's capture
/// rate, mean distance, distance after the first capture and paper-style distance in AUV
/// scenes, or its mean return elsewhere.
fn metrics(s: &RunSummary) -> [f64; 6] {
    let nan = f64::NAN;
    let paper = s.paper_style.as_ref().map_or(nan, |p| p.pooled.tracking.mean_distance);
    let (capture, distance, after, test_return) = match &s.evaluation {
        Some(Evaluation::Tracking(r)) => {
            let after = r.pooled.after_capture.as_ref().map_or(nan, |a| a.mean_distance);
            (r.pooled.capture_rate, r.pooled.tracking.mean_distance, after, nan)
        }
        Some(Evaluation::Returns { returns, .. }) => (nan, nan, nan, returns.mean),
        None => (nan, nan, nan, nan),
    };
    [s.training.training_reward.mean, capture, distance, after, paper, test_return]
}

const METRICS: [&str; 6] = [
    "training_return",
    "capture_rate",
    "mean_distance_m",
    "after_capture_d_m",
    "paper_style_d_m",
    "test_return",
];

fn write_tables(
    file: &Path,
    grid: &GridFile,
    runs: &[GridRun],
    out: &Path,
    invocations: &[Invocation],
) -> anyhow::Result<()> {
    let paths: Vec<&String> = grid.values.keys().collect();
    let mut csv = csv::Writer::from_path(out.join("grid.csv")).context("writing grid.csv")?;
    let header: Vec<String> = ["combination".to_string()]
        .into_iter()
        .chain(paths.iter().map(|p| p.to_string()))
        .chain(["seed".into()])
        .chain(METRICS.iter().map(|m| m.to_string()))
        .collect();
    csv.write_record(&header)?;
    let mut by_combination: BTreeMap<usize, (Vec<String>, Vec<[f64; 6]>)> = BTreeMap::new();
    let mut training: BTreeMap<usize, (String, u64, Vec<Vec<MetricRow>>)> = BTreeMap::new();
    for r in runs {
        let Ok(text) = std::fs::read_to_string(RunDir::new(r.folder(out)).summary()) else { continue };
        let summary: RunSummary = serde_json::from_str(&text).context("reading a grid run's summary.json")?;
        let m = metrics(&summary);
        let values: Vec<String> = r.settings.iter().map(|s| shown(&s.value)).collect();
        let row = [r.combination.to_string()]
            .into_iter()
            .chain(values.iter().cloned())
            .chain([r.cfg.seed.to_string()])
            .chain(m.iter().map(|x| format!("{x}")));
        csv.write_record(row)?;
        let entry = by_combination.entry(r.combination).or_insert_with(|| (values, Vec::new()));
        entry.1.push(m);
        // Only the AUV scenes' episodes can end in a capture (their test is a tracking test).
        if matches!(summary.evaluation, Some(Evaluation::Tracking(_))) {
            let rows = read_metrics(&r.folder(out).join("metrics.csv"))?;
            training
                .entry(r.combination)
                .or_insert_with(|| (r.label(), r.cfg.steps, Vec::new()))
                .2
                .push(rows);
        }
    }
    csv.flush()?;
    let mut md = format!(
        "# Grid `{}`\n\n{}\n\nRuns of `{}`; mean ± standard deviation over seeds.\n\n{}\n",
        file.display(),
        leading_comment(file)?,
        grid.config.display(),
        made_by(invocations)
    );
    let columns: Vec<String> = paths
        .iter()
        .map(|p| format!("`{p}`"))
        .chain(["seeds".into()])
        .chain(METRICS.iter().map(|m| m.to_string()))
        .collect();
    md.push_str(&format!("| {} |\n|{}\n", columns.join(" | "), "---|".repeat(columns.len())));
    for (values, ms) in by_combination.values() {
        let cells = (0..METRICS.len()).map(|i| {
            let s = Spread::of(ms.iter().map(|m| m[i]));
            if s.mean.is_nan() { "-".to_string() } else { format!("{:.3} ± {:.3}", s.mean, s.var.sqrt()) }
        });
        let row: Vec<String> = values.iter().cloned().chain([ms.len().to_string()]).chain(cells).collect();
        md.push_str(&format!("| {} |\n", row.join(" | ")));
    }
    efficiency::write_grid(&mut md, &training.into_values().collect::<Vec<_>>())?;
    let curve_runs: Vec<CurveRun> = runs
        .iter()
        .map(|r| CurveRun {
            combination: r.combination,
            label: r.label(),
            seed: r.cfg.seed,
            folder: r.folder(out),
        })
        .collect();
    let figures = super::curves::write(out, &curve_runs)?;
    if !figures.is_empty() {
        md.push_str("\nLearning curves (`curves.csv`), one line per seed:\n\n");
        for f in figures {
            let name = f.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
            md.push_str(&format!("![{name}]({name})\n"));
        }
    }
    std::fs::write(out.join("grid.md"), md).context("writing grid.md")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_grid_plans_and_a_bad_one_is_named() {
        for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/grids")).unwrap() {
            let path = entry.unwrap().path();
            let (grid, runs) = plan(&path, &[]).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
            let combinations: usize = grid.values.values().map(Vec::len).product();
            assert_eq!(runs.len(), combinations * grid.seeds.len(), "{}", path.display());
        }
        let dir = std::env::temp_dir().join(format!("mag-grid-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.toml");
        let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/ppo-scene1.toml");
        std::fs::write(&bad, format!("config = \"{cfg}\"\n[values]\n\"ppo.gama\" = [0.9]\n")).unwrap();
        let e = format!("{:#}", plan(&bad, &[]).err().unwrap());
        assert!(e.contains("bad.toml") && e.contains("ppo.gama"), "{e}");
        std::fs::write(&bad, format!("config = \"{cfg}\"\nseed = [1]\n")).unwrap();
        let e = format!("{:#}", plan(&bad, &[]).err().unwrap());
        assert!(e.contains("bad.toml") && e.contains("seed"), "{e}");
    }
}
