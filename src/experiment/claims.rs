//! "Which of the paper's claims held here": every claim of the paper the suite can check, as a
//! comparison with its 95 % interval ([`interval`]: bootstrap over seeds and test episodes) and
//! a verdict: held, did not hold, or not separated when the interval holds the bar, so that an
//! order of means is never read as a result when it is within the noise.

use std::fmt::Write as _;

use mag_sim::eval::EpisodeStats;

use super::interval::{self, Interval, Sample, Side};
use super::paper;
use super::results::{Outcome, Results};
use super::suite::{ALGORITHMS, SHORT_ALGORITHMS, algorithm_label};
use crate::run_config::Algorithm;

/// MAG's d may be at most this many times the expert's for the report to call it as close as
/// the expert.
const D_RATIO_BAR: f64 = 1.25;
/// After the first capture, MAG's d may be at most this many times the expert's, no seed above
/// [`AFTER_D_SEED_BAR`] times, and its fraction of steps within epsilon at least
/// [`WITHIN_RATIO_BAR`] times the expert's.
const AFTER_D_RATIO_BAR: f64 = 1.15;
const AFTER_D_SEED_BAR: f64 = 1.5;
const WITHIN_RATIO_BAR: f64 = 0.75;
/// MAG's paper-style d may be at most the expert's.
const PAPER_D_RATIO_BAR: f64 = 1.0;
/// Collision violations per 2000-step simulation that MAG may make in scene 3 (the paper's: 1).
const CV_BAR: f64 = 1.0;

/// Which way a metric of a claim improves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Better {
    Lower,
    Higher,
}

/// The outcome of a claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Held,
    NotHeld,
    /// The interval holds the bar.
    NotSeparated,
}

impl Verdict {
    /// Of an interval against a bar that the claim wants beaten in the direction `better`.
    fn of(side: Side, better: Better) -> Self {
        match (side, better) {
            (Side::Across, _) => Verdict::NotSeparated,
            (Side::Below, Better::Lower) | (Side::Above, Better::Higher) => Verdict::Held,
            _ => Verdict::NotHeld,
        }
    }

    fn text(self) -> &'static str {
        match self {
            Verdict::Held => "held",
            Verdict::NotHeld => "**did not hold**",
            Verdict::NotSeparated => "*not separated* (the interval holds the bar)",
        }
    }
}

/// A value of every test episode of every seed (NaN values are left out by the bootstrap).
fn episodes(o: &[Outcome], f: impl Fn(&EpisodeStats) -> f64) -> Sample {
    o.iter().map(|o| o.episodes.iter().map(&f).collect()).collect()
}

/// The same over the paper-style simulations.
fn paper_episodes(o: &[Outcome], f: impl Fn(&EpisodeStats) -> f64) -> Sample {
    o.iter().map(|o| o.paper_episodes.iter().map(&f).collect()).collect()
}

/// A value known once per run.
fn runs(o: &[Outcome], f: impl Fn(&Outcome) -> f64) -> Sample {
    o.iter().map(|o| vec![f(o)]).collect()
}

fn d(e: &EpisodeStats) -> f64 {
    e.tracking.mean_distance
}

fn after_d(e: &EpisodeStats) -> f64 {
    e.after_capture.as_ref().map_or(f64::NAN, |a| a.mean_distance)
}

fn after_within(e: &EpisodeStats) -> f64 {
    e.after_capture.as_ref().map_or(f64::NAN, |a| a.within_epsilon)
}

/// Collisions begun per 2000 steps of an episode.
fn cv(e: &EpisodeStats, steps: u32) -> f64 {
    f64::from(e.tracking.collisions) * 2000.0 / f64::from(steps.max(1))
}

/// The algorithms ordered best first by their values ("MAG 3.46 < GAIL 4.91", `=` between
/// equal values) and whether MAG leads alone. None for fewer than two algorithms.
pub fn ranking(mut ranked: Vec<(Algorithm, f64)>, better: Better, digits: usize) -> Option<(String, bool)> {
    if ranked.len() < 2 {
        return None;
    }
    ranked.sort_by(|x, y| match better {
        Better::Lower => x.1.total_cmp(&y.1),
        Better::Higher => y.1.total_cmp(&x.1),
    });
    let leads = ranked[0].0 == Algorithm::Mag && ranked[1].1 != ranked[0].1;
    let step = if better == Better::Lower { " < " } else { " > " };
    let mut order = String::new();
    for (i, (a, v)) in ranked.iter().enumerate() {
        if i > 0 {
            order.push_str(if *v == ranked[i - 1].1 { " = " } else { step });
        }
        let _ = write!(order, "{} {v:.digits$}", algorithm_label(*a));
    }
    Some((order, leads))
}

/// MAG against every other algorithm: the order of the means, each difference MAG - other with
/// its interval, and the verdict: held when MAG is better than every other with 95 %
/// confidence, did not hold when another is better than MAG with 95 % confidence (or MAG is
/// missing), not separated otherwise.
pub fn mag_best(cells: &[(Algorithm, Sample)], better: Better, digits: usize) -> Option<(String, Verdict)> {
    let mag = &cells.iter().find(|(a, _)| *a == Algorithm::Mag)?.1;
    let means: Vec<(Algorithm, f64)> =
        cells.iter().filter_map(|(a, s)| interval::mean(s).map(|m| (*a, m.estimate))).collect();
    let (order, _) = ranking(means, better, digits)?;
    let mut verdicts = Vec::new();
    let mut parts = Vec::new();
    for (a, s) in cells.iter().filter(|(a, _)| *a != Algorithm::Mag) {
        let Some(diff) = interval::difference(mag, s) else { continue };
        parts.push(format!("MAG − {} {}", algorithm_label(*a), diff.show(digits)));
        verdicts.push(Verdict::of(diff.side(0.0), better));
    }
    if verdicts.is_empty() {
        return None;
    }
    let verdict = if verdicts.contains(&Verdict::NotHeld) {
        Verdict::NotHeld
    } else if verdicts.iter().all(|v| *v == Verdict::Held) {
        Verdict::Held
    } else {
        Verdict::NotSeparated
    };
    Some((format!("{order}; {}", parts.join(", ")), verdict))
}

/// "1.10 x [0.95, 1.31]" of a ratio interval.
fn times(i: &Interval) -> String {
    format!("{:.2} x [{:.2}, {:.2}]", i.estimate, i.lo, i.hi)
}

/// The tracking test's length, for collisions per 2000 steps.
fn test_steps(o: &[Outcome]) -> u32 {
    o.first().map_or(2000, |o| (o.test.steps / o.episodes.len().max(1) as u64) as u32)
}

pub fn write(w: &mut String, r: &Results, long: u64, short: u64) -> anyhow::Result<()> {
    writeln!(w, "## Which of the paper's claims held here\n")?;
    writeln!(
        w,
        "Each comparison gives its estimate and, in brackets, its 95 % interval from a bootstrap over seeds and \
         test episodes (10 000 resamples: the seeds of each cell drawn with replacement, then each drawn seed's \
         episodes). A claim held when the interval clears its bar, did not hold when it lies wholly on the \
         wrong side, and is not separated when it holds the bar.\n"
    )?;
    let cell =
        |a: Algorithm, s: &str, steps: u64| r.cell(a, s, steps).map_or(&[][..], |c| c.outcomes.as_slice());
    let vs_expert = |w: &mut String,
                     what: &str,
                     s: &str,
                     steps: u64,
                     f: &dyn Fn(&[Outcome]) -> Sample,
                     bar: f64,
                     better: Better|
     -> anyhow::Result<Option<Verdict>> {
        let (m, e) = (f(cell(Algorithm::Mag, s, steps)), f(r.expert(s)));
        let (Some(ratio), Some(mm), Some(em)) =
            (interval::ratio(&m, &e), interval::mean(&m), interval::mean(&e))
        else {
            return Ok(None);
        };
        let v = Verdict::of(ratio.side(bar), better);
        writeln!(
            w,
            "- {what}, {s}, {steps} steps: MAG {:.3}, the expert {:.3}, ratio {} against the bar of {bar} x: {}.",
            mm.estimate,
            em.estimate,
            times(&ratio),
            v.text()
        )?;
        Ok(Some(v))
    };
    for s in r.scenes.iter().take(2) {
        vs_expert(w, "d of the tracking test (m)", s, long, &|o| episodes(o, d), D_RATIO_BAR, Better::Lower)?;
    }
    for steps in [long, short] {
        for s in r.scenes.iter().take(2) {
            vs_expert(
                w,
                "d after the first capture (m)",
                s,
                steps,
                &|o| episodes(o, after_d),
                AFTER_D_RATIO_BAR,
                Better::Lower,
            )?;
            worst_seed(w, r, s, steps)?;
            vs_expert(
                w,
                "fraction of steps within ε after the first capture",
                s,
                steps,
                &|o| episodes(o, after_within),
                WITHIN_RATIO_BAR,
                Better::Higher,
            )?;
        }
    }
    for (k, s) in r.scenes.iter().take(2).enumerate() {
        let f = |o: &[Outcome]| paper_episodes(o, d);
        vs_expert(w, "paper-style d (m)", s, long, &f, PAPER_D_RATIO_BAR, Better::Lower)?;
        if let Some(m) = interval::mean(&f(cell(Algorithm::Mag, s, long))) {
            let theirs = paper::tracking(Algorithm::Mag, k, true).map_or(f64::NAN, |v| v[0]);
            writeln!(w, "  MAG's paper-style d in {s}: {} m; the paper's MAG: {theirs} m.", m.show(3))?;
        }
    }
    if let Some(s3) = r.scenes.get(2) {
        let o = cell(Algorithm::Mag, s3, long);
        let steps = test_steps(o);
        if let Some(m) = interval::mean(&episodes(o, |e| cv(e, steps))) {
            let v = Verdict::of(m.side(CV_BAR), Better::Lower);
            let e =
                interval::mean(&episodes(r.expert(s3), |e| cv(e, steps))).map_or(f64::NAN, |e| e.estimate);
            writeln!(
                w,
                "- Collision violations per 2000-step simulation in {s3}: MAG {} against the bar of {CV_BAR} (the \
                 paper's MAG: 1): {}; the expert {e:.2} ({}).",
                m.show(2),
                v.text(),
                if e == 0.0 { "none, as it should" } else { "**not none**" }
            )?;
        }
    }
    for (steps, algs) in [(long, &ALGORITHMS[..]), (short, &SHORT_ALGORITHMS[..])] {
        for s in &r.scenes {
            let cells: Vec<(Algorithm, Sample)> =
                algs.iter().map(|&a| (a, episodes(cell(a, s, steps), d))).collect();
            if let Some((text, v)) = mag_best(&cells, Better::Lower, 2) {
                writeln!(
                    w,
                    "- Paper: MAG tracks closest ({s}, {steps} steps). Here, d in m: {text}; the claim {}.",
                    v.text()
                )?;
            }
        }
    }
    // Section 4.3 on Table 1: "the average cumulative reward of MAG is higher than PPO, SAC, and
    // GAIL" in scene 1.
    if let Some(s) = r.scenes.first() {
        let cells: Vec<(Algorithm, Sample)> =
            ALGORITHMS.iter().map(|&a| (a, runs(cell(a, s, long), |o| o.reward.mean))).collect();
        if let Some((text, v)) = mag_best(&cells, Better::Higher, 4) {
            writeln!(
                w,
                "- Paper: MAG's mean training reward is the highest ({s}). Here R_ave: {text}; the claim {}.",
                v.text()
            )?;
        }
    }
    // Section 4.3 on Table 2: "MAG needs to spend the most time training" (in that table SAC
    // takes longer in every scene).
    for s in r.scenes.iter().take(3) {
        let cells: Vec<(Algorithm, Sample)> = ALGORITHMS
            .iter()
            .map(|&a| (a, runs(cell(a, s, long), |o| o.time_s.unwrap_or(f64::NAN))))
            .collect();
        if let Some((text, v)) = mag_best(&cells, Better::Higher, 1) {
            writeln!(
                w,
                "- Paper: MAG takes the longest to train ({s}; the paper's own Table 2 has SAC longer). Here, in s: \
                 {text}; the claim {}.",
                v.text()
            )?;
        }
    }
    // Table 2: MAG makes the fewest collision violations in scene 3 (PPO 4, SAC 4, GAIL 2, MAG 1).
    if let Some(s3) = r.scenes.get(2) {
        let cells: Vec<(Algorithm, Sample)> = ALGORITHMS
            .iter()
            .map(|&a| (a, episodes(cell(a, s3, long), |e| f64::from(e.tracking.collisions))))
            .collect();
        if let Some((text, v)) = mag_best(&cells, Better::Lower, 2) {
            writeln!(
                w,
                "- Paper: MAG makes the fewest collision violations ({s3}). Here, per test episode: {text}; the claim {}.",
                v.text()
            )?;
        }
    }
    for s in r.scenes.iter().take(2) {
        let cells: Vec<(Algorithm, Sample)> = [Algorithm::Ppo, Algorithm::Sac, Algorithm::Mag]
            .iter()
            .map(|&a| (a, runs(cell(a, s, long), |o| o.reward.var)))
            .collect();
        if let Some((text, v)) = mag_best(&cells, Better::Lower, 4) {
            writeln!(
                w,
                "- Paper: MAG's training reward varies less than PPO's and SAC's ({s}). Here R_var: {text}; the claim {}.",
                v.text()
            )?;
        }
    }
    writeln!(w)?;
    Ok(())
}

/// The seed on which MAG's after-capture d is farthest above the expert's on the same test
/// seed, against [`AFTER_D_SEED_BAR`].
fn worst_seed(w: &mut String, r: &Results, s: &str, steps: u64) -> anyhow::Result<()> {
    let Some(c) = r.cell(Algorithm::Mag, s, steps) else { return Ok(()) };
    let mut worst: Option<(u64, f64)> = None;
    for o in &c.outcomes {
        let expert = r.expert(s).iter().find(|e| e.seed == o.seed);
        let (Some(m), Some(e)) =
            (o.test.after_capture.as_ref(), expert.and_then(|e| e.test.after_capture.as_ref()))
        else {
            continue;
        };
        let ratio = m.mean_distance / e.mean_distance;
        if worst.is_none_or(|(_, w)| ratio > w) {
            worst = Some((o.seed, ratio));
        }
    }
    if let Some((seed, ratio)) = worst {
        writeln!(
            w,
            "  Worst seed: {seed}, {ratio:.2} x the expert's after-capture d on its test seed: {} the bar of {AFTER_D_SEED_BAR} x.",
            if ratio <= AFTER_D_SEED_BAR { "within" } else { "**above**" }
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_claim_that_mag_is_best_holds_only_when_mag_leads_alone() {
        let (order, leads) = ranking(
            vec![(Algorithm::Ppo, 2.0), (Algorithm::Mag, 1.0), (Algorithm::Gail, 3.0)],
            Better::Lower,
            2,
        )
        .unwrap();
        assert_eq!(order, "MAG 1.00 < PPO 2.00 < GAIL 3.00");
        assert!(leads);
        let (order, leads) =
            ranking(vec![(Algorithm::Mag, 1.0), (Algorithm::Gail, 1.0)], Better::Lower, 1).unwrap();
        assert_eq!(order, "MAG 1.0 = GAIL 1.0");
        assert!(!leads, "a tie for first place");
        let (order, leads) =
            ranking(vec![(Algorithm::Mag, -0.7), (Algorithm::Sac, -0.9)], Better::Higher, 1).unwrap();
        assert_eq!(order, "MAG -0.7 > SAC -0.9");
        assert!(leads);
        assert!(ranking(vec![(Algorithm::Mag, 1.0)], Better::Lower, 2).is_none());
    }

    fn sample(means: &[f64], spread: f64) -> Sample {
        means.iter().map(|m| (0..10).map(|i| m + spread * ((i % 5) as f64 - 2.0)).collect()).collect()
    }

    #[test]
    fn mag_best_is_held_only_when_every_difference_clears_zero() {
        let mag = sample(&[1.0, 1.1, 0.9, 1.0, 1.05], 0.1);
        let far = sample(&[2.0, 2.1, 1.9, 2.0, 2.2], 0.1);
        let close = sample(&[1.0, 1.3, 0.8, 1.1, 0.95], 0.3);
        let better = sample(&[0.5, 0.45, 0.55, 0.5, 0.5], 0.05);
        let v = |cells: Vec<(Algorithm, Sample)>| mag_best(&cells, Better::Lower, 2).unwrap().1;
        assert_eq!(v(vec![(Algorithm::Mag, mag.clone()), (Algorithm::Ppo, far.clone())]), Verdict::Held);
        assert_eq!(
            v(vec![(Algorithm::Mag, mag.clone()), (Algorithm::Ppo, far.clone()), (Algorithm::Gail, close)]),
            Verdict::NotSeparated
        );
        assert_eq!(
            v(vec![(Algorithm::Mag, mag.clone()), (Algorithm::Ppo, far), (Algorithm::Gail, better)]),
            Verdict::NotHeld
        );
        let (text, _) = mag_best(
            &[(Algorithm::Mag, mag.clone()), (Algorithm::Sac, sample(&[3.0; 5], 0.1))],
            Better::Lower,
            2,
        )
        .unwrap();
        assert!(text.starts_with("MAG 1.01 < SAC 3.00; MAG − SAC -1.99 ["), "{text}");
        assert!(mag_best(&[(Algorithm::Ppo, mag)], Better::Lower, 2).is_none(), "no MAG, no claim");
    }

    #[test]
    fn a_verdict_follows_the_side_of_the_bar_the_claim_wants() {
        assert_eq!(Verdict::of(Side::Below, Better::Lower), Verdict::Held);
        assert_eq!(Verdict::of(Side::Above, Better::Lower), Verdict::NotHeld);
        assert_eq!(Verdict::of(Side::Above, Better::Higher), Verdict::Held);
        assert_eq!(Verdict::of(Side::Below, Better::Higher), Verdict::NotHeld);
        assert_eq!(Verdict::of(Side::Across, Better::Higher), Verdict::NotSeparated);
    }
}
