//! A grid's learning curves, for runs long enough that the final test alone says little of how
//! they got there: per combination, the training capture rate over whole windows of env steps
//! (as the sample-efficiency table counts it) and the periodic evaluations' capture rate and
//! after-capture d, one line per seed, drawn in `<out>/curves-<combination>.png`; every point in
//! `<out>/curves.csv` (`combination,seed,series,env_steps,value`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::style::RGBColor;

use super::efficiency::windows;
use super::results::read_metrics;
use crate::plot::{Series, line_grid};

/// One run of a grid, where its files are.
pub struct CurveRun {
    pub combination: usize,
    /// The combination's settings, as the grid's tables show them.
    pub label: String,
    pub seed: u64,
    pub folder: PathBuf,
}

/// The series a curve can be: name in `curves.csv`, and the panel it is drawn in.
const SERIES: [(&str, &str); 3] = [
    ("training_capture_rate", "training capture rate"),
    ("validation_capture_rate", "evaluations' capture rate"),
    ("validation_after_capture_d_m", "evaluations' d after capture (m)"),
];

const SEED_COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// A run's (env steps, value) points, one list per entry of [`SERIES`] (finite values only).
type Points = [Vec<(f64, f64)>; 3];

/// A combination's label and each of its seeds' points.
struct Combination<'a> {
    label: &'a str,
    seeds: Vec<(u64, Points)>,
}

fn points(run: &CurveRun) -> anyhow::Result<Points> {
    let metrics = read_metrics(&run.folder.join("metrics.csv"))?;
    let training = windows(&metrics)
        .iter()
        .filter(|w| w.episodes >= 1.0)
        .map(|w| (w.end.env_steps, w.captures / w.episodes))
        .collect();
    let validation_file = run.folder.join("validation.csv");
    let checks =
        if validation_file.exists() { crate::validation::read(&validation_file)? } else { Vec::new() };
    let of = |f: fn(&crate::validation::Row) -> f64| {
        checks.iter().map(|c| (c.env_steps as f64, f(c))).filter(|p| p.1.is_finite()).collect()
    };
    Ok([training, of(|c| c.capture_rate), of(|c| c.after_capture_d)])
}

/// Writes `curves.csv` and one figure per combination with any point; returns the figures.
pub fn write(out: &Path, runs: &[CurveRun]) -> anyhow::Result<Vec<PathBuf>> {
    let mut csv = csv::Writer::from_path(out.join("curves.csv")).context("writing curves.csv")?;
    csv.write_record(["combination", "seed", "series", "env_steps", "value"])?;
    let mut by_combination: BTreeMap<usize, Combination> = BTreeMap::new();
    for run in runs.iter().filter(|r| r.folder.join("metrics.csv").exists()) {
        let p = points(run).with_context(|| format!("curves of {}", run.folder.display()))?;
        for ((name, _), series) in SERIES.iter().zip(&p) {
            for (x, y) in series {
                csv.write_record([
                    &run.combination.to_string(),
                    &run.seed.to_string(),
                    *name,
                    &x.to_string(),
                    &y.to_string(),
                ])?;
            }
        }
        by_combination
            .entry(run.combination)
            .or_insert_with(|| Combination { label: &run.label, seeds: Vec::new() })
            .seeds
            .push((run.seed, p));
    }
    csv.flush()?;
    let mut figures = Vec::new();
    for (combination, Combination { label, seeds }) in by_combination {
        let labels: Vec<String> = seeds.iter().map(|(seed, _)| format!("seed {seed}")).collect();
        let panels: Vec<(String, Vec<Series>)> = SERIES
            .iter()
            .enumerate()
            .map(|(i, (_, title))| {
                let lines = seeds
                    .iter()
                    .zip(&labels)
                    .enumerate()
                    .map(|(k, ((_, p), seed_label))| Series {
                        label: seed_label,
                        color: SEED_COLORS[k % SEED_COLORS.len()],
                        points: p[i].iter().map(|&(x, y)| (x as f32, y as f32)).collect(),
                    })
                    .collect();
                (format!("{title}: {label}"), lines)
            })
            .collect();
        if panels.iter().all(|(_, lines)| lines.iter().all(|s| s.points.is_empty())) {
            continue;
        }
        let path = out.join(format!("curves-{combination:03}.png"));
        line_grid(&path, SERIES.len(), "env steps", "", &panels)?;
        figures.push(path);
    }
    Ok(figures)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curves_hold_every_window_and_evaluation_and_a_run_without_files_is_skipped() {
        let out = std::env::temp_dir().join(format!("mag-curves-{}", std::process::id()));
        let run = out.join("runs/000-seed1");
        std::fs::create_dir_all(&run).unwrap();
        let mut metrics = String::from("env_steps,episodes,episodic_return,capture_rate,wall_time_s\n");
        for k in 1..=4 {
            // Two episodes per 10 000-step window, one captured in the third window only.
            let rate = if k == 3 { 0.5 } else { 0.0 };
            metrics.push_str(&format!("{},{},0,{rate},{k}\n", k * 10_000, 2 * k));
        }
        std::fs::write(run.join("metrics.csv"), metrics).unwrap();
        std::fs::write(
            run.join("validation.csv"),
            "updates,env_steps,score,capture_rate,after_capture_d,best\n1,20000,-5,0.5,2.5,1\n2,40000,-9,0,NaN,0\n",
        )
        .unwrap();
        let runs = [
            CurveRun { combination: 0, label: "scene = \"scene1\"".into(), seed: 1, folder: run },
            CurveRun { combination: 1, label: "x".into(), seed: 1, folder: out.join("runs/001-seed1") },
        ];
        let figures = write(&out, &runs).unwrap();
        assert_eq!(figures, [out.join("curves-000.png")]);
        assert!(figures[0].exists());
        let text = std::fs::read_to_string(out.join("curves.csv")).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines,
            [
                "combination,seed,series,env_steps,value",
                "0,1,training_capture_rate,20000,0",
                "0,1,training_capture_rate,30000,0.5",
                "0,1,training_capture_rate,40000,0",
                "0,1,validation_capture_rate,20000,0.5",
                "0,1,validation_capture_rate,40000,0",
                "0,1,validation_after_capture_d_m,20000,2.5",
            ]
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
}
