//! The moving target: a rounded-square loop through the four waypoints, noise on its motion,
//! and a push when the vehicle runs into it, after which it returns to its loop.

use std::f64::consts::FRAC_PI_2;

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::TargetConfig;

/// The closed loop wp1 (-h, -h) -> wp2 (h, -h) -> wp3 (h, h) -> wp4 (-h, h), counter-clockwise,
/// its corners rounded with radius rc. Arc length 0 is the start of the side wp1 -> wp2.
#[derive(Debug, Clone, Copy)]
pub struct Loop {
    half: f64,
    corner: f64,
    side: f64,
    arc: f64,
}

impl Loop {
    pub fn new(cfg: &TargetConfig) -> Self {
        let side = 2.0 * (cfg.half_size - cfg.corner_radius);
        Self { half: cfg.half_size, corner: cfg.corner_radius, side, arc: FRAC_PI_2 * cfg.corner_radius }
    }

    /// Total length (m).
    pub fn length(&self) -> f64 {
        4.0 * (self.side + self.arc)
    }

    /// Position and unit tangent at arc length `s` (any real value; the loop repeats).
    pub fn at(&self, s: f64) -> ((f64, f64), (f64, f64)) {
        let s = s.rem_euclid(self.length());
        let quarter = self.side + self.arc;
        let k = ((s / quarter) as usize).min(3);
        let t = s - k as f64 * quarter;
        let (h, rc) = (self.half, self.corner);
        // The first quarter (bottom side, then the corner at wp2), rotated k quarter turns.
        let (p, d) = if t < self.side {
            ((-h + rc + t, -h), (1.0, 0.0))
        } else {
            let a = -FRAC_PI_2 + if rc > 0.0 { (t - self.side) / rc } else { 0.0 };
            let (sa, ca) = a.sin_cos();
            ((h - rc + rc * ca, -h + rc + rc * sa), (-sa, ca))
        };
        (rot(p, k), rot(d, k))
    }
}

impl Loop {
    /// Curvature (1/m, positive counter-clockwise) at arc length `s`.
    pub fn curvature(&self, s: f64) -> f64 {
        let t = s.rem_euclid(self.length()) % (self.side + self.arc);
        if t < self.side || self.corner == 0.0 { 0.0 } else { 1.0 / self.corner }
    }

    /// For each of the loop's eight pieces (side, corner, side, ...), its closest point to `p`:
    /// arc length, signed lateral distance of `p` (positive to the left of travel, i.e. inside
    /// the loop) and distance.
    fn pieces(&self, p: (f64, f64)) -> [(f64, f64, f64); 8] {
        let (h, rc) = (self.half, self.corner);
        let quarter = self.side + self.arc;
        let mut out = [(0.0, 0.0, 0.0); 8];
        for k in 0..4 {
            // p in the frame of quarter 0 (undo k quarter turns).
            let q = rot(p, (4 - k) % 4);
            let base = k as f64 * quarter;
            let x = q.0.clamp(-h + rc, h - rc);
            out[2 * k] = (base + x - (-h + rc), q.1 + h, (q.0 - x).hypot(q.1 + h));
            let (cx, cy) = (h - rc, -h + rc);
            let a = (q.1 - cy).atan2(q.0 - cx).clamp(-FRAC_PI_2, 0.0);
            let (px, py) = (cx + rc * a.cos(), cy + rc * a.sin());
            let lateral = rc - (q.0 - cx).hypot(q.1 - cy);
            out[2 * k + 1] = (base + self.side + rc * (a + FRAC_PI_2), lateral, (q.0 - px).hypot(q.1 - py));
        }
        out
    }

    /// The loop's closest point to `p`: its arc length and the signed lateral distance of `p`
    /// from it (m, positive to the left of the direction of travel, i.e. inside the loop).
    pub fn project(&self, p: (f64, f64)) -> (f64, f64) {
        let best = self.pieces(p).into_iter().min_by(|a, b| a.2.total_cmp(&b.2)).expect("eight pieces");
        (best.0.rem_euclid(self.length()), best.1)
    }

    /// Like [`Loop::project`], but only over the pieces that come within `window` metres of arc
    /// length `near`, so that a point near the loop's centre keeps the side it was following
    /// instead of jumping to another. Returns arc length, lateral offset and distance.
    pub fn project_near(&self, p: (f64, f64), near: f64, window: f64) -> (f64, f64, f64) {
        let len = self.length();
        let quarter = self.side + self.arc;
        let near = near.rem_euclid(len);
        let mut best = (near, 0.0, f64::INFINITY);
        for (i, piece) in self.pieces(p).into_iter().enumerate() {
            let start = (i / 2) as f64 * quarter + if i % 2 == 1 { self.side } else { 0.0 };
            let end = start + if i % 2 == 1 { self.arc } else { self.side };
            // Circular distance from `near` to the interval [start, end].
            let gap = if (start..=end).contains(&near) {
                0.0
            } else {
                let d = |a: f64| {
                    let x = (a - near).rem_euclid(len);
                    x.min(len - x)
                };
                d(start).min(d(end))
            };
            if gap <= window && piece.2 < best.2 {
                best = piece;
            }
        }
        (best.0.rem_euclid(len), best.1, best.2)
    }
}

fn rot(v: (f64, f64), quarters: usize) -> (f64, f64) {
    match quarters {
        0 => v,
        1 => (-v.1, v.0),
        2 => (-v.0, -v.1),
        _ => (v.1, -v.0),
    }
}

/// The target's motion state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TargetState {
    /// Arc length along the loop (m).
    pub s: f64,
    /// Unit-variance Ornstein-Uhlenbeck states of the speed and heading noises.
    pub speed_ou: f64,
    pub heading_ou: f64,
    /// Offset from the loop to the left of travel (m), integrated from the heading deviation,
    /// so the target's motion stays smooth.
    pub lateral: f64,
    /// Displacement from the loop caused by pushes (m) and its rate (m/s).
    pub push: (f64, f64),
    pub push_vel: (f64, f64),
    /// Position (m).
    pub x: f64,
    pub y: f64,
}

/// Largest heading deviation from the loop (rad).
const MAX_DEVIATION: f64 = std::f64::consts::FRAC_PI_3;

/// Exact one-step update of a unit-variance OU process with correlation time `tau`.
fn ou<R: Rng>(z: f64, dt: f64, tau: f64, rng: &mut R) -> f64 {
    let a = (-dt / tau).exp();
    let n: f64 = StandardNormal.sample(rng);
    a * z + (1.0 - a * a).sqrt() * n
}

impl TargetState {
    /// A target at a random phase of its loop, noise drawn from its stationary distribution.
    pub fn reset<R: Rng>(path: &Loop, rng: &mut R) -> Self {
        let mut t = Self {
            s: rng.random_range(0.0..path.length()),
            speed_ou: StandardNormal.sample(rng),
            heading_ou: StandardNormal.sample(rng),
            ..Self::default()
        };
        t.place(path);
        t
    }

    fn place(&mut self, path: &Loop) {
        let ((px, py), (tx, ty)) = path.at(self.s);
        let l = self.lateral;
        self.x = px - l * ty + self.push.0;
        self.y = py + l * tx + self.push.1;
    }

    /// Speed along the loop now (m/s).
    pub fn loop_speed(&self, cfg: &TargetConfig) -> f64 {
        (cfg.speed * (1.0 + cfg.speed_noise * self.speed_ou)).max(0.0)
    }

    /// Advances the target by `dt` seconds.
    pub fn advance<R: Rng>(&mut self, cfg: &TargetConfig, path: &Loop, dt: f64, rng: &mut R) {
        self.speed_ou = ou(self.speed_ou, dt, cfg.noise_time, rng);
        self.heading_ou = ou(self.heading_ou, dt, cfg.noise_time, rng);
        // Heading deviation from the loop: noise, and a pull back towards the loop.
        let dev = (cfg.heading_noise * self.heading_ou - self.lateral / cfg.lateral_return)
            .clamp(-MAX_DEVIATION, MAX_DEVIATION);
        let v = self.loop_speed(cfg);
        self.s += v * dev.cos() * dt;
        self.lateral += v * dev.sin() * dt;
        // Critically damped return to the loop, semi-implicit Euler.
        let w = 1.0 / cfg.return_time;
        for i in 0..2 {
            let (p, v) = if i == 0 {
                (&mut self.push.0, &mut self.push_vel.0)
            } else {
                (&mut self.push.1, &mut self.push_vel.1)
            };
            *v += (-w * w * *p - 2.0 * w * *v) * dt;
            *p += *v * dt;
        }
        self.place(path);
    }

    /// The vehicle's hull touched the target: move it out along `normal` (unit, from hull to
    /// target) by `overlap` metres and give it the hull's approach speed `closing` (m/s).
    pub fn push(&mut self, normal: (f64, f64), overlap: f64, closing: f64) {
        self.push.0 += normal.0 * overlap;
        self.push.1 += normal.1 * overlap;
        self.x += normal.0 * overlap;
        self.y += normal.1 * overlap;
        let along = self.push_vel.0 * normal.0 + self.push_vel.1 * normal.1;
        if closing > along {
            self.push_vel.0 += (closing - along) * normal.0;
            self.push_vel.1 += (closing - along) * normal.1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_loop_is_continuous_and_passes_the_four_sides() {
        let cfg = TargetConfig::default();
        let path = Loop::new(&cfg);
        let n = 10_000;
        let ds = path.length() / n as f64;
        let mut prev = path.at(0.0).0;
        for i in 1..=n {
            let ((x, y), (tx, ty)) = path.at(i as f64 * ds);
            assert!(((x - prev.0).hypot(y - prev.1) - ds).abs() < 1e-6);
            assert!((tx.hypot(ty) - 1.0).abs() < 1e-12);
            assert!(x.abs() <= 8.0 + 1e-9 && y.abs() <= 8.0 + 1e-9);
            prev = (x, y);
        }
        let expected = 4.0 * (2.0 * (8.0 - 6.0)) + 2.0 * std::f64::consts::PI * 6.0;
        assert!((path.length() - expected).abs() < 1e-9);
    }

    #[test]
    fn square_corners_reach_the_waypoints_counter_clockwise() {
        let cfg = TargetConfig { corner_radius: 0.0, ..TargetConfig::default() };
        let path = Loop::new(&cfg);
        let wp = [(-8.0, -8.0), (8.0, -8.0), (8.0, 8.0), (-8.0, 8.0)];
        for (k, w) in wp.iter().enumerate() {
            let (p, _) = path.at(16.0 * k as f64);
            assert!((p.0 - w.0).abs() < 1e-9 && (p.1 - w.1).abs() < 1e-9, "{k}: {p:?}");
        }
    }

    #[test]
    fn projection_inverts_the_loop_with_the_lateral_offset() {
        let cfg = TargetConfig::default();
        let path = Loop::new(&cfg);
        for i in 0..500 {
            let s = path.length() * i as f64 / 500.0;
            let ((x, y), (tx, ty)) = path.at(s);
            for l in [-0.8, 0.0, 0.5] {
                let (ps, pl) = path.project((x - l * ty, y + l * tx));
                let ds = (ps - s).rem_euclid(path.length());
                assert!(ds.min(path.length() - ds) < 1e-6, "s {s}: {ps}");
                assert!((pl - l).abs() < 1e-6, "s {s}: lateral {pl} vs {l}");
            }
        }
        assert_eq!(path.curvature(0.5), 0.0);
        assert!((path.curvature(4.5) - 1.0 / 6.0).abs() < 1e-12);
    }

    #[test]
    fn a_pushed_target_returns_to_its_loop() {
        let cfg = TargetConfig { speed_noise: 0.0, heading_noise: 0.0, ..TargetConfig::default() };
        let path = Loop::new(&cfg);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut t = TargetState::reset(&path, &mut rng);
        t.push((0.0, 1.0), 0.3, 1.0);
        for _ in 0..300 {
            t.advance(&cfg, &path, 0.1, &mut rng);
        }
        let (p, _) = path.at(t.s);
        assert!((t.x - p.0).hypot(t.y - p.1) < 1e-3);
    }

    #[test]
    fn heading_noise_wanders_smoothly_and_stays_near_the_loop() {
        let cfg = TargetConfig { heading_noise: 0.3, speed_noise: 0.2, ..TargetConfig::default() };
        let path = Loop::new(&cfg);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut t = TargetState::reset(&path, &mut rng);
        let mut prev_v: Option<(f64, f64)> = None;
        let (mut max_l, mut max_dv, mut sum_dv): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for _ in 0..20_000 {
            let (x, y) = (t.x, t.y);
            t.advance(&cfg, &path, 0.1, &mut rng);
            let v = ((t.x - x) / 0.1, (t.y - y) / 0.1);
            if let Some(p) = prev_v {
                let dv = (v.0 - p.0).hypot(v.1 - p.1);
                max_dv = max_dv.max(dv);
                sum_dv += dv;
            }
            prev_v = Some(v);
            max_l = max_l.max(t.lateral.abs());
        }
        assert!(max_l > 0.2 && max_l < 3.0, "{max_l}");
        // A smooth path: the velocity changes little from one step to the next (an offset
        // noise on the position would change it by metres per second).
        assert!(max_dv < 0.2 && sum_dv / 20_000.0 < 0.05, "max {max_dv}, mean {}", sum_dv / 20_000.0);
    }

    #[test]
    fn mean_speed_follows_the_config() {
        let cfg = TargetConfig::default();
        let path = Loop::new(&cfg);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut t = TargetState::reset(&path, &mut rng);
        let s0 = t.s;
        for _ in 0..20_000 {
            t.advance(&cfg, &path, 0.1, &mut rng);
        }
        let mean = (t.s - s0) / 2000.0;
        assert!((mean - 0.5).abs() < 0.01, "{mean}");
    }
}
