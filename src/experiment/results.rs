//! What the finished jobs of a suite left in their folders, read back for the report: each
//! run's summary, its training curve (`metrics.csv`) and its first tracking episode (`trace.csv`).

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use mag_actor::eval::{Pooled, Spread, Trace};

use super::suite::Spec;
use super::{SUMMARY, TRACE, expert_folder};
use crate::run_config::Algorithm;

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
    let path = dir.join(SUMMARY);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not valid JSON", path.display()))?;
    let test: Pooled = serde_json::from_value(v["evaluation"]["pooled"].clone())
        .with_context(|| format!("{}: evaluation.pooled", path.display()))?;
    // A run too short to finish an episode has no reward statistics (its non-finite max and
    // min were written as null): NaN, left out of the tables.
    let reward = if trained {
        let r = &v["training_reward"];
        let stat = |k: &str| if r["max"].is_null() { f64::NAN } else { r[k].as_f64().unwrap_or(f64::NAN) };
        Spread { max: stat("max"), min: stat("min"), mean: stat("mean"), var: stat("var") }
    } else {
        test.training_return
    };
    let training_capture_rate =
        if trained { v["training_capture_rate"].as_f64().unwrap_or(f64::NAN) } else { f64::NAN };
    let num = |x: &serde_json::Value, what: &str| -> anyhow::Result<f64> {
        x.as_f64().with_context(|| format!("{}: {what} is missing or not a number", path.display()))
    };
    let time_s = if trained { Some(num(&v["wall_time_s"], "wall_time_s")?) } else { None };
    let curve = if trained { read_curve(&dir.join("metrics.csv"))? } else { Vec::new() };
    let trace = read_trace(&dir.join(TRACE))?;
    Ok(Some(Outcome { seed, test, reward, training_capture_rate, time_s, curve, trace }))
}

/// (env_steps, episode_return_mean) of every row of a run's `metrics.csv`.
fn read_curve(path: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(Vec::new()) };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (xs, ys) = (col("env_steps")?, col("episode_return_mean")?);
    let mut curve = Vec::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let get = |k: usize| -> anyhow::Result<f64> {
            f.get(k)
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
pub const TRACE_HEADER: &str = "step,auv_x,auv_y,target_x,target_y,distance";

/// Writes step `i` (from 0) of `t` in the columns of [`TRACE_HEADER`], without a line end.
pub fn write_trace_fields(w: &mut impl Write, t: &Trace, i: usize) -> std::io::Result<()> {
    write!(
        w,
        "{},{},{},{},{},{}",
        i + 1,
        t.auv[i][0],
        t.auv[i][1],
        t.target[i][0],
        t.target[i][1],
        t.distance[i]
    )
}

/// Creates `path` and writes `header` and then whatever `body` writes; errors name the file.
pub fn write_csv(
    path: &Path,
    header: &str,
    body: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "{header}")
        .and_then(|()| body(&mut w))
        .and_then(|()| w.flush())
        .with_context(|| format!("writing {}", path.display()))
}

pub fn write_trace(path: &Path, t: &Trace) -> anyhow::Result<()> {
    write_csv(path, TRACE_HEADER, |w| {
        for i in 0..t.distance.len() {
            write_trace_fields(w, t, i)?;
            writeln!(w)?;
        }
        Ok(())
    })
}

fn read_trace(path: &Path) -> anyhow::Result<Option<Trace>> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(None) };
    let mut t = Trace::default();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<f32> = line.split(',').skip(1).map(|v| v.parse().unwrap_or(f32::NAN)).collect();
        anyhow::ensure!(
            f.len() == 5 && f.iter().all(|v| v.is_finite()),
            "{} line {}: expected 5 finite numbers after the step",
            path.display(),
            i + 1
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
        let path = dir.join(TRACE);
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
        assert!(e.contains("line 3") && e.contains(TRACE), "{e}");
        assert!(read_trace(&dir.join("absent.csv")).unwrap().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
