//! The report's PNG figures, under `<out>/figures/`: reward during training (the paper's Figure
//! 4), distance over time (Figures 5 and 9), X and Y coordinates of AUV and target over time
//! (Figures 6-8, 10, 11) and top-down paths. Test-episode figures show the first test episode of
//! seed 1 of every algorithm and of the expert, which start from the same pose.

use std::path::Path;

use anyhow::Context;
use mag_sim::eval::Trace;
use mag_sim::scene::Scene;
use plotters::style::RGBColor;

use super::results::{Outcome, Results};
use super::suite::{ALGORITHMS, algorithm_label};
use crate::plot::{AUV, Series, TARGET, line_chart, line_grid, path_grid};
use crate::run_config::Algorithm;

/// Points of a training curve after averaging over seeds.
const CURVE_BINS: usize = 50;
/// Bins on each side of a point that its plotted value averages over: a bin holds only the few
/// episodes that ended in it, too few for a readable curve.
const CURVE_SMOOTHING: usize = 2;

fn color(a: Option<Algorithm>) -> RGBColor {
    match a {
        Some(Algorithm::Ppo) => RGBColor(31, 119, 180),
        Some(Algorithm::Sac) => RGBColor(255, 127, 14),
        Some(Algorithm::Gail) => RGBColor(44, 160, 44),
        Some(Algorithm::Mag) => RGBColor(214, 39, 40),
        None => RGBColor(80, 80, 80),
    }
}

/// The mean over seeds of the training curves, on `CURVE_BINS` equal bins of env steps, each
/// averaged with its `CURVE_SMOOTHING` neighbours on either side (weighted by their rows).
fn mean_curve(outcomes: &[Outcome], steps: u64) -> Vec<(f32, f32)> {
    let width = steps as f64 / CURVE_BINS as f64;
    let mut sum = vec![(0.0f64, 0u32); CURVE_BINS];
    for o in outcomes {
        for &(x, y) in &o.curve {
            let b = ((x / width) as usize).min(CURVE_BINS - 1);
            sum[b].0 += y;
            sum[b].1 += 1;
        }
    }
    (0..CURVE_BINS)
        .filter(|&b| sum[b].1 > 0)
        .map(|b| {
            let near = &sum[b.saturating_sub(CURVE_SMOOTHING)..(b + CURVE_SMOOTHING + 1).min(CURVE_BINS)];
            let (s, n) = near.iter().fold((0.0, 0u32), |(s, n), (bs, bn)| (s + bs, n + bn));
            (((b as f64 + 0.5) * width) as f32, (s / f64::from(n)) as f32)
        })
        .collect()
}

/// Seed 1's trace (or the first seed's) of a set of outcomes.
fn first_trace(o: &[Outcome]) -> Option<&Trace> {
    o.iter().min_by_key(|o| o.seed).and_then(|o| o.trace.as_ref())
}

/// Draws every figure; returns (title, path relative to `out`) in report order.
pub fn draw(out: &Path, r: &Results) -> anyhow::Result<Vec<(String, String)>> {
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut figs = Vec::new();
    let mut lengths: Vec<u64> = r.cells.iter().map(|c| c.steps).collect();
    lengths.sort_unstable_by(|a, b| b.cmp(a));
    lengths.dedup();
    let long = lengths.first().copied().unwrap_or(0);
    for s in &r.scenes {
        let series: Vec<Series> = ALGORITHMS
            .iter()
            .filter_map(|&a| r.cell(a, s, long).map(|c| (a, c)))
            .map(|(a, c)| Series {
                label: algorithm_label(a),
                color: color(Some(a)),
                points: mean_curve(&c.outcomes, long),
            })
            .collect();
        let file = format!("reward-{s}.png");
        line_chart(
            &dir.join(&file),
            &format!("Training reward, {s} (mean over seeds, smoothed over 10 % of the run)"),
            "env steps",
            "episode return",
            &series,
        )?;
        figs.push((format!("Figure 4: reward during training, {s}"), format!("figures/{file}")));
    }
    for &steps in &lengths {
        for (s, given) in r.scenes.iter().zip(&r.given) {
            let mut traces: Vec<(String, Option<Algorithm>, &Trace)> = ALGORITHMS
                .iter()
                .filter_map(|&a| {
                    r.cell(a, s, steps)
                        .and_then(|c| first_trace(&c.outcomes))
                        .map(|t| (algorithm_label(a).to_string(), Some(a), t))
                })
                .collect();
            if traces.is_empty() {
                continue;
            }
            if let Some(t) = first_trace(r.expert(s)) {
                traces.push(("Expert".into(), None, t));
            }
            let k = steps / 1000;
            let series: Vec<Series> = traces
                .iter()
                .map(|(label, a, t)| Series {
                    label,
                    color: color(*a),
                    points: t.distance.iter().enumerate().map(|(i, d)| (i as f32, *d)).collect(),
                })
                .collect();
            let file = format!("distance-{s}-{k}k.png");
            line_chart(
                &dir.join(&file),
                &format!("Distance AUV - target, {s}, {k}k training steps"),
                "test step",
                "distance (m)",
                &series,
            )?;
            figs.push((
                format!("Distance over time, {s}, {k}k steps (Figures 5, 9)"),
                format!("figures/{file}"),
            ));

            let mut panels = Vec::new();
            for (label, _, t) in &traces {
                for (axis, k) in [("X", 0usize), ("Y", 1)] {
                    let pts =
                        |p: &Vec<[f32; 2]>| p.iter().enumerate().map(|(i, v)| (i as f32, v[k])).collect();
                    panels.push((
                        format!("{label}: {axis}"),
                        vec![
                            Series { label: "AUV", color: AUV, points: pts(&t.auv) },
                            Series { label: "target", color: TARGET, points: pts(&t.target) },
                        ],
                    ));
                }
            }
            let file = format!("coordinates-{s}-{k}k.png");
            line_grid(&dir.join(&file), 2, "test step", "m", &panels)?;
            figs.push((
                format!("X and Y of AUV and target, {s}, {k}k steps (Figures 6-8, 10, 11)"),
                format!("figures/{file}"),
            ));

            let scene = Scene::load(given).ok();
            if let Some(cfg) = scene.as_ref().and_then(|sc| sc.auv().ok()) {
                let panels: Vec<(String, &Trace)> = traces.iter().map(|(l, _, t)| (l.clone(), *t)).collect();
                let file = format!("paths-{s}-{k}k.png");
                path_grid(&dir.join(&file), cfg, 3, &panels)?;
                figs.push((format!("Top-down paths, {s}, {k}k steps"), format!("figures/{file}")));
            }
        }
    }
    Ok(figs)
}
