//! `report.md`: Tables 1-4 with the paper's numbers beside them, the figures, the checks of the
//! paper's claims, and the departures from the paper. Cells are mean +- standard deviation over
//! the seeds that finished; a cell with unfinished seeds says how many are missing.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use mag_sim::eval::TrackingSummary;

use super::figures;
use super::paper;
use super::results::{Cell, Outcome, Results, WINDOW_STEPS};
use super::suite::{ALGORITHMS, SHORT_ALGORITHMS, Suite, algorithm_label};

use crate::run_config::Algorithm;

/// Wall-clock time spent by the invocations that ran jobs, kept across resumptions.
const TIMING: &str = "timing.json";

/// d of MAG may be at most this many times the expert's for the report to call it as close
/// as the expert.
const D_RATIO_BAR: f64 = 1.25;

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = if xs.len() > 1 { xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (m, v.sqrt())
}

/// "m ± s" with `p` decimals, or "-" when there is nothing.
fn ms(xs: &[f64], p: usize) -> String {
    let xs: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if xs.is_empty() {
        return "-".into();
    }
    let (m, s) = mean_std(&xs);
    if xs.len() == 1 { format!("{m:.p$}") } else { format!("{m:.p$} ± {s:.p$}") }
}

fn of(o: &[Outcome], f: impl Fn(&Outcome) -> f64) -> Vec<f64> {
    o.iter().map(f).collect()
}

fn missing_note(c: Option<&Cell>) -> String {
    match c {
        Some(c) if !c.missing.is_empty() => {
            format!(" ({} of {} seeds missing)", c.missing.len(), c.missing.len() + c.outcomes.len())
        }
        _ => String::new(),
    }
}

fn outcomes(c: Option<&Cell>) -> &[Outcome] {
    c.map_or(&[], |c| c.outcomes.as_slice())
}

/// Mean over seeds of a per-run value, skipping non-finite ones (a run too short to finish an
/// episode has no reward); none when nothing is left.
fn mean_of(o: &[Outcome], f: impl Fn(&Outcome) -> f64) -> Option<f64> {
    let v: Vec<f64> = of(o, f).into_iter().filter(|v| v.is_finite()).collect();
    (!v.is_empty()).then(|| mean_std(&v).0)
}

/// After the first capture, MAG's d may be at most this many times the expert's, and its
/// fraction of steps within epsilon at least [`WITHIN_RATIO_BAR`] times the expert's.
const AFTER_D_RATIO_BAR: f64 = 1.15;
const WITHIN_RATIO_BAR: f64 = 0.75;

/// Collision violations per 2000-step simulation that MAG may make in scene 3 (the paper's: 1).
const CV_BAR: f64 = 1.0;

/// Which way a metric of a claim improves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Better {
    Lower,
    Higher,
}

/// The algorithms ordered best first by their values ("MAG 3.46 < GAIL 4.91", `=` between
/// equal values) and whether MAG leads. A tie for first place does not hold a claim that MAG
/// is best. None for fewer than two algorithms.
fn ranking(mut ranked: Vec<(Algorithm, f64)>, better: Better, digits: usize) -> Option<(String, bool)> {
    if ranked.len() < 2 {
        return None;
    }
    ranked.sort_by(|x, y| match better {
        Better::Lower => x.1.total_cmp(&y.1),
        Better::Higher => y.1.total_cmp(&x.1),
    });
    let held = ranked[0].0 == Algorithm::Mag && ranked[1].1 != ranked[0].1;
    let step = if better == Better::Lower { " < " } else { " > " };
    let mut order = String::new();
    for (i, (a, v)) in ranked.iter().enumerate() {
        if i > 0 {
            order.push_str(if *v == ranked[i - 1].1 { " = " } else { step });
        }
        let _ = write!(order, "{} {v:.digits$}", algorithm_label(*a));
    }
    Some((order, held))
}

fn verdict(held: bool) -> &'static str {
    if held { "held" } else { "**did not hold**" }
}

pub fn write(out: &Path, suite: Suite, r: &Results, invocation_s: f64) -> anyhow::Result<PathBuf> {
    let timing_path = out.join(TIMING);
    let mut timing: Vec<f64> = std::fs::read_to_string(&timing_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    if invocation_s > 1.0 {
        timing.push(invocation_s);
    }
    std::fs::write(&timing_path, serde_json::to_string(&timing)?)
        .with_context(|| format!("writing {}", timing_path.display()))?;
    let figs = figures::draw(out, r).context("drawing the figures")?;
    let len = suite.lengths();
    let (long, short) = (len.long, len.short);
    let mut md = String::new();
    let w = &mut md;
    writeln!(w, "# mag experiment --suite {}\n", suite.name())?;
    writeln!(
        w,
        "Every algorithm trained {long} env steps in every scene, and PPO, GAIL and MAG also {short} steps in \
         the first two scenes, over seeds 1..={}. Each trained policy and the expert took the Monte Carlo \
         tracking test: {} episodes x {} steps from random starts (test seed 1000 + run seed), nothing \
         ending the episode. Cells are mean ± standard deviation over seeds; the expert's row is the \
         reference. The paper's own numbers follow each table.\n",
        r.seeds, len.eval_episodes, len.eval_steps
    )?;
    let total = timing.iter().fold(0.0, |a, b| a + b);
    writeln!(
        w,
        "Wall-clock time of the suite: {:.0} s ({:.1} min) over {} invocation(s), on {} cores.\n",
        total,
        total / 60.0,
        timing.len(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    )?;

    checks(w, r, long, short)?;
    table1(w, r, long)?;
    table2(w, r, long)?;
    tracking_table(w, r, long, true, &ALGORITHMS)?;
    tracking_table(w, r, short, false, &SHORT_ALGORITHMS)?;
    memory_table(w, r, long)?;
    writeln!(w, "## Figures\n")?;
    writeln!(
        w,
        "Reward curves plot the returns of the training episodes that ended in each stretch of the run. \
         Their start overstates the return: before every environment has run for the step limit (1000 \
         steps x the run's environments) only episodes ended early, by a capture or a collision, can \
         have finished. Test-episode figures show seed 1 of every algorithm and the expert on the same \
         test episode.\n"
    )?;
    for (title, file) in &figs {
        writeln!(w, "### {title}\n\n![{title}]({file})\n")?;
    }
    write!(w, "{DEPARTURES}")?;
    writeln!(
        w,
        "- Demonstrations: {} expert tracking episodes (the expert keeps following the target after \
         reaching it, up to the training step limit of 1000 steps, since the test measures exactly that) \
         per scene and seed, recorded once into `demos/` (not committed) and shared by GAIL and MAG at \
         both lengths; the paper does not say how many it used.",
        suite.lengths().demo_episodes
    )?;
    let path = out.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

fn checks(w: &mut String, r: &Results, long: u64, short: u64) -> anyhow::Result<()> {
    writeln!(w, "## Which of the paper's claims held here\n")?;
    let d = |a: Algorithm, s: &str, steps: u64| {
        mean_of(outcomes(r.cell(a, s, steps)), |o| o.test.tracking.mean_distance)
    };
    let expert_d = |s: &str| mean_of(r.expert(s), |o| o.test.tracking.mean_distance);
    for s in r.scenes.iter().take(2) {
        if let (Some(m), Some(e)) = (d(Algorithm::Mag, s, long), expert_d(s)) {
            let ratio = m / e;
            writeln!(
                w,
                "- MAG's d in {s} at {long} steps is {m:.3} m, {ratio:.2} x the expert's {e:.3} m: {} the bar of {D_RATIO_BAR} x.",
                if ratio <= D_RATIO_BAR { "within" } else { "**not within**" }
            )?;
        }
    }
    let mag_and_expert = |steps: u64, s: &str, f: &dyn Fn(&Outcome) -> f64| {
        mean_of(outcomes(r.cell(Algorithm::Mag, s, steps)), f).zip(mean_of(r.expert(s), f))
    };
    let after_d = |o: &Outcome| after(o, |a| a.mean_distance);
    let after_within = |o: &Outcome| after(o, |a| a.within_epsilon);
    for steps in [long, short] {
        for s in r.scenes.iter().take(2) {
            if let Some((m, e)) = mag_and_expert(steps, s, &after_d) {
                writeln!(
                    w,
                    "- After the first capture, MAG's d in {s} at {steps} steps is {m:.3} m, {:.2} x the expert's \
                     {e:.3} m: {} the bar of {AFTER_D_RATIO_BAR} x.",
                    m / e,
                    if m / e <= AFTER_D_RATIO_BAR { "within" } else { "**not within**" }
                )?;
            }
            if let Some((m, e)) = mag_and_expert(steps, s, &after_within) {
                writeln!(
                    w,
                    "- After the first capture, MAG is within ε of the target in {s} at {steps} steps {:.0} % of \
                     the time, {:.2} x the expert's {:.0} %: {} the bar of {WITHIN_RATIO_BAR} x.",
                    100.0 * m,
                    m / e,
                    100.0 * e,
                    if m / e >= WITHIN_RATIO_BAR { "within" } else { "**not within**" }
                )?;
            }
        }
    }
    let paper_d = |o: &Outcome| paper(o, |p| p.mean_distance);
    for (k, s) in r.scenes.iter().take(2).enumerate() {
        if let Some((m, e)) = mag_and_expert(long, s, &paper_d) {
            let theirs = paper::tracking(Algorithm::Mag, k, true).map_or(f64::NAN, |v| v[0]);
            writeln!(
                w,
                "- Paper-style test, {s}, {long} steps: MAG's d is {m:.3} m, {:.2} x the expert's {e:.3} m ({} the \
                 bar of {AFTER_D_RATIO_BAR} x); the paper's MAG: {theirs} m.",
                m / e,
                if m / e <= AFTER_D_RATIO_BAR { "within" } else { "**not within**" }
            )?;
        }
    }
    if let Some(s3) = r.scenes.get(2) {
        let cv = |o: &Outcome| o.test.collisions_per_2000_steps();
        if let Some((m, e)) = mag_and_expert(long, s3, &cv) {
            writeln!(
                w,
                "- Collision violations per 2000-step simulation in {s3}: MAG {m:.2} ({} the bar of {CV_BAR}; the \
                 paper's MAG: 1), the expert {e:.2} ({}).",
                if m <= CV_BAR { "within" } else { "**above**" },
                if e == 0.0 { "none, as it should" } else { "**not none**" }
            )?;
        }
        let o = outcomes(r.cell(Algorithm::Mag, s3, long));
        if !o.is_empty() {
            let per: Vec<String> = o.iter().map(|o| o.test.tracking.collisions.to_string()).collect();
            let worst = o.iter().map(|o| o.test.tracking.collisions).max().unwrap_or(0);
            writeln!(
                w,
                "- MAG's collision violations in {s3} (per seed): {}; {} the bar of 0 or 1.",
                per.join(", "),
                if worst <= 1 { "within" } else { "**above**" }
            )?;
        }
    }
    for (steps, algs) in [(long, &ALGORITHMS[..]), (short, &SHORT_ALGORITHMS[..])] {
        for s in &r.scenes {
            let ranked = algs.iter().filter_map(|&a| d(a, s, steps).map(|v| (a, v))).collect();
            if let Some((order, held)) = ranking(ranked, Better::Lower, 2) {
                writeln!(
                    w,
                    "- Paper: MAG tracks closest ({s}, {steps} steps). Here, by d in m: {order}; the claim {}.",
                    verdict(held)
                )?;
            }
        }
    }
    // Section 4.3 on Table 1: "the average cumulative reward of MAG is higher than PPO, SAC, and
    // GAIL" in scene 1.
    if let Some(s) = r.scenes.first() {
        let ranked = ALGORITHMS
            .iter()
            .filter_map(|&a| mean_of(outcomes(r.cell(a, s, long)), |o| o.reward.mean).map(|v| (a, v)))
            .collect();
        if let Some((order, held)) = ranking(ranked, Better::Higher, 4) {
            writeln!(
                w,
                "- Paper: MAG's mean training reward is the highest ({s}). Here R_ave is {order}; the claim {}.",
                verdict(held)
            )?;
        }
    }
    // Section 4.3 on Table 2: "MAG needs to spend the most time training" (in that table SAC takes
    // longer in every scene).
    for s in r.scenes.iter().take(3) {
        let ranked = ALGORITHMS
            .iter()
            .filter_map(|&a| {
                mean_of(outcomes(r.cell(a, s, long)), |o| o.time_s.unwrap_or(f64::NAN)).map(|v| (a, v))
            })
            .collect();
        if let Some((order, held)) = ranking(ranked, Better::Higher, 1) {
            writeln!(
                w,
                "- Paper: MAG takes the longest to train ({s}; the paper's own Table 2 has SAC longer). Here, in s: \
                 {order}; the claim {}.",
                verdict(held)
            )?;
        }
    }
    // Table 2: MAG makes the fewest collision violations in scene 3 (PPO 4, SAC 4, GAIL 2, MAG 1).
    if let Some(s3) = r.scenes.get(2) {
        let ranked = ALGORITHMS
            .iter()
            .filter_map(|&a| {
                mean_of(outcomes(r.cell(a, s3, long)), |o| f64::from(o.test.tracking.collisions))
                    .map(|v| (a, v))
            })
            .collect();
        if let Some((order, held)) = ranking(ranked, Better::Lower, 2) {
            writeln!(
                w,
                "- Paper: MAG makes the fewest collision violations ({s3}). Here, per run: {order}; the claim {}.",
                verdict(held)
            )?;
        }
    }
    for s in r.scenes.iter().take(2) {
        let var = |a: Algorithm| mean_of(outcomes(r.cell(a, s, long)), |o| o.reward.var);
        if let (Some(m), Some(p), Some(q)) = (var(Algorithm::Mag), var(Algorithm::Ppo), var(Algorithm::Sac)) {
            let held = m < p && m < q;
            writeln!(
                w,
                "- Paper: MAG's training reward varies less than PPO's and SAC's ({s}). Here R_var is MAG {m:.4}, \
                 PPO {p:.4}, SAC {q:.4}; the claim {}.",
                verdict(held)
            )?;
        }
    }
    writeln!(w)?;
    Ok(())
}

fn table1(w: &mut String, r: &Results, long: u64) -> anyhow::Result<()> {
    writeln!(w, "## Table 1: reward during training ({long} steps)\n")?;
    writeln!(
        w,
        "Returns of the training episodes (eq. 11): max, min, mean and variance over every episode of a run, \
         then mean ± std over seeds. Expert: its test episodes cut as training cuts them. Windowed: the mean \
         return of the episodes that ended in each {:.0} env steps, the curve ML-Agents plots as its \
         cumulative reward (the paper's Figure 4), in the last window and the best. Under eq. 11 no return \
         exceeds 1: a capture in the first step scores +1 and ends the episode, every other step costs \
         0.001; the paper's R_max above 1 (PPO 1.0264, MAG 1.0031) cannot be an episode's return of eq. 11, \
         and its R_min of 0.81 for MAG means every training episode captured within about 190 steps, which \
         only starts near the target allow (the paper-style rows of Tables 3 and 4).\n",
        WINDOW_STEPS
    )?;
    for s in &r.scenes {
        writeln!(
            w,
            "**{s}**\n\n| | R_max | R_min | R_ave | R_var | windowed, last | windowed, best | training capture rate |\n|---|---|---|---|---|---|---|---|"
        )?;
        for &a in &ALGORITHMS {
            let c = r.cell(a, s, long);
            let o = outcomes(c);
            writeln!(
                w,
                "| {}{} | {} | {} | {} | {} | {} | {} | {} |",
                algorithm_label(a),
                missing_note(c),
                ms(&of(o, |o| o.reward.max), 4),
                ms(&of(o, |o| o.reward.min), 4),
                ms(&of(o, |o| o.reward.mean), 4),
                ms(&of(o, |o| o.reward.var), 4),
                ms(&of(o, |o| o.windowed.last), 4),
                ms(&of(o, |o| o.windowed.best), 4),
                ms(&of(o, |o| o.training_capture_rate), 3)
            )?;
        }
        let e = r.expert(s);
        writeln!(
            w,
            "| Expert | {} | {} | {} | {} | - | - | - |\n",
            ms(&of(e, |o| o.reward.max), 4),
            ms(&of(e, |o| o.reward.min), 4),
            ms(&of(e, |o| o.reward.mean), 4),
            ms(&of(e, |o| o.reward.var), 4)
        )?;
    }
    writeln!(
        w,
        "Paper, Table 1 (scenes 1 and 2):\n\n| | S1 R_max | S1 R_min | S1 R_ave | S1 R_var | S2 R_max | S2 R_min | S2 R_ave | S2 R_var |\n|---|---|---|---|---|---|---|---|---|"
    )?;
    for &a in &ALGORITHMS {
        let (p1, p2) = (paper::table1(a, 0).unwrap_or_default(), paper::table1(a, 1).unwrap_or_default());
        let cells: Vec<String> = p1.iter().chain(&p2).map(|v| format!("{v}")).collect();
        writeln!(w, "| {} | {} |", algorithm_label(a), cells.join(" | "))?;
    }
    writeln!(w)?;
    Ok(())
}

fn table2(w: &mut String, r: &Results, long: u64) -> anyhow::Result<()> {
    writeln!(w, "## Table 2: training time and collision violations ({long} steps)\n")?;
    writeln!(
        w,
        "Time: wall-clock seconds of the training loop of one run on one core (runs share the machine, \
         `--jobs` at a time), without the test (demonstrations are recorded before the runs). CV: obstacle contacts begun during the \
         tracking test, per run.\n"
    )?;
    let head: Vec<&str> = ALGORITHMS.iter().map(|a| algorithm_label(*a)).collect();
    writeln!(w, "| | scene | {} | Expert |\n|---|---|{}---|", head.join(" | "), "---|".repeat(head.len()))?;
    for s in &r.scenes {
        let cells: Vec<String> = ALGORITHMS
            .iter()
            .map(|&a| ms(&of(outcomes(r.cell(a, s, long)), |o| o.time_s.unwrap_or(f64::NAN)), 1))
            .collect();
        writeln!(w, "| Time (s) | {s} | {} | - |", cells.join(" | "))?;
    }
    for s in r.scenes.iter().skip(2) {
        let cells: Vec<String> = ALGORITHMS
            .iter()
            .map(|&a| ms(&of(outcomes(r.cell(a, s, long)), |o| f64::from(o.test.tracking.collisions)), 2))
            .collect();
        writeln!(
            w,
            "| CV | {s} | {} | {} |",
            cells.join(" | "),
            ms(&of(r.expert(s), |o| f64::from(o.test.tracking.collisions)), 2)
        )?;
    }
    writeln!(w, "\nPaper, Table 2:\n\n| | scene | PPO | SAC | GAIL | MAG |\n|---|---|---|---|---|---|")?;
    for k in 0..3 {
        let cells: Vec<String> =
            ALGORITHMS.iter().map(|&a| format!("{}", paper::table2_time(a, k).unwrap_or(f64::NAN))).collect();
        writeln!(w, "| Time (s) | scene {} | {} |", k + 1, cells.join(" | "))?;
    }
    let cv: Vec<String> = ALGORITHMS.iter().map(|&a| paper::table2_cv(a).to_string()).collect();
    writeln!(w, "| CV | scene 3 | {} |\n", cv.join(" | "))?;
    Ok(())
}

fn tracking_table(
    w: &mut String,
    r: &Results,
    steps: u64,
    long: bool,
    algs: &[Algorithm],
) -> anyhow::Result<()> {
    let n = if long { 3 } else { 4 };
    writeln!(w, "## Table {n}: tracking after {steps} training steps\n")?;
    writeln!(
        w,
        "d and Var_d (eqs. 13, 14) over all test steps; mean coordinates (m) of AUV (x_a, y_a) and target \
         (x_g, y_g). Capture rate: fraction of test episodes in which the AUV came within the capture distance. \
         After capture: the same over the steps from each episode's first capture on, the tracking without \
         the approach; steps to capture: mean over the episodes that captured; within ε: fraction of steps \
         within the capture distance; CV per 2000 steps: obstacle contacts begun per 2000 test steps, the N of \
         eq. 13. Paper-style: one continuous 2000-step simulation started {} behind the target on its loop at \
         its speed (`start = \"near\"`), as the paper's test, whose numbers follow the table.\n",
        near_distances(r)
    )?;
    let scenes: Vec<&String> =
        if long { r.scenes.iter().collect() } else { r.scenes.iter().take(2).collect() };
    for s in scenes {
        let head: Vec<&str> = algs.iter().map(|a| algorithm_label(*a)).collect();
        writeln!(
            w,
            "**{s}**\n\n| | {} | Expert |\n|---|{}---|",
            head.join(" | "),
            "---|".repeat(head.len())
        )?;
        let rows: [(&str, &Field); 20] = [
            ("d (m)", &|o| o.test.tracking.mean_distance),
            ("Var_d", &|o| o.test.tracking.var_distance),
            ("x_a", &|o| o.test.tracking.mean_auv[0]),
            ("y_a", &|o| o.test.tracking.mean_auv[1]),
            ("x_g", &|o| o.test.tracking.mean_target[0]),
            ("y_g", &|o| o.test.tracking.mean_target[1]),
            ("capture rate", &|o| o.test.capture_rate),
            ("within ε", &|o| o.test.tracking.within_epsilon),
            ("CV per 2000 steps", &|o| o.test.collisions_per_2000_steps()),
            ("steps to capture", &|o| o.test.steps_to_capture.as_ref().map_or(f64::NAN, |c| c.mean)),
            ("d after capture (m)", &|o| after(o, |t| t.mean_distance)),
            ("Var_d after capture", &|o| after(o, |t| t.var_distance)),
            ("within ε after capture", &|o| after(o, |t| t.within_epsilon)),
            ("paper-style d (m)", &|o| paper(o, |t| t.mean_distance)),
            ("paper-style Var_d", &|o| paper(o, |t| t.var_distance)),
            ("paper-style x_a", &|o| paper(o, |t| t.mean_auv[0])),
            ("paper-style y_a", &|o| paper(o, |t| t.mean_auv[1])),
            ("paper-style x_g", &|o| paper(o, |t| t.mean_target[0])),
            ("paper-style y_g", &|o| paper(o, |t| t.mean_target[1])),
            ("paper-style CV", &|o| paper(o, |t| f64::from(t.collisions))),
        ];
        for (name, f) in rows {
            let cells: Vec<String> =
                algs.iter().map(|&a| ms(&of(outcomes(r.cell(a, s, steps)), f), 3)).collect();
            writeln!(w, "| {name} | {} | {} |", cells.join(" | "), ms(&of(r.expert(s), f), 3))?;
        }
        let notes: Vec<String> =
            algs.iter().map(|&a| missing_note(r.cell(a, s, steps))).filter(|m| !m.is_empty()).collect();
        if !notes.is_empty() {
            writeln!(w, "\nUnfinished:{}", notes.join(","))?;
        }
        writeln!(w)?;
    }
    let palgs: Vec<Algorithm> = algs.iter().copied().filter(|a| *a != Algorithm::Sac).collect();
    writeln!(
        w,
        "Paper, Table {n}:\n\n| | {} | {} |\n|---|{}",
        palgs.iter().map(|a| format!("S1 {}", algorithm_label(*a))).collect::<Vec<_>>().join(" | "),
        palgs.iter().map(|a| format!("S2 {}", algorithm_label(*a))).collect::<Vec<_>>().join(" | "),
        "---|".repeat(2 * palgs.len())
    )?;
    for (k, name) in ["d", "Var_d", "x_a", "y_a", "x_g", "y_g"].iter().enumerate() {
        let mut cells = Vec::new();
        for sc in 0..2 {
            for &a in &palgs {
                cells.push(paper::tracking(a, sc, long).map_or("-".into(), |v| format!("{}", v[k])));
            }
        }
        writeln!(w, "| {name} | {} |", cells.join(" | "))?;
    }
    writeln!(w)?;
    Ok(())
}

/// One number of an outcome, for a table row.
type Field = dyn Fn(&Outcome) -> f64;

/// MAG with the paper's memory beside MAG without it, the configs otherwise the same.
fn memory_table(w: &mut String, r: &Results, long: u64) -> anyhow::Result<()> {
    if r.cells.iter().all(|c| !c.memory) {
        return Ok(());
    }
    writeln!(w, "## Memory: MAG with the paper's LSTM ({long} training steps)\n")?;
    writeln!(
        w,
        "MAG as in Table 3, and the same run config with the paper's memory (`[ppo.memory]` at its defaults: \
         memory 256 and sequence length 64, an LSTM of 128 units after the policy's hidden layers trained on \
         64-step sequences; the critic stays feed-forward). Rows as in Table 3; training time (s) as in \
         Table 2, each run on one core, but the two columns may come from different invocations of the suite \
         on a machine whose speed varies: `mag bench learner` measures the ratio of the updates in one run.\n"
    )?;
    for s in &r.scenes {
        writeln!(w, "**{s}**\n\n| | MAG | MAG with memory | Expert |\n|---|---|---|---|")?;
        let rows: [(&str, &Field, usize); 13] = [
            ("d (m)", &|o| o.test.tracking.mean_distance, 3),
            ("Var_d", &|o| o.test.tracking.var_distance, 3),
            ("capture rate", &|o| o.test.capture_rate, 3),
            ("within ε", &|o| o.test.tracking.within_epsilon, 3),
            ("CV per 2000 steps", &|o| o.test.collisions_per_2000_steps(), 3),
            ("steps to capture", &|o| o.test.steps_to_capture.as_ref().map_or(f64::NAN, |c| c.mean), 1),
            ("d after capture (m)", &|o| after(o, |t| t.mean_distance), 3),
            ("Var_d after capture", &|o| after(o, |t| t.var_distance), 3),
            ("within ε after capture", &|o| after(o, |t| t.within_epsilon), 3),
            ("paper-style d (m)", &|o| paper(o, |t| t.mean_distance), 3),
            ("paper-style Var_d", &|o| paper(o, |t| t.var_distance), 3),
            ("paper-style CV", &|o| paper(o, |t| f64::from(t.collisions)), 2),
            ("training time (s)", &|o| o.time_s.unwrap_or(f64::NAN), 1),
        ];
        let (without, with) = (r.cell(Algorithm::Mag, s, long), r.memory_cell(s, long));
        for (name, f, p) in rows {
            writeln!(
                w,
                "| {name} | {} | {} | {} |",
                ms(&of(outcomes(without), f), p),
                ms(&of(outcomes(with), f), p),
                ms(&of(r.expert(s), f), p)
            )?;
        }
        let notes: Vec<String> = [("MAG", without), ("MAG with memory", with)]
            .iter()
            .map(|(label, c)| (label, missing_note(*c)))
            .filter(|(_, m)| !m.is_empty())
            .map(|(label, m)| format!(" {label}{m}"))
            .collect();
        if !notes.is_empty() {
            writeln!(w, "\nUnfinished:{}", notes.join(","))?;
        }
        writeln!(w)?;
    }
    Ok(())
}

/// The scenes' `near_distance`: "3 m" when they share one, else per scene.
fn near_distances(r: &Results) -> String {
    let of = |given: &String| {
        mag_sim::scene::Scene::load(given).ok().and_then(|s| s.auv().ok().map(|c| c.episode.near_distance))
    };
    let d: Vec<Option<f64>> = r.given.iter().map(of).collect();
    let show = |d: &Option<f64>| d.map_or("?".into(), |d| format!("{d} m"));
    if d.windows(2).all(|w| w[0] == w[1]) {
        d.first().map_or("?".into(), show)
    } else {
        let each: Vec<String> = r.scenes.iter().zip(&d).map(|(s, d)| format!("{} in {s}", show(d))).collect();
        each.join(", ")
    }
}

/// A number of the steps after the first capture (NaN without a capture).
fn after(o: &Outcome, f: fn(&TrackingSummary) -> f64) -> f64 {
    o.test.after_capture.as_ref().map_or(f64::NAN, f)
}

/// A number of the paper-style test (NaN for a summary without one).
fn paper(o: &Outcome, f: fn(&TrackingSummary) -> f64) -> f64 {
    o.paper_style.as_ref().map_or(f64::NAN, f)
}

/// Where the departures from the paper are written (once, with their reasons).
const DEPARTURES: &str = "## Departures from the paper\n\n\
The simulator, the expert, the observation, the scenes' details, the training settings that differ from the \
paper (20 PPO passes per buffer, behavioural cloning beside GAIL, the termination-bias remedy, SAC's update \
frequency, feed-forward policies in Tables 1-4, the paper's memory in a section of its own) and how results are reported (mean ± std over seeds, one CPU core per run) differ from \
the paper as the project's docs/paper.md says, with the reasons and the figures behind them: \
[docs/paper.md, \"Where this differs from the paper, and why\"](../../docs/paper.md#where-this-differs-from-the-paper-and-why). \
Particular to this report:\n\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_claim_that_mag_is_best_holds_only_when_mag_leads_alone() {
        let (order, held) = ranking(
            vec![(Algorithm::Ppo, 2.0), (Algorithm::Mag, 1.0), (Algorithm::Gail, 3.0)],
            Better::Lower,
            2,
        )
        .unwrap();
        assert_eq!(order, "MAG 1.00 < PPO 2.00 < GAIL 3.00");
        assert!(held);
        let (order, held) =
            ranking(vec![(Algorithm::Mag, 1.0), (Algorithm::Gail, 1.0)], Better::Lower, 1).unwrap();
        assert_eq!(order, "MAG 1.0 = GAIL 1.0");
        assert!(!held, "a tie for first place");
        let (order, held) =
            ranking(vec![(Algorithm::Mag, -0.7), (Algorithm::Sac, -0.9)], Better::Higher, 1).unwrap();
        assert_eq!(order, "MAG -0.7 > SAC -0.9");
        assert!(held);
        let (_, held) =
            ranking(vec![(Algorithm::Mag, 0.5), (Algorithm::Sac, 0.9)], Better::Higher, 1).unwrap();
        assert!(!held);
        assert!(ranking(vec![(Algorithm::Mag, 1.0)], Better::Lower, 2).is_none());
    }
}
