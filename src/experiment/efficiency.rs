//! The sample-efficiency table, the measure behind the paper's "MAG converges fastest": for every
//! algorithm and scene, the env steps and the training wall time at which a run first reached a
//! training capture rate of 0.5 and of 0.9, and a periodic evaluation's after-capture d within
//! 1.5 x the expert's.

use std::fmt::Write as _;

use super::results::{MetricRow, Outcome, Results, WINDOW_STEPS};
use super::suite::{ALGORITHMS, algorithm_label};

/// Capture rates a run is timed to.
const CAPTURE_LEVELS: [f64; 2] = [0.5, 0.9];
/// A periodic evaluation holds the target when its after-capture d is at most this many times
/// the expert's.
const HELD_RATIO: f64 = 1.5;

/// When a run first reached a level: env steps and training wall time (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reached {
    pub env_steps: f64,
    pub wall_s: f64,
}

/// One whole window of [`WINDOW_STEPS`] env steps of a run's training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Training episodes finished in the window.
    pub episodes: f64,
    /// Those of them that ended in a capture.
    pub captures: f64,
    /// The window's last row.
    pub end: Reached,
}

/// A run's training split into whole windows of [`WINDOW_STEPS`] env steps, the first left out:
/// before every environment has run for the step limit (1000 steps x at most 8 environments)
/// only episodes ended early, by a capture or a collision, can have finished.
pub fn windows(rows: &[MetricRow]) -> Vec<Window> {
    let mut windows: Vec<Window> = Vec::new();
    let mut before = 0.0;
    for r in rows {
        let k = ((r.env_steps - 1.0).max(0.0) / WINDOW_STEPS) as usize;
        let new = r.episodes - before;
        before = r.episodes;
        let end = Reached { env_steps: r.env_steps, wall_s: r.wall_time_s };
        if windows.len() <= k {
            windows.resize(k + 1, Window { episodes: 0.0, captures: 0.0, end });
        }
        let w = &mut windows[k];
        if new > 0.0 && r.capture_rate.is_finite() {
            w.episodes += new;
            w.captures += new * r.capture_rate;
        }
        w.end = end;
    }
    windows.into_iter().skip(1).collect()
}

/// The first of [`windows`] whose finished training episodes ended in a capture at least
/// `level` of the time, timed at the window's last row.
pub fn capture_reached(rows: &[MetricRow], level: f64) -> Option<Reached> {
    windows(rows).iter().find(|w| w.episodes >= 1.0 && w.captures / w.episodes >= level).map(|w| w.end)
}

/// The first periodic evaluation whose after-capture d was at most `bound` (m), timed by the
/// training row at its env steps.
pub fn held_reached(o: &Outcome, bound: f64) -> Option<Reached> {
    let v = o.validation.iter().find(|v| v.after_capture_d <= bound)?;
    let wall =
        o.metrics.iter().find(|r| r.env_steps >= v.env_steps as f64).map_or(f64::NAN, |r| r.wall_time_s);
    Some(Reached { env_steps: v.env_steps as f64, wall_s: wall })
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 { xs[n / 2] } else { (xs[n / 2 - 1] + xs[n / 2]) / 2.0 }
}

/// "3/5 seeds: 40 960 steps, 21 s" (medians over the seeds that reached it), or "not within N
/// steps".
fn cell(reached: &[Option<Reached>], steps: u64) -> String {
    let got: Vec<Reached> = reached.iter().flatten().copied().collect();
    if got.is_empty() {
        return format!("not within {steps} steps");
    }
    let s = median(got.iter().map(|r| r.env_steps).collect());
    let w = median(got.iter().map(|r| r.wall_s).collect());
    format!("{}/{}: {:.0} steps, {:.0} s", got.len(), reached.len(), s, w)
}

/// The capture-rate cells of a group of seeds' runs (one per level of [`CAPTURE_LEVELS`]), or
/// `None` when none of the runs finished an episode in a whole window.
pub fn capture_cells(runs: &[&[MetricRow]], steps: u64) -> Option<Vec<String>> {
    if !runs.iter().any(|rows| windows(rows).iter().any(|w| w.episodes >= 1.0)) {
        return None;
    }
    let at =
        |level: f64| cell(&runs.iter().map(|rows| capture_reached(rows, level)).collect::<Vec<_>>(), steps);
    Some(CAPTURE_LEVELS.iter().map(|&l| at(l)).collect())
}

/// A grid's sample-efficiency section: for each combination (its label, its run length in env
/// steps, each seed's training rows), when its seeds first reached the capture rates the suite's
/// table times. Empty when no run finished an episode in a whole window.
pub fn write_grid(w: &mut String, combinations: &[(String, u64, Vec<Vec<MetricRow>>)]) -> std::fmt::Result {
    let rows: Vec<(&str, Vec<String>)> = combinations
        .iter()
        .filter_map(|(label, steps, runs)| {
            let runs: Vec<&[MetricRow]> = runs.iter().map(Vec::as_slice).collect();
            let label = if label.is_empty() { "the config as it is" } else { label.as_str() };
            Some((label, capture_cells(&runs, *steps)?))
        })
        .collect();
    if rows.is_empty() {
        return Ok(());
    }
    writeln!(
        w,
        "\nSample efficiency: when each run first reached a training capture rate of 0.5 and of 0.9, counted \
         as the paper suite's table counts it (whole windows of {WINDOW_STEPS:.0} env steps from the second on): \
         seeds that reached it of all, then the median env steps and training wall time over those seeds.\n"
    )?;
    writeln!(w, "| combination | capture rate 0.5 | capture rate 0.9 |\n|---|---|---|")?;
    for (label, cells) in rows {
        writeln!(w, "| {label} | {} | {} |", cells[0], cells[1])?;
    }
    Ok(())
}

pub fn write(w: &mut String, r: &Results, long: u64) -> anyhow::Result<()> {
    writeln!(w, "## Sample efficiency ({long} steps)\n")?;
    writeln!(
        w,
        "When each run first reached a training capture rate of 0.5 and of 0.9 (the fraction of the training \
         episodes that ended in a capture, over whole windows of {WINDOW_STEPS:.0} env steps from the second on, since \
         in the first only episodes ended early by a capture or a collision can have finished) and a periodic \
         evaluation (`[eval]`: 5 episodes of 1000 steps from far starts on validation seeds) whose d after the \
         first capture was within {HELD_RATIO} x the expert's in the tracking test: seeds that reached it of \
         all, then the median env steps and training wall time over those seeds.\n"
    )?;
    writeln!(
        w,
        "| scene | algorithm | capture rate 0.5 | capture rate 0.9 | after-capture d within {HELD_RATIO} x the expert's |"
    )?;
    writeln!(w, "|---|---|---|---|---|")?;
    for s in &r.scenes {
        let expert_after = {
            let e: Vec<f64> = r
                .expert(s)
                .iter()
                .filter_map(|o| o.test.after_capture.as_ref().map(|a| a.mean_distance))
                .collect();
            e.iter().sum::<f64>() / e.len().max(1) as f64
        };
        for &a in &ALGORITHMS {
            let Some(c) = r.cell(a, s, long) else { continue };
            let runs: Vec<&[MetricRow]> = c.outcomes.iter().map(|o| o.metrics.as_slice()).collect();
            let levels = capture_cells(&runs, long)
                .unwrap_or_else(|| vec!["no training episode finished".into(); CAPTURE_LEVELS.len()]);
            let held = if c.outcomes.iter().all(|o| o.validation.is_empty()) {
                "no periodic evaluations".to_string()
            } else {
                let bound = HELD_RATIO * expert_after;
                cell(&c.outcomes.iter().map(|o| held_reached(o, bound)).collect::<Vec<_>>(), long)
            };
            writeln!(w, "| {s} | {} | {} | {} | {held} |", algorithm_label(a), levels[0], levels[1])?;
        }
    }
    writeln!(w)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(env_steps: f64, episodes: f64, capture_rate: f64) -> MetricRow {
        MetricRow { env_steps, episodes, episodic_return: 0.0, capture_rate, wall_time_s: env_steps / 1000.0 }
    }

    #[test]
    fn the_capture_rate_is_timed_at_the_first_window_that_reaches_it() {
        // Window 1 (left out): 4 episodes, 1 capture; window 2: 2 + 2 episodes, all but one
        // captured, timed at its last row.
        let rows = [
            row(4096.0, 4.0, 0.25),
            row(8192.0, 4.0, f64::NAN),
            row(12_288.0, 6.0, 1.0),
            row(16_384.0, 8.0, 0.5),
        ];
        assert_eq!(capture_reached(&rows, 0.5), Some(Reached { env_steps: 16_384.0, wall_s: 16.384 }));
        assert_eq!(capture_reached(&rows, 0.9), None, "3 of 4 in the second window");
        assert_eq!(capture_reached(&rows[..2], 0.5), None);
        assert_eq!(capture_reached(&[], 0.5), None);
        assert_eq!(capture_reached(&[row(4096.0, 4.0, 1.0)], 0.5), None, "the first window does not count");
    }

    #[test]
    fn a_grid_times_its_combinations_and_leaves_out_runs_without_episodes() {
        let reached = vec![row(10_000.0, 1.0, 0.0), row(20_000.0, 3.0, 1.0), row(30_000.0, 4.0, 1.0)];
        let never = vec![row(10_000.0, 1.0, 0.0), row(20_000.0, 3.0, 0.0)];
        let no_episodes = vec![row(10_000.0, 0.0, f64::NAN), row(20_000.0, 0.0, f64::NAN)];
        let mut w = String::new();
        write_grid(
            &mut w,
            &[
                ("lr = 1".into(), 30_000, vec![reached, never]),
                ("lr = 2".into(), 30_000, vec![no_episodes.clone()]),
            ],
        )
        .unwrap();
        assert!(w.contains("| lr = 1 | 1/2: 20000 steps, 20 s | 1/2: 20000 steps, 20 s |"), "{w}");
        assert!(!w.contains("lr = 2"), "runs that finished no episode have no row: {w}");
        let mut none = String::new();
        write_grid(&mut none, &[("lr = 2".into(), 30_000, vec![no_episodes])]).unwrap();
        assert!(none.is_empty(), "{none}");
    }

    #[test]
    fn a_cell_gives_the_seeds_that_reached_and_their_medians() {
        let r = |s: f64| Some(Reached { env_steps: s, wall_s: s / 100.0 });
        assert_eq!(cell(&[r(100.0), None, r(300.0)], 1000), "2/3: 200 steps, 2 s");
        assert_eq!(cell(&[None, None], 1000), "not within 1000 steps");
    }
}
