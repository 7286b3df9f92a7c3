//! `report.md`: Tables 1-4 with the paper's numbers beside them, the figures, the checks of the
//! paper's claims, and the departures from the paper. Cells are mean +- standard deviation over
//! the seeds that finished; a cell with unfinished seeds says how many are missing.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use mag_sim::eval::TrackingSummary;

use super::claims;
use super::efficiency;
use super::figures;
use super::paper;
use super::provenance;
use super::results::{Cell, Choice, Outcome, Results, WINDOW_STEPS};
use super::suite::{ALGORITHMS, SHORT_ALGORITHMS, Suite, algorithm_label};

use crate::run_config::Algorithm;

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

pub fn write(
    out: &Path,
    suite: Suite,
    r: &Results,
    invocations: &[provenance::Invocation],
) -> anyhow::Result<PathBuf> {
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
    writeln!(w, "{}", provenance::made_by(invocations))?;
    policies(w, r)?;

    claims::write(w, r, long, short)?;
    table1(w, r, long)?;
    table2(w, r, long)?;
    efficiency::write(w, r, long)?;
    tracking_table(w, r, long, true, &ALGORITHMS)?;
    tracking_table(w, r, short, false, &SHORT_ALGORITHMS)?;
    memory_table(w, r, long)?;
    beyond(w, out)?;
    writeln!(w, "## Figures\n")?;
    writeln!(
        w,
        "Reward curves plot the returns of the training episodes that ended in each stretch of the run. \
         Their start overstates the return: before every environment has run for the step limit (1000 \
         steps x the run's environments) only episodes ended early, by a capture or a collision, can \
         have finished. Test-episode figures show seed 1 of every algorithm (its last policy) and the expert on the same \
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

/// The results committed beside this suite's folder (`<parent>/*/grid.md` and `sweep.md`), each
/// linked with its first sentence: the grids and sweeps that measure levers and scenes the suite
/// does not.
fn beyond(w: &mut String, out: &Path) -> anyhow::Result<()> {
    let (Some(parent), Some(own)) = (out.parent(), out.file_name()) else { return Ok(()) };
    let Ok(entries) = std::fs::read_dir(parent) else { return Ok(()) };
    let mut found = Vec::new();
    for dir in entries.flatten().map(|e| e.path()).filter(|d| d.file_name() != Some(own)) {
        for name in ["grid.md", "sweep.md"] {
            let Ok(text) = std::fs::read_to_string(dir.join(name)) else { continue };
            let folder = dir.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
            found.push((format!("{folder}/{name}"), first_sentence(&text)));
        }
    }
    if found.is_empty() {
        return Ok(());
    }
    found.sort();
    writeln!(w, "## Beyond this suite\n")?;
    writeln!(w, "Committed beside this report, each made by the command it names:\n")?;
    for (file, sentence) in found {
        writeln!(w, "- [`{file}`](../{file}): {sentence}")?;
    }
    writeln!(w)?;
    Ok(())
}

/// The first sentence of a markdown file's first paragraph that is not a heading.
fn first_sentence(text: &str) -> String {
    let paragraph: Vec<&str> = text
        .lines()
        .skip_while(|l| l.trim().is_empty() || l.starts_with('#'))
        .take_while(|l| !l.trim().is_empty())
        .collect();
    let paragraph = paragraph.join(" ");
    match paragraph.find(". ") {
        Some(end) => paragraph[..=end].to_string(),
        None => paragraph,
    }
}

/// Which policy of its runs each cell reports (see [`Choice`]).
fn policies(w: &mut String, r: &Results) -> anyhow::Result<()> {
    let chosen: Vec<String> = r
        .cells
        .iter()
        .filter_map(|c| {
            let label = format!(
                "{}{} in {} at {} steps",
                algorithm_label(c.algorithm),
                if c.memory { " with memory" } else { "" },
                c.scene,
                c.steps
            );
            match c.policy {
                Choice::Last => None,
                Choice::Best { last_d, best_d } => {
                    Some(format!("| {label} | best | {last_d:.3} | {best_d:.3} |"))
                }
                Choice::LastOverBest { last_d, best_d } => {
                    Some(format!("| {label} | last | {last_d:.3} | {best_d:.3} |"))
                }
            }
        })
        .collect();
    if chosen.is_empty() {
        return Ok(());
    }
    writeln!(
        w,
        "Runs kept the best policy of their periodic evaluations (`[eval] every`; 5 episodes from far starts on \
         validation seeds apart from the test's, scored by d) beside their last. A cell reports the best \
         policies when they tracked closer over the cell's seeds in the final tracking test, and the last ones \
         otherwise; cells not listed have no best policy.\n\n| cell | reported | d, last policies (m) | d, best policies (m) |\n|---|---|---|---|"
    )?;
    for line in chosen {
        writeln!(w, "{line}")?;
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
         eq. 13. Paper-style: the paper's test, one continuous 2000-step simulation started {} behind the \
         target on its loop at its speed (`start = \"near\"`), run ten times from different starts and pooled; \
         the paper's own numbers follow the table.\n",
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
    fn the_results_beside_a_suite_are_linked_by_their_first_sentence() {
        let root = std::env::temp_dir().join(format!("mag-beyond-{}", std::process::id()));
        let out = root.join("paper");
        for (folder, file, text) in [
            ("paper", "grid.md", "# Not listed\n\nThe suite's own folder."),
            ("grid-a", "grid.md", "# Grid `a.toml`\n\nMAG with a lever. More of it.\n\n| table |"),
            ("scene-sweep", "sweep.md", "Expert over currents; yardstick scene1. Seeds..."),
            ("empty", "notes.txt", "not a result"),
        ] {
            std::fs::create_dir_all(root.join(folder)).unwrap();
            std::fs::write(root.join(folder).join(file), text).unwrap();
        }
        let mut w = String::new();
        beyond(&mut w, &out).unwrap();
        assert_eq!(
            w,
            "## Beyond this suite\n\nCommitted beside this report, each made by the command it names:\n\n\
             - [`grid-a/grid.md`](../grid-a/grid.md): MAG with a lever.\n\
             - [`scene-sweep/sweep.md`](../scene-sweep/sweep.md): Expert over currents; yardstick scene1.\n\n"
        );
        let mut none = String::new();
        beyond(&mut none, &root.join("empty/nothing")).unwrap();
        assert_eq!(none, "", "a folder with nothing beside it writes no section");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
