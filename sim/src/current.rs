//! The ocean current of scene 2: a Gauss-Markov speed and a random-walk direction, uniform over
//! the pool but for a layer along the walls through which no water flows into them.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::CurrentConfig;

/// The current over ground, pool frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Current {
    /// Speed (m/s).
    pub speed: f64,
    /// Speed the process reverts to, drawn at reset (m/s).
    pub mean_speed: f64,
    /// Direction the water flows towards (rad, counter-clockwise from x).
    pub direction: f64,
}

impl Current {
    /// A new current for an episode (zero when disabled).
    pub fn reset<R: Rng>(cfg: &CurrentConfig, rng: &mut R) -> Self {
        if !cfg.enabled {
            return Self::default();
        }
        let mean_speed = rng.random_range(cfg.min_speed..=cfg.max_speed);
        let direction = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        Self { speed: mean_speed, mean_speed, direction }
    }

    /// Pool-frame velocity of the free stream, away from the walls (m/s).
    pub fn velocity(&self) -> (f64, f64) {
        let (s, c) = self.direction.sin_cos();
        (self.speed * c, self.speed * s)
    }

    /// Pool-frame velocity at `(x, y)` in a square pool of half-size `half` (m): the free
    /// stream, with the component towards a wall fading linearly to nothing over the last
    /// `layer` metres before it. A uniform stream would flow through the walls and pin a
    /// vehicle that cannot reverse into a corner for good.
    pub fn velocity_at(&self, x: f64, y: f64, half: f64, layer: f64) -> (f64, f64) {
        let (vx, vy) = self.velocity();
        let fade = |v: f64, p: f64| {
            let gap = if v > 0.0 { half - p } else { half + p };
            if layer > 0.0 { v * (gap / layer).clamp(0.0, 1.0) } else { v }
        };
        (fade(vx, x), fade(vy, y))
    }

    /// Advances the process by `dt` seconds (Euler-Maruyama).
    pub fn advance<R: Rng>(&mut self, cfg: &CurrentConfig, dt: f64, rng: &mut R) {
        if !cfg.enabled {
            return;
        }
        let sq = dt.sqrt();
        let w: f64 = StandardNormal.sample(rng);
        let b: f64 = StandardNormal.sample(rng);
        self.speed += -cfg.reversion * (self.speed - self.mean_speed) * dt + cfg.speed_noise * sq * w;
        self.speed = self.speed.clamp(0.0, cfg.speed_limit);
        self.direction += cfg.direction_noise * sq * b;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn speed_stays_within_its_bounds() {
        let cfg = CurrentConfig { enabled: true, speed_noise: 0.5, ..CurrentConfig::default() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut c = Current::reset(&cfg, &mut rng);
        for _ in 0..10_000 {
            c.advance(&cfg, 0.1, &mut rng);
            assert!((0.0..=cfg.speed_limit).contains(&c.speed));
        }
    }

    #[test]
    fn a_disabled_current_is_still_water() {
        let cfg = CurrentConfig::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut c = Current::reset(&cfg, &mut rng);
        c.advance(&cfg, 0.1, &mut rng);
        assert_eq!(c.velocity(), (0.0, 0.0));
    }

    #[test]
    fn no_water_flows_into_the_walls() {
        let c = Current { speed: 0.3, mean_speed: 0.3, direction: std::f64::consts::FRAC_PI_4 };
        let (fx, fy) = c.velocity();
        assert_eq!(c.velocity_at(0.0, 0.0, 12.5, 3.0), (fx, fy), "free stream in the middle");
        let (x, y) = c.velocity_at(12.5, 12.5, 12.5, 3.0);
        assert!(x.abs() < 1e-12 && y.abs() < 1e-12, "nothing flows into the corner it points at");
        let (x, y) = c.velocity_at(11.0, -12.5, 12.5, 3.0);
        assert!(
            (x - fx / 2.0).abs() < 1e-12 && (y - fy).abs() < 1e-12,
            "half way into the layer; away from the far wall"
        );
        assert_eq!(c.velocity_at(12.5, 12.5, 12.5, 0.0), (fx, fy), "no layer: uniform");
    }
}
