//! PNG figures: coordinates over time (the paper's Figures 6-8), distance over time (Figures 5
//! and 9) and a top-down view of both paths.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mag_sim::config::SceneConfig;
use mag_sim::eval::Trace;
use plotters::prelude::*;

const SIZE: (u32, u32) = (900, 500);

/// One named series of (x, y) points.
pub struct Series<'a> {
    pub label: &'a str,
    pub color: RGBColor,
    pub points: Vec<(f32, f32)>,
}

/// A line chart of several series.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    draw_lines(&root, title, x_label, y_label, series, 22)?;
    root.present()?;
    Ok(())
}

/// A grid of line charts, `cols` wide, one per panel (title, series).
pub fn line_grid(
    path: &Path,
    cols: usize,
    x_label: &str,
    y_label: &str,
    panels: &[(String, Vec<Series>)],
) -> anyhow::Result<()> {
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (520 * cols as u32, 300 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    for (area, (title, series)) in root.split_evenly((rows, cols)).iter().zip(panels) {
        draw_lines(area, title, x_label, y_label, series, 16)?;
    }
    root.present()?;
    Ok(())
}

fn draw_lines<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    font: u32,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for p in series.iter().flat_map(|s| &s.points) {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-3);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", font))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1.max(x0 + 1e-3), (y0 - pad)..(y1 + pad))?;
    chart.configure_mesh().x_desc(x_label).y_desc(y_label).x_label_formatter(&tick).draw()?;
    for s in series {
        let color = s.color;
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), color.stroke_width(2)))?
            .label(s.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    Ok(())
}

/// An axis tick: thousands as "250k" (env steps would otherwise run into each other), other
/// values to three decimals without trailing zeros.
fn tick(v: &f32) -> String {
    if v.abs() >= 10_000.0 {
        format!("{:.0}k", v / 1000.0)
    } else {
        format!("{}", (v * 1000.0).round() / 1000.0)
    }
}

pub const AUV: RGBColor = RGBColor(31, 119, 180);
pub const TARGET: RGBColor = RGBColor(214, 39, 40);

/// Figures of one tracking episode: `x.png`, `y.png`, `distance.png`, `path.png`.
pub fn episode_figures(
    dir: &Path,
    scene: &SceneConfig,
    trace: &Trace,
    policy: &str,
) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = Vec::new();
    let steps = |f: &dyn Fn(usize) -> f32| -> Vec<(f32, f32)> {
        (0..trace.distance.len()).map(|i| (i as f32, f(i))).collect()
    };
    for (k, axis) in ["x", "y"].iter().enumerate() {
        let path = dir.join(format!("{axis}.png"));
        line_chart(
            &path,
            &format!("{} coordinate, {} in {}", axis.to_uppercase(), policy, scene.name),
            "step",
            &format!("{axis} (m)"),
            &[
                Series { label: "AUV", color: AUV, points: steps(&|i| trace.auv[i][k]) },
                Series { label: "target", color: TARGET, points: steps(&|i| trace.target[i][k]) },
            ],
        )
        .with_context(|| format!("drawing {}", path.display()))?;
        written.push(path);
    }
    let path = dir.join("distance.png");
    line_chart(
        &path,
        &format!("Distance AUV - target, {} in {}", policy, scene.name),
        "step",
        "distance (m)",
        &[Series { label: "distance", color: AUV, points: steps(&|i| trace.distance[i]) }],
    )
    .with_context(|| format!("drawing {}", path.display()))?;
    written.push(path);
    let path = dir.join("path.png");
    top_down(&path, scene, trace, policy).with_context(|| format!("drawing {}", path.display()))?;
    written.push(path);
    Ok(written)
}

fn top_down(path: &Path, scene: &SceneConfig, trace: &Trace, policy: &str) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (700, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    draw_paths(&root, scene, trace, &format!("Paths, {} in {}", policy, scene.name), 22)?;
    root.present()?;
    Ok(())
}

/// A grid of top-down views, `cols` wide, one per (title, trace).
pub fn path_grid(
    path: &Path,
    scene: &SceneConfig,
    cols: usize,
    panels: &[(String, &Trace)],
) -> anyhow::Result<()> {
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (420 * cols as u32, 420 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    for (area, (title, trace)) in root.split_evenly((rows, cols)).iter().zip(panels) {
        draw_paths(area, scene, trace, title, 16)?;
    }
    root.present()?;
    Ok(())
}

fn draw_paths<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    scene: &SceneConfig,
    trace: &Trace,
    title: &str,
    font: u32,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let half = (scene.pool.size / 2.0) as f32;
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", font))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(46)
        .build_cartesian_2d(-half..half, -half..half)?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw()?;
    for o in &scene.obstacles {
        let n = 48;
        let ring: Vec<(f32, f32)> = (0..=n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                ((o.x + o.radius * a.cos()) as f32, (o.y + o.radius * a.sin()) as f32)
            })
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(ring, BLACK.mix(0.4).filled())))?;
    }
    for (label, color, pts) in [("AUV", AUV, &trace.auv), ("target", TARGET, &trace.target)] {
        chart
            .draw_series(LineSeries::new(pts.iter().map(|p| (p[0], p[1])), color.stroke_width(2)))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        if let Some(p) = pts.first() {
            chart.draw_series(std::iter::once(Circle::new((p[0], p[1]), 5, color.filled())))?;
        }
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    Ok(())
}
