//! Summary statistics that several artifacts share: running moments and the spread of a set of
//! values (Table 1's max / min / mean / variance).

use serde::{Deserialize, Deserializer, Serialize};

/// Mean and sample variance (N - 1) of a series, computed in one pass (Welford).
#[derive(Debug, Clone, Copy, Default)]
pub struct Moments {
    pub n: u64,
    pub mean: f64,
    m2: f64,
}

impl Moments {
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    pub fn var(&self) -> f64 {
        if self.n > 1 { self.m2 / (self.n - 1) as f64 } else { 0.0 }
    }
}

/// Max / min / mean / sample variance of a set of values, as in Table 1. Of no values: max
/// minus infinity, min infinity, mean 0; JSON has no infinities, so they are written as null
/// and read back as NaN.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    #[serde(deserialize_with = "null_as_nan")]
    pub max: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub min: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub mean: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub var: f64,
}

impl Spread {
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let mut m = Moments::default();
        let (mut max, mut min) = (f64::NEG_INFINITY, f64::INFINITY);
        for v in values {
            m.push(v);
            max = max.max(v);
            min = min.min(v);
        }
        Self { max, min, mean: m.mean, var: m.var() }
    }
}

/// Mean of `values`, NaN when there are none (a window with no finished episode).
pub fn mean_or_nan(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut m = Moments::default();
    for v in values {
        m.push(v);
    }
    if m.n == 0 { f64::NAN } else { m.mean }
}

/// serde_json writes non-finite floats as null: read null back as NaN. Binary formats (bincode,
/// in checkpoints) write the float itself and have no null to read, so they read a plain f64.
pub fn null_as_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    if d.is_human_readable() {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    } else {
        f64::deserialize(d)
    }
}

/// The median of repeated measurements (the upper one of an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The `p`-quantile (0 to 1) of `v`, the nearest rank; sorts `v`.
pub fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Serialize, serde::Deserialize)]
    struct Nullable {
        #[serde(deserialize_with = "null_as_nan")]
        x: f64,
        after: u8,
    }

    #[test]
    fn a_nan_reads_back_from_json_null_and_from_bincode() {
        let back: Nullable = serde_json::from_str(r#"{"x": null, "after": 7}"#).unwrap();
        assert!(back.x.is_nan() && back.after == 7);
        let config = bincode::config::standard();
        for x in [f64::NAN, 2.5] {
            let bytes = bincode::serde::encode_to_vec(Nullable { x, after: 7 }, config).unwrap();
            let (back, _): (Nullable, _) = bincode::serde::decode_from_slice(&bytes, config).unwrap();
            assert!(back.x.total_cmp(&x).is_eq() && back.after == 7, "{x}");
        }
    }

    #[test]
    fn moments_match_the_two_pass_formulas() {
        let xs = [1.0, 4.0, 2.5, 7.0, -3.0];
        let mut m = Moments::default();
        xs.iter().for_each(|&x| m.push(x));
        let mean = xs.iter().sum::<f64>() / 5.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 4.0;
        assert!((m.mean - mean).abs() < 1e-12 && (m.var() - var).abs() < 1e-12);
        let s = Spread::of(xs);
        assert_eq!((s.max, s.min), (7.0, -3.0));
    }

    #[test]
    fn a_spread_of_no_values_survives_json_as_nan() {
        let s = Spread::of(std::iter::empty());
        let back: Spread = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert!(back.max.is_nan() && back.min.is_nan());
        assert_eq!(back.mean, 0.0);
    }

    #[test]
    fn the_mean_of_nothing_is_nan() {
        assert!(mean_or_nan(std::iter::empty()).is_nan());
        assert_eq!(mean_or_nan([1.0, 2.0, 6.0]), 3.0);
    }
}
