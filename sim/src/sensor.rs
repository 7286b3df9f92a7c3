//! The light sensor of section 4.1: a cone of rays that measure free distance, and whether the
//! target is inside the cone.

use mag_protocol::spaces::SENSOR_RAYS;

use crate::config::SensorConfig;
use crate::geometry::World;

/// Ray directions in the body frame, precomputed.
#[derive(Debug, Clone)]
pub struct Sensor {
    rays: [(f64, f64); SENSOR_RAYS],
    range: f64,
    cos_half_angle: f64,
}

impl Sensor {
    pub fn new(cfg: &SensorConfig) -> Self {
        let half = cfg.half_angle_deg.to_radians();
        let mut rays = [(0.0, 0.0); SENSOR_RAYS];
        for (i, r) in rays.iter_mut().enumerate() {
            // leftmost (+half) to rightmost (-half)
            let a = half - 2.0 * half * i as f64 / (SENSOR_RAYS - 1) as f64;
            *r = (a.cos(), a.sin());
        }
        Self { rays, range: cfg.range, cos_half_angle: half.cos() }
    }

    /// Free distances / range, written into `out`.
    pub fn read(&self, world: &World, x: f64, y: f64, c: f64, s: f64, out: &mut [f32]) {
        for (o, &(rc, rs)) in out.iter_mut().zip(&self.rays) {
            let dir = (c * rc - s * rs, s * rc + c * rs);
            *o = (world.ray((x, y), dir, self.range) / self.range) as f32;
        }
    }

    /// Whether a point at body-frame offset (bx, by) is within range and inside the cone.
    pub fn sees(&self, bx: f64, by: f64) -> bool {
        let d = bx.hypot(by);
        d <= self.range && (d == 0.0 || bx >= self.cos_half_angle * d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cone_spans_plus_minus_sixty_degrees_and_the_range() {
        let s = Sensor::new(&SensorConfig::default());
        assert!(s.sees(1.0, 0.0));
        assert!(s.sees(0.5, 0.8));
        assert!(!s.sees(0.4, 0.8));
        assert!(!s.sees(1.6, 0.0));
        assert!(!s.sees(-1.0, 0.0));
    }

    #[test]
    fn rays_see_a_wall_ahead() {
        let s = Sensor::new(&SensorConfig::default());
        let w = World { half: 12.5, obstacles: vec![] };
        let mut out = [0.0f32; SENSOR_RAYS];
        s.read(&w, 11.5, 0.0, 1.0, 0.0, &mut out);
        let mid = SENSOR_RAYS / 2;
        assert!((out[mid] - 1.0 / 1.5).abs() < 1e-6);
        assert_eq!(out[0], 1.0);
        assert_eq!(out[SENSOR_RAYS - 1], 1.0);
    }
}
