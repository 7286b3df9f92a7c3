//! 95 % confidence intervals for the report's comparisons, by a two-level bootstrap: each
//! resample draws a cell's seeds with replacement and then, for every seed drawn, its test
//! episodes with replacement, so that both the spread between training runs and the spread
//! between test episodes count. A cell's statistic is the mean over its seeds of each seed's
//! mean over episodes (every seed weighs the same, as in the tables). Values known once per
//! run (training reward, wall time) are cells of one-episode seeds: the draw is over seeds only.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Resamples per interval.
const RESAMPLES: usize = 10_000;
/// The generator's seed: a report is the same every time it is written from the same runs.
const SEED: u64 = 0x6369;

/// One cell's values: per seed, its episodes' values (non-finite ones are left out).
pub type Sample = Vec<Vec<f64>>;

/// An estimate with its 95 % percentile interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub estimate: f64,
    pub lo: f64,
    pub hi: f64,
}

/// Where an interval lies against a bar.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Below,
    Above,
    /// The interval holds the bar: the data do not tell.
    Across,
}

impl Interval {
    pub fn side(&self, bar: f64) -> Side {
        if self.hi < bar {
            Side::Below
        } else if self.lo > bar {
            Side::Above
        } else {
            Side::Across
        }
    }

    /// "-0.12 [-0.31, 0.05]" with `digits` decimals.
    pub fn show(&self, digits: usize) -> String {
        format!("{:.digits$} [{:.digits$}, {:.digits$}]", self.estimate, self.lo, self.hi)
    }
}

fn clean(s: &[Vec<f64>]) -> Sample {
    s.iter()
        .map(|e| e.iter().copied().filter(|v| v.is_finite()).collect::<Vec<f64>>())
        .filter(|e| !e.is_empty())
        .collect()
}

fn statistic(s: &[Vec<f64>]) -> f64 {
    s.iter().map(|e| e.iter().sum::<f64>() / e.len() as f64).sum::<f64>() / s.len() as f64
}

fn resample(s: &[Vec<f64>], rng: &mut ChaCha8Rng) -> f64 {
    let mut total = 0.0;
    for _ in 0..s.len() {
        let e = &s[rng.random_range(0..s.len())];
        let sum: f64 = (0..e.len()).map(|_| e[rng.random_range(0..e.len())]).sum();
        total += sum / e.len() as f64;
    }
    total / s.len() as f64
}

/// The interval of `f(statistic of a, statistic of b)`, e.g. a difference or a ratio; none when
/// either cell has no finite value.
pub fn compare(a: &[Vec<f64>], b: &[Vec<f64>], f: impl Fn(f64, f64) -> f64) -> Option<Interval> {
    let (a, b) = (clean(a), clean(b));
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let mut draws: Vec<f64> =
        (0..RESAMPLES).map(|_| f(resample(&a, &mut rng), resample(&b, &mut rng))).collect();
    draws.retain(|d| d.is_finite());
    if draws.is_empty() {
        return None;
    }
    draws.sort_by(f64::total_cmp);
    let at = |q: f64| draws[((q * (draws.len() - 1) as f64).round() as usize).min(draws.len() - 1)];
    Some(Interval { estimate: f(statistic(&a), statistic(&b)), lo: at(0.025), hi: at(0.975) })
}

/// The interval of a cell's statistic itself.
pub fn mean(a: &[Vec<f64>]) -> Option<Interval> {
    compare(a, &[vec![0.0]], |x, _| x)
}

/// The interval of the difference a - b.
pub fn difference(a: &[Vec<f64>], b: &[Vec<f64>]) -> Option<Interval> {
    compare(a, b, |x, y| x - y)
}

/// The interval of the ratio a / b.
pub fn ratio(a: &[Vec<f64>], b: &[Vec<f64>]) -> Option<Interval> {
    compare(a, b, |x, y| x / y)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(means: &[f64], spread: f64, episodes: usize) -> Sample {
        means.iter().map(|m| (0..episodes).map(|i| m + spread * ((i % 5) as f64 - 2.0)).collect()).collect()
    }

    #[test]
    fn well_apart_cells_separate_and_overlapping_ones_do_not() {
        let low = cell(&[1.0, 1.1, 0.9, 1.05, 0.95], 0.1, 10);
        let high = cell(&[2.0, 2.2, 1.9, 2.1, 1.8], 0.1, 10);
        let d = difference(&low, &high).unwrap();
        assert!((d.estimate + 1.0).abs() < 0.01, "{d:?}");
        assert_eq!(d.side(0.0), Side::Below);
        assert_eq!(difference(&high, &low).unwrap().side(0.0), Side::Above);
        let noisy = cell(&[0.5, 2.5, 1.0, 3.0, 0.8], 0.5, 10);
        assert_eq!(difference(&low, &noisy).unwrap().side(0.0), Side::Across);
        let r = ratio(&high, &low).unwrap();
        assert!(r.lo < r.estimate && r.estimate < r.hi && r.side(1.5) == Side::Above, "{r:?}");
    }

    #[test]
    fn the_interval_narrows_with_more_seeds_and_the_report_is_reproducible() {
        let few = cell(&[1.0, 1.4, 0.8], 0.2, 10);
        let many = cell(&[1.0, 1.4, 0.8, 1.2, 0.9, 1.1, 1.3, 0.7, 1.0, 1.05], 0.2, 10);
        let other = cell(&[1.0; 10], 0.0, 10);
        let (f, m) = (difference(&few, &other).unwrap(), difference(&many, &other).unwrap());
        assert!(m.hi - m.lo < f.hi - f.lo, "{f:?} {m:?}");
        assert_eq!(difference(&few, &other), difference(&few, &other));
    }

    #[test]
    fn non_finite_values_and_empty_cells_are_left_out() {
        let a = vec![vec![1.0, f64::NAN], vec![f64::NAN]];
        let b = vec![vec![2.0]];
        let d = difference(&a, &b).unwrap();
        assert_eq!((d.estimate, d.lo, d.hi), (-1.0, -1.0, -1.0));
        assert!(difference(&[vec![f64::NAN]], &b).is_none());
        assert!(difference(&[], &b).is_none());
    }
}
