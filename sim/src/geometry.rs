//! The solid world: pool walls and cylindrical obstacles, the hull as a capsule, contact
//! resolution and ray casting for the light sensor.

use crate::config::Obstacle;

/// The hull: a segment of half-length `half_length` along the heading, thickened by `radius`.
#[derive(Debug, Clone, Copy)]
pub struct Hull {
    pub half_length: f64,
    pub radius: f64,
}

/// Walls at +-half and the obstacles.
#[derive(Debug, Clone)]
pub struct World {
    pub half: f64,
    pub obstacles: Vec<Obstacle>,
}

/// What a contact resolution found.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Contacts {
    pub wall: bool,
    pub obstacle: bool,
}

/// Closest point to `p` on the segment a-b.
pub fn closest_on_segment(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 { (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (a.0 + t * dx, a.1 + t * dy)
}

impl Hull {
    /// Nose and tail of the hull axis for a centre and heading (cos, sin).
    pub fn ends(&self, x: f64, y: f64, c: f64, s: f64) -> ((f64, f64), (f64, f64)) {
        let (hx, hy) = (self.half_length * c, self.half_length * s);
        ((x + hx, y + hy), (x - hx, y - hy))
    }
}

/// A rigid hull in the pool frame: pose, velocity over ground and the inertia that contact
/// impulses act against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub x: f64,
    pub y: f64,
    /// Heading unit vector.
    pub c: f64,
    pub s: f64,
    /// Velocity over ground (m/s).
    pub vx: f64,
    pub vy: f64,
    /// Yaw rate (rad/s).
    pub r: f64,
}

/// Effective inertia of the hull for contact impulses: surge and sway masses (kg) and yaw
/// inertia (kg m^2), added mass included.
#[derive(Debug, Clone, Copy)]
pub struct Inertia {
    pub surge: f64,
    pub sway: f64,
    pub yaw: f64,
}

impl Body {
    /// Resolves one contact at `point` (on the hull surface) with outward normal `n` (from the
    /// surface into free space) and penetration depth `depth`: moves the hull out and applies
    /// the frictionless, inelastic impulse that stops the contact point's approach. An
    /// off-centre contact turns the hull, so it slides along a wall instead of sticking.
    fn contact(&mut self, inertia: &Inertia, point: (f64, f64), n: (f64, f64), depth: f64) {
        self.x += n.0 * depth;
        self.y += n.1 * depth;
        let rho = (point.0 - self.x, point.1 - self.y);
        let vc = (self.vx - self.r * rho.1, self.vy + self.r * rho.0);
        let approach = vc.0 * n.0 + vc.1 * n.1;
        if approach >= 0.0 {
            return;
        }
        let along = n.0 * self.c + n.1 * self.s;
        let across = -n.0 * self.s + n.1 * self.c;
        let inv_mass = along * along / inertia.surge + across * across / inertia.sway;
        let arm = rho.0 * n.1 - rho.1 * n.0;
        let j = -approach / (inv_mass + arm * arm / inertia.yaw);
        // The impulse j n acts in the body's principal axes with their own masses.
        let (dvb_x, dvb_y) = (j * along / inertia.surge, j * across / inertia.sway);
        self.vx += self.c * dvb_x - self.s * dvb_y;
        self.vy += self.s * dvb_x + self.c * dvb_y;
        self.r += arm * j / inertia.yaw;
    }
}

impl World {
    /// Moves the hull out of walls and obstacles and applies the contact impulses, so the hull
    /// stops at a surface instead of passing it, whatever its speed.
    pub fn resolve(&self, hull: &Hull, inertia: &Inertia, b: &mut Body) -> Contacts {
        let mut contacts = Contacts::default();
        for end in [1.0, -1.0] {
            for axis in 0..2 {
                let (nose, tail) = hull.ends(b.x, b.y, b.c, b.s);
                let p = if end > 0.0 { nose } else { tail };
                let coord = if axis == 0 { p.0 } else { p.1 };
                let limit = self.half - hull.radius;
                let side = if coord > limit {
                    -1.0
                } else if coord < -limit {
                    1.0
                } else {
                    continue;
                };
                let depth = coord.abs() - limit;
                let n = if axis == 0 { (side, 0.0) } else { (0.0, side) };
                b.contact(inertia, p, n, depth);
                contacts.wall = true;
            }
        }
        for o in &self.obstacles {
            let (nose, tail) = hull.ends(b.x, b.y, b.c, b.s);
            let q = closest_on_segment((o.x, o.y), nose, tail);
            let (dx, dy) = (q.0 - o.x, q.1 - o.y);
            let d = dx.hypot(dy);
            let min = o.radius + hull.radius;
            if d < min {
                let n = if d > 1e-12 { (dx / d, dy / d) } else { (b.c, b.s) };
                b.contact(inertia, q, n, min - d);
                contacts.obstacle = true;
            }
        }
        contacts
    }

    /// Whether the hull at this pose keeps `clearance` metres from every wall and obstacle.
    pub fn is_clear(&self, hull: &Hull, x: f64, y: f64, c: f64, s: f64, clearance: f64) -> bool {
        let (nose, tail) = hull.ends(x, y, c, s);
        let m = self.half - hull.radius - clearance;
        let inside = |p: (f64, f64)| p.0.abs() <= m && p.1.abs() <= m;
        inside(nose)
            && inside(tail)
            && self.obstacles.iter().all(|o| {
                let q = closest_on_segment((o.x, o.y), nose, tail);
                (q.0 - o.x).hypot(q.1 - o.y) >= o.radius + hull.radius + clearance
            })
    }

    /// Free distance from `origin` along the unit direction `dir` to the first wall or obstacle,
    /// at most `range`.
    pub fn ray(&self, origin: (f64, f64), dir: (f64, f64), range: f64) -> f64 {
        let mut t = range;
        for (o, d) in [(origin.0, dir.0), (origin.1, dir.1)] {
            if d > 1e-12 {
                t = t.min((self.half - o) / d);
            } else if d < -1e-12 {
                t = t.min((-self.half - o) / d);
            }
        }
        for ob in &self.obstacles {
            let (fx, fy) = (origin.0 - ob.x, origin.1 - ob.y);
            // |f + t d|^2 = R^2 with |d| = 1: t^2 + 2 b t + c = 0
            let b = fx * dir.0 + fy * dir.1;
            let c = fx * fx + fy * fy - ob.radius * ob.radius;
            if c <= 0.0 {
                return 0.0;
            }
            let disc = b * b - c;
            if b < 0.0 && disc >= 0.0 {
                t = t.min(-b - disc.sqrt());
            }
        }
        t.max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> World {
        World { half: 12.5, obstacles: vec![Obstacle { x: 5.0, y: 0.0, radius: 1.0 }] }
    }

    const HULL: Hull = Hull { half_length: 0.665, radius: 0.095 };

    const INERTIA: Inertia = Inertia { surge: 31.4, sway: 66.0, yaw: 8.3 };

    fn body(x: f64, y: f64, psi: f64, vx: f64, vy: f64) -> Body {
        Body { x, y, c: psi.cos(), s: psi.sin(), vx, vy, r: 0.0 }
    }

    #[test]
    fn a_wall_stops_the_hull_at_any_speed() {
        let w = World { half: 12.5, obstacles: vec![] };
        let mut b = body(40.0, 0.0, 0.0, 100.0, 0.0);
        let c = w.resolve(&HULL, &INERTIA, &mut b);
        assert!(c.wall && !c.obstacle);
        assert!((b.x - (12.5 - 0.665 - 0.095)).abs() < 1e-12);
        assert!(b.vx.abs() < 1e-9 && b.r.abs() < 1e-12, "{b:?}");
    }

    #[test]
    fn a_slanted_hit_turns_the_hull_along_the_wall() {
        let w = World { half: 12.5, obstacles: vec![] };
        // Heading 60 deg towards the +x wall, nose just touching.
        let psi = 60f64.to_radians();
        let x = 12.5 - 0.095 - 0.665 * psi.cos() + 0.01;
        let mut b = body(x, 0.0, psi, 0.5, 0.866);
        assert!(w.resolve(&HULL, &INERTIA, &mut b).wall);
        // The nose's approach is stopped, and the hull yaws towards the wall's tangent (+y).
        let nose_vx = b.vx - b.r * 0.665 * b.s;
        assert!(nose_vx.abs() < 1e-9, "{b:?}");
        assert!(b.r > 0.0, "{b:?}");
    }

    #[test]
    fn an_obstacle_pushes_the_hull_out_and_stops_the_approach() {
        let w = world();
        let mut b = body(3.8, 0.0, 0.0, 1.0, 0.5);
        let c = w.resolve(&HULL, &INERTIA, &mut b);
        assert!(c.obstacle);
        let nose = b.x + 0.665;
        assert!((5.0 - nose - 1.095).abs() < 1e-9, "{b:?}");
        assert!(b.vx.abs() < 1e-12 && (b.vy - 0.5).abs() < 1e-12);
    }

    #[test]
    fn rays_hit_walls_and_cylinders() {
        let w = world();
        assert!((w.ray((0.0, 0.0), (1.0, 0.0), 10.0) - 4.0).abs() < 1e-12);
        assert!((w.ray((0.0, 0.0), (-1.0, 0.0), 20.0) - 12.5).abs() < 1e-12);
        assert_eq!(w.ray((0.0, 0.0), (0.0, 1.0), 1.5), 1.5);
        assert_eq!(w.ray((0.0, 0.0), (-1.0, 0.0), 1.5), 1.5);
        // pointing away from the obstacle
        assert_eq!(w.ray((7.0, 0.0), (1.0, 0.0), 1.5), 1.5);
    }

    #[test]
    fn clearance_checks_walls_and_obstacles() {
        let w = world();
        assert!(w.is_clear(&HULL, 0.0, 0.0, 1.0, 0.0, 1.5));
        assert!(!w.is_clear(&HULL, 2.5, 0.0, 1.0, 0.0, 1.5));
        assert!(!w.is_clear(&HULL, 11.0, 0.0, 1.0, 0.0, 1.5));
    }
}
