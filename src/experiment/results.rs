//! What the finished jobs of a suite left in their folders, read back for the report: each
//! run's summary, its training curve (`metrics.csv`) and its first tracking episode (`trace.csv`).

use std::path::Path;

use anyhow::Context;
use mag_actor::eval::{Pooled, Trace};
use mag_protocol::run_dir::{self, RunDir};
use mag_protocol::stats::Spread;

use super::expert_folder;
use super::suite::Spec;
use crate::run_config::Algorithm;
use crate::summary::{ExpertSummary, RunSummary};

/// One finished job.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub seed: u64,
    /// The tracking test of the policy (eqs. 12-14, Tables 2-4).
    pub test: Pooled,
    /// Episode returns during training (Table 1; for the expert: of its test episodes, cut as
    /// training would cut them). NaN when a run was too short to finish an episode.
    pub reward: Spread,
    /// Fraction of training episodes that ended in a capture (NaN for the expert).
    pub training_capture_rate: f64,
    /// Training wall time (s); none for the expert.
    pub time_s: Option<f64>,
    /// (env steps, mean return of the recent training episodes).
    pub curve: Vec<(f64, f64)>,
    pub trace: Option<Trace>,
}

/// The runs of one algorithm in one scene at one length, over seeds.
#[derive(Debug, Clone)]
pub struct Cell {
    pub algorithm: Algorithm,
    pub scene: String,
    pub steps: u64,
    pub outcomes: Vec<Outcome>,
    /// Seeds whose run has not finished.
    pub missing: Vec<u64>,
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
    pub fn cell(&self, a: Algorithm, scene: &str, steps: u64) -> Option<&Cell> {
        self.cells.iter().find(|c| c.algorithm == a && c.scene == scene && c.steps == steps)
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
    for s in specs {
        let idx = match cells
            .iter()
            .position(|c| c.algorithm == s.algorithm && c.scene == s.scene_name && c.steps == s.steps)
        {
            Some(i) => i,
            None => {
                cells.push(Cell {
                    algorithm: s.algorithm,
                    scene: s.scene_name.clone(),
                    steps: s.steps,
                    outcomes: Vec::new(),
                    missing: Vec::new(),
                });
                cells.len() - 1
            }
        };
        match read_outcome(&s.folder(out), s.seed, true)? {
            Some(o) => cells[idx].outcomes.push(o),
            None => cells[idx].missing.push(s.seed),
        }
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
            reward,
            training_capture_rate: f64::NAN,
            time_s: None,
            curve: Vec::new(),
            trace,
        }));
    }
    let s: RunSummary = run_dir::read_json(&path)?;
    let test = s.tracking().with_context(|| format!("{}: no tracking test", path.display()))?.pooled.clone();
    let t = s.training;
    Ok(Some(Outcome {
        seed,
        test,
        // A run too short to finish an episode has no reward statistics (its non-finite max
        // and min were written as null and read back as NaN): left out of the tables.
        reward: t.training_reward,
        training_capture_rate: t.training_capture_rate,
        time_s: Some(t.wall_time_s),
        curve: read_curve(&files.metrics())?,
        trace,
    }))
}

/// (env_steps, episodic_return) of every row of a run's `metrics.csv` with a finished episode.
fn read_curve(path: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let mut r = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let header = r.headers().with_context(|| format!("reading {}", path.display()))?.clone();
    let col = |name: &str| {
        header.iter().position(|h| h == name).with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (xs, ys) = (col("env_steps")?, col("episodic_return")?);
    let mut curve = Vec::new();
    for (i, row) in r.records().enumerate() {
        let row = row.with_context(|| format!("{} line {}", path.display(), i + 2))?;
        let get = |k: usize| -> anyhow::Result<f64> {
            row.get(k)
                .and_then(|v| v.parse::<f64>().ok())
                .with_context(|| format!("{} line {}: column {k} is not a number", path.display(), i + 2))
        };
        let (x, y) = (get(xs)?, get(ys)?);
        if y.is_finite() {
            curve.push((x, y));
        }
    }
    Ok(curve)
}

/// The columns of `trace.csv`, which `mag eval --trace` extends.
pub const TRACE_COLUMNS: [&str; 6] = ["step", "auv_x", "auv_y", "target_x", "target_y", "distance"];

/// Step `i` (from 0) of `t` in the columns of [`TRACE_COLUMNS`].
pub fn trace_fields(t: &Trace, i: usize) -> [String; 6] {
    [
        (i + 1).to_string(),
        t.auv[i][0].to_string(),
        t.auv[i][1].to_string(),
        t.target[i][0].to_string(),
        t.target[i][1].to_string(),
        t.distance[i].to_string(),
    ]
}

pub fn write_trace(path: &Path, t: &Trace) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    w.write_record(TRACE_COLUMNS).with_context(|| format!("writing {}", path.display()))?;
    for i in 0..t.distance.len() {
        w.write_record(trace_fields(t, i)).with_context(|| format!("writing {}", path.display()))?;
    }
    w.flush().with_context(|| format!("writing {}", path.display()))
}

fn read_trace(path: &Path) -> anyhow::Result<Option<Trace>> {
    if !path.exists() {
        return Ok(None);
    }
    let mut r = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let mut t = Trace::default();
    for (i, row) in r.records().enumerate() {
        let line = i + 2;
        let row = row.with_context(|| format!("{} line {line}", path.display()))?;
        let f: Vec<f32> = row.iter().skip(1).map(|v| v.parse().unwrap_or(f32::NAN)).collect();
        anyhow::ensure!(
            f.len() == 5 && f.iter().all(|v| v.is_finite()),
            "{} line {line}: expected 5 finite numbers after the step",
            path.display()
        );
        t.auv.push([f[0], f[1]]);
        t.target.push([f[2], f[3]]);
        t.distance.push(f[4]);
    }
    Ok(Some(t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn traces_round_trip_and_a_damaged_line_is_named() {
        let dir = std::env::temp_dir().join(format!("mag-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = RunDir::new(&dir).trace();
        let t = Trace {
            auv: vec![[1.5, -2.25], [1.75, -2.0]],
            target: vec![[3.0, 4.0], [3.125, 4.5]],
            distance: vec![6.5, 6.75],
            ..Trace::default()
        };
        write_trace(&path, &t).unwrap();
        let back = read_trace(&path).unwrap().unwrap();
        assert_eq!((back.auv, back.target, back.distance), (t.auv, t.target, t.distance));
        std::fs::write(&path, "step,auv_x,auv_y,target_x,target_y,distance\n1,0,0,0,0,0\n2,0,x,0,0,0\n")
            .unwrap();
        let e = read_trace(&path).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("trace.csv"), "{e}");
        assert!(read_trace(&dir.join("absent.csv")).unwrap().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
