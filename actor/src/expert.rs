//! The expert controller: the source of the GAIL demonstrations and the reference row of every
//! table.
//!
//! It acts on the observation alone plus the scene's static map: the pool size, the obstacle
//! positions, the target's nominal loop, the actuator limits and the vehicle's drag. A learned
//! policy absorbs that map through training; nothing hidden in the simulator (noise states,
//! future target motion) is read. The design follows from what the vehicle can and cannot do:
//! - it cannot brake, only coast (du/dt = X_uu u^2 / m11), so its along-track closing speed is
//!   limited to what coasting can shed over the remaining gap;
//! - it needs a turning radius of about 6 m, so it follows the target's loop with line-of-sight
//!   guidance and the loop's curvature as feed-forward, instead of chasing the target's current
//!   position, which lags at every corner;
//! - steering authority scales with u^2 while the turning radius hardly depends on speed, so the
//!   rudder is commanded as a curvature with gains scheduled by speed;
//! - its hull is 1.33 m long and 0.19 m wide, so it keeps station beside the target (outside the
//!   loop) rather than behind it, which lets the centres come closer.

use std::f64::consts::PI;

use mag_protocol::spaces::{OBS_AUV_POS, OBS_BODY_VEL, OBS_HEADING, OBS_TARGET_POS};
use serde::{Deserialize, Serialize};

use crate::config::{Obstacle, SceneConfig};
use crate::policy::Policy;
use crate::target::Loop;
use crate::vehicle::{Hydrodynamics, VehicleState};

/// Gains of the expert; the defaults were tuned on scenes 1-3 with `mag eval`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// Lateral distance of the station point outside the target (m). Default 0.55.
    pub side_offset: f64,
    /// Distance of the station point behind the target along the loop (m). Default 0.0.
    pub behind_offset: f64,
    /// Line-of-sight lookahead distance (m). Default 2.5.
    pub lookahead: f64,
    /// Gain from along-track gap to closing speed (1/s). Default 0.5.
    pub along_gain: f64,
    /// Largest closing speed relative to the target (m/s). Default 1.8.
    pub max_closing: f64,
    /// Fraction of the coasting distance the approach may use (1 = no margin). Default 0.7.
    pub brake_margin: f64,
    /// Pure-pursuit lookahead of the heading loop (m): a heading error a is steered out with
    /// curvature 2 sin(a) / lookahead. Default 4.
    pub steering_lookahead: f64,
    /// Yaw-rate feedback gain (rad of rudder per rad/s of error, at 1 m/s). Default 0.3.
    pub yaw_rate_gain: f64,
    /// Surge speed feedback gain (N per m/s). Default 8.
    pub speed_gain: f64,
    /// Lowest surge speed commanded, to keep steering authority (m/s). Default 0.3.
    pub min_speed: f64,
    /// Surge speed for turns of more than 60 deg (m/s). Default 0.8.
    pub turn_speed: f64,
    /// Clearance kept from obstacles (m). Default 1.2.
    pub obstacle_clearance: f64,
    /// Distance ahead at which the course is checked against the walls (m). Default 3.
    pub wall_lookahead: f64,
    /// Distance from the walls that the checked point keeps (m). Default 1.5.
    pub wall_margin: f64,
    /// Surge speed of an approach from afar (m/s). Default 1.8.
    pub approach_speed: f64,
    /// Distance from the station beyond which the expert intercepts instead of following
    /// the loop (m); it returns to following below 3/4 of it. Default 4.
    pub approach_distance: f64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            side_offset: 0.55,
            behind_offset: 0.0,
            lookahead: 2.5,
            along_gain: 0.5,
            max_closing: 1.8,
            brake_margin: 0.7,
            steering_lookahead: 4.0,
            yaw_rate_gain: 0.3,
            speed_gain: 8.0,
            min_speed: 0.3,
            turn_speed: 0.8,
            obstacle_clearance: 1.2,
            wall_lookahead: 6.0,
            wall_margin: 1.0,
            approach_speed: 1.8,
            approach_distance: 4.0,
        }
    }
}

/// Rudder angles in the table of steady-turn curvatures.
const TURN_TABLE: usize = 16;

/// Steady-turn curvature (1/m) of the vehicle model at rudder angles 0..max in equal steps,
/// found by integrating the model at cruise thrust until the turn settles. The turning radius
/// hardly depends on speed, so one table serves every speed.
fn turn_table(scene: &SceneConfig) -> [f64; TURN_TABLE] {
    let hydro = Hydrodynamics::new(&scene.vehicle);
    let max = scene.actuators.max_rudder_deg.to_radians();
    let thrust = 0.5 * scene.actuators.max_thrust;
    let mut table = [0.0; TURN_TABLE];
    for (i, k) in table.iter_mut().enumerate().skip(1) {
        let rudder = max * i as f64 / (TURN_TABLE - 1) as f64;
        let mut st = VehicleState::at_rest(0.0, 0.0, 0.0);
        for _ in 0..1200 {
            st = hydro.rk4(&st, 0.05, thrust, rudder, (0.0, 0.0));
        }
        // Positive rudder turns clockwise; the table is of port rudder and port curvature.
        *k = (st.r / st.u.hypot(st.v)).abs();
    }
    table
}

/// The expert for one scene.
#[derive(Debug, Clone)]
pub struct Expert {
    cfg: ExpertConfig,
    path: Loop,
    /// Coasting deceleration coefficient k in du/dt = -k u^2 (1/m).
    coast: f64,
    /// Surge drag force coefficient |X_u|u|| (N s^2/m^2).
    surge_drag: f64,
    max_thrust: f64,
    max_rudder: f64,
    /// Steady-turn curvature at rudder angles 0..max_rudder (1/m).
    turns: [f64; TURN_TABLE],
    min_radius: f64,
    /// Half the pool's side (m).
    half: f64,
    obstacles: Vec<Obstacle>,
    /// Direction (+1 port, -1 starboard) of a large turn under way, kept until it is nearly
    /// done so the choice does not flicker when the goal is right behind.
    turning: f64,
    /// Whether an approach from afar is under way.
    approaching: bool,
}

/// Horizon (s) and resolution (s) of the intercept search.
const INTERCEPT_HORIZON: f64 = 90.0;
const INTERCEPT_STEP: f64 = 0.5;

/// Solves ln x + 1/x - 1 = y for x >= 1 (Newton): the speed ratio from which coasting closes a
/// gap of y / k metres on a target moving ahead at the final speed.
fn coast_ratio(y: f64) -> f64 {
    let mut x = 1.0 + (2.0 * y).sqrt() + y;
    for _ in 0..6 {
        let f = x.ln() + 1.0 / x - 1.0 - y;
        let df = 1.0 / x - 1.0 / (x * x);
        if df <= 1e-12 {
            break;
        }
        x = (x - f / df).max(1.0);
    }
    x
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

impl Expert {
    pub fn new(scene: &SceneConfig, cfg: ExpertConfig) -> Self {
        let v = &scene.vehicle;
        let max_rudder = scene.actuators.max_rudder_deg.to_radians();
        let turns = turn_table(scene);
        Self {
            cfg,
            path: Loop::new(&scene.target),
            coast: -v.x_uu / (v.mass - v.x_udot),
            surge_drag: -v.x_uu,
            max_thrust: scene.actuators.max_thrust,
            max_rudder,
            min_radius: 1.0 / turns[TURN_TABLE - 1],
            turns,
            half: scene.pool.size / 2.0,
            obstacles: scene.obstacles.clone(),
            turning: 0.0,
            approaching: true,
        }
    }

    /// The station track's point at arc length `s`: beside the loop, outside it.
    fn station_at(&self, s: f64, lateral: f64) -> (f64, f64) {
        let ((x, y), (tx, ty)) = self.path.at(s);
        (x - lateral * ty, y + lateral * tx)
    }

    /// The earliest point of the station track that the vehicle can reach as soon as the
    /// target does, counting the turn it needs first.
    fn intercept(&self, pos: (f64, f64), heading: f64, s_t: f64, lateral: f64, v_t: f64) -> (f64, f64) {
        let speed = self.cfg.approach_speed;
        let turn_time = self.min_radius * 1.2 / self.cfg.turn_speed;
        let mut tau = 0.0;
        while tau < INTERCEPT_HORIZON {
            let q = self.station_at(s_t + v_t * tau, lateral);
            let (dx, dy) = (q.0 - pos.0, q.1 - pos.1);
            let dir = dy.atan2(dx);
            let (_, (tx, ty)) = self.path.at(s_t + v_t * tau);
            let turns = wrap(dir - heading).abs() + wrap(ty.atan2(tx) - dir).abs();
            if dx.hypot(dy) / speed + turns * turn_time <= tau {
                return q;
            }
            tau += INTERCEPT_STEP;
        }
        self.station_at(s_t + v_t * INTERCEPT_HORIZON, lateral)
    }

    /// Port rudder (rad) whose steady turn has curvature `kappa` (1/m, positive to port).
    fn rudder_for(&self, kappa: f64) -> f64 {
        let k = kappa.abs();
        let i = self.turns.partition_point(|&t| t < k).clamp(1, TURN_TABLE - 1);
        let (k0, k1) = (self.turns[i - 1], self.turns[i]);
        let frac = ((k - k0) / (k1 - k0)).clamp(0.0, 1.0);
        kappa.signum() * self.max_rudder * ((i - 1) as f64 + frac) / (TURN_TABLE - 1) as f64
    }

    /// Largest closing speed (m/s) from which coasting still ends at the target's speed after
    /// `gap` metres.
    fn brake_limited_closing(&self, gap: f64, target_speed: f64) -> f64 {
        let v = target_speed.max(0.3);
        v * (coast_ratio(self.coast * gap.max(0.0) * self.cfg.brake_margin) - 1.0)
    }

    /// The course nearest to `course` along which the point `wall_lookahead` metres ahead stays
    /// `wall_margin` metres inside the walls (unchanged when no course does).
    fn avoid_walls(&self, pos: (f64, f64), course: f64) -> f64 {
        let limit = self.half - self.cfg.wall_margin;
        let clear = |a: f64| {
            let l = self.cfg.wall_lookahead;
            (pos.0 + l * a.cos()).abs() <= limit && (pos.1 + l * a.sin()).abs() <= limit
        };
        if clear(course) {
            return course;
        }
        (1..=18)
            .flat_map(|i| {
                let d = f64::from(i) * 10f64.to_radians();
                [course + d, course - d]
            })
            .find(|&a| clear(a))
            .unwrap_or(course)
    }

    /// Room (m) between the walls and the steady turning circle to port (`dir` +1) or
    /// starboard (-1) from this pose; negative when the circle leaves the pool.
    fn turn_room(&self, pos: (f64, f64), c: f64, s: f64, dir: f64) -> f64 {
        let r = self.min_radius * 1.2;
        let (cx, cy) = (pos.0 - dir * r * s, pos.1 + dir * r * c);
        self.half - cx.abs().max(cy.abs()) - r
    }

    /// Turns a desired course away from walls and obstacles in the way.
    fn avoid(&self, pos: (f64, f64), course: f64) -> f64 {
        let mut best = self.avoid_walls(pos, course);
        for o in &self.obstacles {
            let (ox, oy) = (o.x - pos.0, o.y - pos.1);
            let dist = ox.hypot(oy);
            let keep = o.radius + self.cfg.obstacle_clearance;
            let (dx, dy) = (best.cos(), best.sin());
            let ahead = ox * dx + oy * dy;
            let lateral = ox * dy - oy * dx; // > 0: obstacle to the right of travel
            if ahead <= 0.0 || dist > keep + 5.0 || lateral.abs() >= keep {
                continue;
            }
            // Head for the tangent on the side the course already favours.
            let tangent = (keep / dist.max(keep)).asin();
            let centre = oy.atan2(ox);
            best = if lateral > 0.0 { centre + tangent } else { centre - tangent };
        }
        best
    }
}

impl Policy for Expert {
    fn name(&self) -> String {
        "expert".into()
    }

    fn reset(&mut self) {
        self.turning = 0.0;
        self.approaching = true;
    }

    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        let g = |i: usize| f64::from(obs[i]);
        let k = &self.cfg;
        let pos = (g(OBS_AUV_POS), g(OBS_AUV_POS + 1));
        let tgt = (g(OBS_TARGET_POS), g(OBS_TARGET_POS + 1));
        let (c, s) = (g(OBS_HEADING), g(OBS_HEADING + 1));
        let (u, v, r) = (g(OBS_BODY_VEL), g(OBS_BODY_VEL + 1), g(OBS_BODY_VEL + 2));
        let len = self.path.length();

        // Where both are along the loop, and where the station beside the target is.
        let (s_t, l_t) = self.path.project(tgt);
        let (s_a, l_a) = self.path.project(pos);
        let gap = (s_t - k.behind_offset - s_a + len / 2.0).rem_euclid(len) - len / 2.0;
        let cross = l_a - (l_t - k.side_offset);
        let kappa = self.path.curvature(s_a);
        let (_, (tx, ty)) = self.path.at(s_a);
        let path_angle = ty.atan2(tx);

        let target_speed = self.target_speed(obs);
        let heading = s.atan2(c);
        let station = self.station_at(s_t, l_t - k.side_offset);
        let distance = (station.0 - pos.0).hypot(station.1 - pos.1);
        if distance > k.approach_distance {
            self.approaching = true;
        } else if distance < 0.75 * k.approach_distance {
            self.approaching = false;
        }

        let on_track = cross.abs() < 2.0 * k.lookahead;
        let (mut course, speed) = if self.approaching && !on_track {
            // From afar: head for the intercept point, closing no faster than coasting can
            // shed before arrival.
            let aim = self.intercept(pos, heading, s_t, l_t - k.side_offset, target_speed);
            let closing = k.max_closing.min(self.brake_limited_closing(distance, target_speed));
            ((aim.1 - pos.1).atan2(aim.0 - pos.0), (target_speed + closing).min(k.approach_speed))
        } else {
            // On the track: line-of-sight along it, speed matched along the loop.
            let closing = if gap >= 0.0 {
                (k.along_gain * gap).min(k.max_closing).min(self.brake_limited_closing(gap, target_speed))
            } else {
                k.along_gain * gap
            };
            let course = path_angle - (cross / k.lookahead).atan();
            let along = (target_speed + closing) * (1.0 - kappa * l_a).max(0.2);
            (course, along / (course - path_angle).cos().max(0.5))
        };
        course = self.avoid(pos, course);
        // Course over ground differs from heading by the sideslip, which a current makes large.
        let slip = if u.hypot(v) > 0.2 { v.atan2(u) } else { 0.0 };
        let mut heading_err = wrap(course - slip - heading);
        // A large turn goes the way chosen when it began: towards the side whose turning
        // circle fits in the pool.
        if heading_err.abs() > PI / 2.0 {
            if self.turning == 0.0 {
                let short = heading_err.signum();
                let near = self.turn_room(pos, c, s, short);
                let far = self.turn_room(pos, c, s, -short);
                self.turning = if near < 0.5 && far > near { -short } else { short };
            }
            if heading_err.signum() != self.turning {
                heading_err += self.turning * 2.0 * PI;
            }
        } else if heading_err.abs() < PI / 3.0 {
            self.turning = 0.0;
        }
        let u_d = if heading_err.abs() > PI / 3.0 { k.turn_speed } else { speed.max(k.min_speed) };

        // Rudder: a curvature demand (pure pursuit of the course over the steering
        // lookahead, plus the loop's own curvature), mapped through the model's turn table,
        // and yaw-rate feedback scheduled by speed.
        let u_eff = u.max(0.2);
        let kappa_max = 1.0 / self.min_radius;
        let kappa_d = (kappa
            + 2.0 * heading_err.clamp(-PI / 2.0, PI / 2.0).sin() / k.steering_lookahead
            + if heading_err.abs() > PI / 2.0 { heading_err.signum() * kappa_max } else { 0.0 })
        .clamp(-kappa_max, kappa_max);
        let port_rudder = self.rudder_for(kappa_d) + k.yaw_rate_gain * (u_eff * kappa_d - r) / u_eff;

        // Surge: drag feed-forward plus feedback; zero thrust coasts.
        let thrust = self.surge_drag * u_d * u_d + k.speed_gain * (u_d - u);
        action[0] = (2.0 * (thrust / self.max_thrust).clamp(0.0, 1.0) - 1.0) as f32;
        action[1] = (port_rudder / self.max_rudder).clamp(-1.0, 1.0) as f32;
    }
}

impl Expert {
    /// The target's speed over ground from the observation (m/s).
    fn target_speed(&self, obs: &[f32]) -> f64 {
        use mag_protocol::spaces::OBS_TARGET_VEL_BODY;
        f64::from(obs[OBS_TARGET_VEL_BODY]).hypot(f64::from(obs[OBS_TARGET_VEL_BODY + 1]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coast_ratio_inverts_the_coasting_distance() {
        for y in [0.0, 0.01, 0.1, 0.5, 1.0, 3.0] {
            let x = coast_ratio(y);
            assert!((x.ln() + 1.0 / x - 1.0 - y).abs() < 1e-9, "{y}: {x}");
        }
    }
}
