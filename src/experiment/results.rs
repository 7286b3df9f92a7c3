//! What the finished jobs of a suite left in their folders, read back for the report: each
//! run's summary, its training curve (`metrics.csv`) and its first tracking episode (`trace.csv`).

use std::path::Path;

use anyhow::Context;
use mag_protocol::run_dir::{self, RunDir};
use mag_protocol::stats::Spread;
use mag_sim::eval::{EpisodeStats, Pooled, Trace, TrackingSummary};

use super::expert_folder;
use super::suite::Spec;
use crate::run_config::Algorithm;
use crate::summary::{ExpertSummary, RunSummary};
use crate::trace::read_trace;

/// One finished job.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub seed: u64,
    /// The tracking test of the policy (eqs. 12-14, Tables 2-4).
    pub test: Pooled,
    /// Its episodes, for the intervals of the claims.
    pub episodes: Vec<EpisodeStats>,
    /// Episode returns during training (Table 1; for the expert: of its test episodes, cut as
    /// training would cut them). NaN when a run was too short to finish an episode.
    pub reward: Spread,
    /// Fraction of training episodes that ended in a capture (NaN for the expert).
    pub training_capture_rate: f64,
    /// Training wall time (s); none for the expert.
    pub time_s: Option<f64>,
    /// (env steps, mean return of the recent training episodes).
    pub curve: Vec<(f64, f64)>,
    /// The run's `metrics.csv` (empty for the expert).
    pub metrics: Vec<MetricRow>,
    /// The run's periodic evaluations (`validation.csv`; empty without them).
    pub validation: Vec<crate::validation::Row>,
    /// The windowed mean return that ML-Agents plots (NaN for the expert).
    pub windowed: Windowed,
    /// The paper-style test: ten 2000-step simulations started near the target (none in
    /// summaries written before it existed).
    pub paper_style: Option<TrackingSummary>,
    /// The paper-style test's simulations (none without one).
    pub paper_episodes: Vec<EpisodeStats>,
    pub trace: Option<Trace>,
}

/// Env steps per window of [`Windowed`]: ML-Agents' `summary_freq` as its example configs set it.
pub const WINDOW_STEPS: f64 = 10_000.0;

/// The mean return of the training episodes that ended in each window of [`WINDOW_STEPS`] env
/// steps, the curve ML-Agents plots as "Cumulative Reward" (the paper's Figure 4).
#[derive(Debug, Clone, Copy)]
pub struct Windowed {
    /// Of the last window with a finished episode.
    pub last: f64,
    /// Of the best window.
    pub best: f64,
}

impl Windowed {
    const NONE: Windowed = Windowed { last: f64::NAN, best: f64::NAN };

    /// From the rows of `metrics.csv`: (env steps, episodes finished in all, mean return of
    /// the episodes finished since the row before).
    fn of(rows: &[(f64, f64, f64)]) -> Self {
        let mut windows: Vec<(f64, f64)> = Vec::new(); // (sum of returns, episodes) per window
        let mut before = 0.0;
        for &(steps, episodes, ret) in rows {
            let new = episodes - before;
            before = episodes;
            if new <= 0.0 || !ret.is_finite() {
                continue;
            }
            let k = ((steps - 1.0).max(0.0) / WINDOW_STEPS) as usize;
            if windows.len() <= k {
                windows.resize(k + 1, (0.0, 0.0));
            }
            windows[k].0 += ret * new;
            windows[k].1 += new;
        }
        let means: Vec<f64> = windows.iter().filter(|w| w.1 > 0.0).map(|w| w.0 / w.1).collect();
        match means.last() {
            None => Self::NONE,
            Some(&last) => Windowed { last, best: means.iter().copied().fold(f64::NEG_INFINITY, f64::max) },
        }
    }
}

/// The runs of one algorithm in one scene at one length, over seeds.
#[derive(Debug, Clone)]
pub struct Cell {
    pub algorithm: Algorithm,
    pub scene: String,
    pub steps: u64,
    /// MAG with memory (see [`super::suite::Spec::memory`]).
    pub memory: bool,
    pub outcomes: Vec<Outcome>,
    /// Seeds whose run has not finished.
    pub missing: Vec<u64>,
    /// Which of its runs' policies the cell reports.
    pub policy: Choice,
}

/// The policy a cell reports: each run's last, or the best of its periodic evaluations when
/// every run of the cell has one and they track closer over the seeds (mean d of the final
/// tracking test); the d of both are kept for the report to say so.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Choice {
    Last,
    Best {
        last_d: f64,
        best_d: f64,
    },
    /// Every run has a best policy, and the last ones track closer.
    LastOverBest {
        last_d: f64,
        best_d: f64,
    },
}

/// Everything the report shows.
#[derive(Debug, Clone)]
pub struct Results {
    /// Scene names, in suite order.
    pub scenes: Vec<String>,
    /// The scenes as given (built-in name or path), in the same order.
    pub given: Vec<String>,
    pub seeds: u64,
    pub cells: Vec<Cell>,
    /// Per scene, the expert's outcome per seed.
    pub expert: Vec<(String, Vec<Outcome>)>,
}

impl Results {
    /// The runs of the tables: without memory.
    pub fn cell(&self, a: Algorithm, scene: &str, steps: u64) -> Option<&Cell> {
        self.cells.iter().find(|c| c.algorithm == a && c.scene == scene && c.steps == steps && !c.memory)
    }

    /// MAG's runs with memory.
    pub fn memory_cell(&self, scene: &str, steps: u64) -> Option<&Cell> {
        self.cells.iter().find(|c| c.scene == scene && c.steps == steps && c.memory)
    }

    pub fn expert(&self, scene: &str) -> &[Outcome] {
        self.expert.iter().find(|(s, _)| s == scene).map_or(&[], |(_, o)| o.as_slice())
    }
}

pub fn collect(
    out: &Path,
    specs: &[Spec],
    scenes: &[(String, String)],
    seeds: u64,
) -> anyhow::Result<Results> {
    let mut cells: Vec<Cell> = Vec::new();
    // Per cell, per finished run, its best policy's outcome when it has one.
    let mut bests: Vec<Vec<Option<Outcome>>> = Vec::new();
    for s in specs {
        let idx = match cells.iter().position(|c| {
            c.algorithm == s.algorithm
                && c.scene == s.scene_name
                && c.steps == s.steps
                && c.memory == s.memory
        }) {
            Some(i) => i,
            None => {
                cells.push(Cell {
                    algorithm: s.algorithm,
                    scene: s.scene_name.clone(),
                    steps: s.steps,
                    memory: s.memory,
                    outcomes: Vec::new(),
                    missing: Vec::new(),
                    policy: Choice::Last,
                });
                bests.push(Vec::new());
                cells.len() - 1
            }
        };
        match read_run(&s.folder(out), s.seed)? {
            Some((last, best)) => {
                cells[idx].outcomes.push(last);
                bests[idx].push(best);
            }
            None => cells[idx].missing.push(s.seed),
        }
    }
    for (cell, best) in cells.iter_mut().zip(bests) {
        choose(cell, best);
    }
    let mut expert = Vec::new();
    for (_, name) in scenes {
        let mut v = Vec::new();
        for seed in 1..=seeds {
            if let Some(o) = read_outcome(&expert_folder(out, name, seed), seed, false)? {
                v.push(o);
            }
        }
        expert.push((name.clone(), v));
    }
    Ok(Results {
        scenes: scenes.iter().map(|(_, n)| n.clone()).collect(),
        given: scenes.iter().map(|(g, _)| g.clone()).collect(),
        seeds,
        cells,
        expert,
    })
}

/// Reports each run's best policy instead of its last when every run of the cell has one and
/// they track closer over the seeds.
fn choose(cell: &mut Cell, best: Vec<Option<Outcome>>) {
    let Some(best) = best.into_iter().collect::<Option<Vec<Outcome>>>().filter(|b| !b.is_empty()) else {
        return;
    };
    let d = |o: &[Outcome]| o.iter().map(|o| o.test.tracking.mean_distance).sum::<f64>() / o.len() as f64;
    let (last_d, best_d) = (d(&cell.outcomes), d(&best));
    if best_d < last_d {
        cell.outcomes = best;
        cell.policy = Choice::Best { last_d, best_d };
    } else {
        cell.policy = Choice::LastOverBest { last_d, best_d };
    }
}

/// A finished run's outcome with its last policy and, when it kept one, with its best.
fn read_run(dir: &Path, seed: u64) -> anyhow::Result<Option<(Outcome, Option<Outcome>)>> {
    let Some(last) = read_outcome(dir, seed, true)? else { return Ok(None) };
    let s: RunSummary = run_dir::read_json(&RunDir::new(dir).summary())?;
    let best = s.best.and_then(|b| {
        let tracking = b.tracking()?.clone();
        Some(Outcome {
            test: tracking.pooled,
            episodes: tracking.per_episode,
            paper_episodes: b.paper_style.as_ref().map_or_else(Vec::new, |p| p.per_episode.clone()),
            paper_style: b.paper_style.map(|p| p.pooled.tracking),
            // `trace.csv` is the last policy's first episode; the figures say so.
            ..last.clone()
        })
    });
    Ok(Some((last, best)))
}

fn read_outcome(dir: &Path, seed: u64, trained: bool) -> anyhow::Result<Option<Outcome>> {
    let files = RunDir::new(dir);
    let path = files.summary();
    if !path.exists() {
        return Ok(None);
    }
    let trace = read_trace(&files.trace())?;
    if !trained {
        let s: ExpertSummary = run_dir::read_json(&path)?;
        let test = s.evaluation.pooled;
        let reward = test.training_return;
        return Ok(Some(Outcome {
            seed,
            test,
            episodes: s.evaluation.per_episode,
            reward,
            training_capture_rate: f64::NAN,
            time_s: None,
            curve: Vec::new(),
            metrics: Vec::new(),
            validation: Vec::new(),
            windowed: Windowed::NONE,
            paper_episodes: s.paper_style.as_ref().map_or_else(Vec::new, |p| p.per_episode.clone()),
            paper_style: s.paper_style.map(|p| p.pooled.tracking),
            trace,
        }));
    }
    let s: RunSummary = run_dir::read_json(&path)?;
    let tracking = s.tracking().with_context(|| format!("{}: no tracking test", path.display()))?;
    let (test, episodes) = (tracking.pooled.clone(), tracking.per_episode.clone());
    let rows = read_metrics(&files.metrics())?;
    let t = s.training;
    Ok(Some(Outcome {
        seed,
        test,
        episodes,
        // A run too short to finish an episode has no reward statistics (its non-finite max
        // and min were written as null and read back as NaN): left out of the tables.
        reward: t.training_reward,
        training_capture_rate: t.training_capture_rate,
        time_s: Some(t.wall_time_s),
        curve: rows
            .iter()
            .filter(|r| r.episodic_return.is_finite())
            .map(|r| (r.env_steps, r.episodic_return))
            .collect(),
        windowed: Windowed::of(
            &rows.iter().map(|r| (r.env_steps, r.episodes, r.episodic_return)).collect::<Vec<_>>(),
        ),
        validation: match files.validation() {
            v if v.exists() => crate::validation::read(&v)?,
            _ => Vec::new(),
        },
        metrics: rows,
        paper_episodes: s.paper_style.as_ref().map_or_else(Vec::new, |p| p.per_episode.clone()),
        paper_style: s.paper_style.map(|p| p.pooled.tracking.clone()),
        trace,
    }))
}

/// A row of a run's `metrics.csv`, as far as the report reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricRow {
    pub env_steps: f64,
    /// Episodes finished in all.
    pub episodes: f64,
    /// Mean return and capture rate of the episodes finished since the row before (NaN when none).
    pub episodic_return: f64,
    pub capture_rate: f64,
    pub wall_time_s: f64,
}

/// Every row of a run's `metrics.csv`.
pub(crate) fn read_metrics(path: &Path) -> anyhow::Result<Vec<MetricRow>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let mut r = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let header = r.headers().with_context(|| format!("reading {}", path.display()))?.clone();
    let col = |name: &str| {
        header.iter().position(|h| h == name).with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (xs, es, ys) = (col("env_steps")?, col("episodes")?, col("episodic_return")?);
    let (cs, ws) = (col("capture_rate")?, col("wall_time_s")?);
    let mut rows = Vec::new();
    for (i, row) in r.records().enumerate() {
        let row = row.with_context(|| format!("{} line {}", path.display(), i + 2))?;
        let get = |k: usize| -> anyhow::Result<f64> {
            row.get(k)
                .and_then(|v| v.parse::<f64>().ok())
                .with_context(|| format!("{} line {}: column {k} is not a number", path.display(), i + 2))
        };
        rows.push(MetricRow {
            env_steps: get(xs)?,
            episodes: get(es)?,
            episodic_return: get(ys)?,
            capture_rate: get(cs)?,
            wall_time_s: get(ws)?,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_windowed_return_weights_each_row_by_its_new_episodes() {
        // Window 1 (steps 1..=10000): 2 episodes of mean 0.5, then 1 of -1 -> 0.0; window 2: a row
        // without new episodes, then 3 of 0.25; window 3 holds nothing.
        let rows = [
            (4096.0, 2.0, 0.5),
            (10_000.0, 3.0, -1.0),
            (12_288.0, 3.0, f64::NAN),
            (20_000.0, 6.0, 0.25),
            (24_576.0, 6.0, f64::NAN),
        ];
        let w = Windowed::of(&rows);
        assert_eq!((w.last, w.best), (0.25, 0.25));
        let w = Windowed::of(&rows[..2]);
        assert!(w.last.abs() < 1e-12 && w.best.abs() < 1e-12, "{w:?}");
        assert!(Windowed::of(&[(2048.0, 0.0, f64::NAN)]).last.is_nan());
    }
}
