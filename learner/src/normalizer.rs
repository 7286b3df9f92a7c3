//! Running observation statistics: mean and variance over every observation seen, merged batch
//! by batch (Chan et al.), in f64 so that millions of steps do not drift.

use serde::{Deserialize, Serialize};

/// Added to the variance before the square root, so constant features normalise to 0.
const VAR_EPS: f64 = 1e-8;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    count: f64,
    mean: Vec<f64>,
    m2: Vec<f64>,
    clip: f32,
    enabled: bool,
}

impl Normalizer {
    /// `enabled = false` gives the identity (mean 0, std 1) with the clamp still applied.
    pub fn new(dim: usize, clip: f32, enabled: bool) -> Self {
        Self { count: 0.0, mean: vec![0.0; dim], m2: vec![0.0; dim], clip, enabled }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    pub fn clip(&self) -> f32 {
        self.clip
    }

    /// Observations seen so far.
    pub fn count(&self) -> f64 {
        self.count
    }

    /// Merges a batch of `obs.len() / dim` observations into the statistics.
    pub fn update(&mut self, obs: &[f32]) {
        let d = self.dim();
        let n = obs.len() / d;
        if !self.enabled || n == 0 {
            return;
        }
        let mut bmean = vec![0.0f64; d];
        for row in obs.chunks_exact(d) {
            for (m, &x) in bmean.iter_mut().zip(row) {
                *m += f64::from(x);
            }
        }
        bmean.iter_mut().for_each(|m| *m /= n as f64);
        let mut bm2 = vec![0.0f64; d];
        for row in obs.chunks_exact(d) {
            for ((s, &x), m) in bm2.iter_mut().zip(row).zip(&bmean) {
                let dx = f64::from(x) - m;
                *s += dx * dx;
            }
        }
        let (na, nb) = (self.count, n as f64);
        let total = na + nb;
        for i in 0..d {
            let delta = bmean[i] - self.mean[i];
            self.mean[i] += delta * nb / total;
            self.m2[i] += bm2[i] + delta * delta * na * nb / total;
        }
        self.count = total;
    }

    /// Per-feature mean as f32 (0 when disabled or empty).
    pub fn mean(&self) -> Vec<f32> {
        self.mean.iter().map(|&m| m as f32).collect()
    }

    /// Per-feature standard deviation, eps included (1 when disabled or empty).
    pub fn std(&self) -> Vec<f32> {
        self.m2
            .iter()
            .map(|&m2| if self.count < 2.0 { 1.0 } else { (m2 / self.count + VAR_EPS).sqrt() as f32 })
            .collect()
    }

    /// Normalises `obs` (any number of rows) into `out`, clamped to +-clip; the same arithmetic
    /// as the policy snapshot's forward pass.
    pub fn normalize_into(&self, obs: &[f32], out: &mut Vec<f32>) {
        let (mean, std) = (self.mean(), self.std());
        out.clear();
        out.reserve(obs.len());
        for row in obs.chunks_exact(self.dim()) {
            for ((&x, m), s) in row.iter().zip(&mean).zip(&std) {
                out.push(((x - m) / s).clamp(-self.clip, self.clip));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_merging_matches_the_two_pass_statistics() {
        let data: Vec<f32> = (0..300).map(|i| ((i * 37) % 101) as f32 * 0.3 - 7.0).collect();
        let mut n = Normalizer::new(3, 5.0, true);
        for chunk in data.chunks(3 * 17) {
            n.update(chunk);
        }
        for f in 0..3 {
            let col: Vec<f64> = data.iter().skip(f).step_by(3).map(|&x| f64::from(x)).collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((n.mean()[f] as f64 - mean).abs() < 1e-4);
            assert!((n.std()[f] as f64 - (var + VAR_EPS).sqrt()).abs() < 1e-4);
        }
    }

    #[test]
    fn output_is_clamped_and_disabled_is_identity() {
        let mut n = Normalizer::new(1, 5.0, true);
        n.update(&[0.0, 1.0, 0.0, 1.0]);
        let mut out = Vec::new();
        n.normalize_into(&[100.0, 0.5], &mut out);
        assert_eq!(out, [5.0, 0.0]);
        let mut off = Normalizer::new(1, 5.0, false);
        off.update(&[10.0, 20.0]);
        off.normalize_into(&[3.0], &mut out);
        assert_eq!(out, [3.0]);
    }
}
