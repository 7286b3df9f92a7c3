//! The expert controller: the source of the GAIL demonstrations and the reference row of every
//! table.
//!
//! It acts on the observation alone plus the scene's static map: the pool, the obstacles, the
//! target's nominal loop and the vehicle's own model. A learned policy absorbs that map through
//! training; nothing hidden in the simulator (noise states, current, the target's future noise)
//! is read: the current is estimated from how the vehicle drifts from the model's prediction. The design follows from what the vehicle can and cannot do:
//! - it cannot brake, only coast (du/dt = X_uu u^2 / m11), so its closing speed is limited to
//!   what coasting can shed over the remaining gap;
//! - it turns with a radius of about 6 m, so it follows the target's loop with line-of-sight
//!   guidance and the loop's curvature as feed-forward instead of chasing the target's current
//!   position, which lags at every corner;
//! - steering authority scales with u^2 while the turning radius hardly depends on speed, so the
//!   rudder is commanded as a curvature through the model's own steady-turn table;
//! - its hull is 1.33 m long and 0.19 m wide, so it keeps station beside the target (outside the
//!   loop) rather than behind it, which lets the centres come closer.
//!
//! That guidance law alone misjudges overshoots, walls and obstacles, so each step the expert
//! also tries a few fixed actions for a short hold followed by the guidance law, simulates each
//! with the vehicle model against the target's predicted motion along its loop, and takes the
//! first action of the cheapest plan (the guidance law's own action is always one candidate).

use std::f64::consts::PI;
use std::sync::Arc;

use mag_protocol::spaces::{
    OBS_ACTUATORS, OBS_AUV_POS, OBS_BODY_VEL, OBS_HEADING, OBS_TARGET_POS, OBS_TARGET_VEL_BODY,
};

use crate::actuator::ActuatorState;
use crate::auv_env::AuvModel;
use crate::config::{ExpertConfig, SceneConfig};
use crate::policy::Policy;
use crate::target::Loop;
use crate::vehicle::{Hydrodynamics, VehicleState};

/// Rudder angles in the table of steady-turn curvatures.
const TURN_TABLE: usize = 16;
/// Candidate manoeuvres: one of these actions held for `plan_hold` before the guidance law
/// takes over.
const THROTTLES: [f32; 3] = [-1.0, 0.0, 1.0];
const STEERINGS: [f32; 5] = [-1.0, -0.4, 0.0, 0.4, 1.0];
/// Weight of the distance at the end of a plan, in plan steps: the plan is scored as if the
/// vehicle stayed that far from the station for this many more steps.
const TERMINAL_WEIGHT: f64 = 10.0;
/// Largest current the estimator believes (m/s).
const MAX_CURRENT: f64 = 1.0;
/// Cost of a simulated obstacle contact: larger than any distance cost.
const COLLISION_COST: f64 = 1e6;

/// Steady-turn curvature (1/m) of the vehicle model at rudder angles 0..max in equal steps,
/// found by integrating the model at half thrust until the turn settles. The turning radius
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
        *k = (st.r / st.u.hypot(st.v)).abs();
    }
    table
}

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

/// What the expert knows at a decision, in the pool frame.
#[derive(Debug, Clone, Copy)]
struct Situation {
    /// The vehicle, with its velocity relative to the water as far as the current is known.
    vehicle: VehicleState,
    /// The estimated current (m/s, pool frame).
    current: (f64, f64),
    /// The target's arc length and lateral offset on its loop.
    s_t: f64,
    l_t: f64,
    /// The target's speed (m/s).
    v_t: f64,
}

/// What the guidance law carries from one decision to the next.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Memory {
    /// Direction (+1 port, -1 starboard) of a large turn under way, kept until it is nearly
    /// done so the choice does not flicker when the goal is right behind; 0 when none.
    turning: f64,
    /// Arc length of the loop point the vehicle follows; NaN before the first decision.
    s_a: f64,
}

impl Memory {
    const NEW: Memory = Memory { turning: 0.0, s_a: f64::NAN };
}

/// What the vehicle does before the guidance law takes over.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Manoeuvre {
    /// The guidance law from the start.
    Guide,
    /// Hold this action (throttle, steering) for the given seconds.
    Hold([f32; 2], f64),
}

impl Manoeuvre {
    /// The action at `t` seconds into the manoeuvre, given the guidance law's action.
    fn action(&self, t: f64, guided: [f32; 2]) -> [f32; 2] {
        match *self {
            Manoeuvre::Hold(a, d) if t < d => a,
            _ => guided,
        }
    }
}

/// The expert for one scene.
#[derive(Debug, Clone)]
pub struct Expert {
    cfg: ExpertConfig,
    model: Arc<AuvModel>,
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
    memory: Memory,
    /// The current estimated from how the vehicle drifts from the model's prediction (m/s).
    current: (f64, f64),
    /// The previous decision: vehicle, actuators and the action taken, to predict from.
    last: Option<(VehicleState, ActuatorState, [f32; 2])>,
    /// The manoeuvre under way and how long it has run (s).
    manoeuvre: Manoeuvre,
    elapsed: f64,
}

impl Expert {
    /// The expert with the scene's `[expert]` gains.
    pub fn new(scene: &SceneConfig) -> Self {
        let cfg = scene.expert.clone();
        let v = &scene.vehicle;
        let turns = turn_table(scene);
        Self {
            cfg,
            model: AuvModel::new(scene),
            path: Loop::new(&scene.target),
            coast: -v.x_uu / (v.mass - v.x_udot),
            surge_drag: -v.x_uu,
            max_thrust: scene.actuators.max_thrust,
            max_rudder: scene.actuators.max_rudder_deg.to_radians(),
            min_radius: 1.0 / turns[TURN_TABLE - 1],
            turns,
            half: scene.pool.size / 2.0,
            memory: Memory::NEW,
            current: (0.0, 0.0),
            last: None,
            manoeuvre: Manoeuvre::Guide,
            elapsed: f64::INFINITY,
        }
    }

    /// The station track's point at arc length `s` and lateral offset `l`.
    fn station_at(&self, s: f64, l: f64) -> (f64, f64) {
        let ((x, y), (tx, ty)) = self.path.at(s);
        (x - l * ty, y + l * tx)
    }

    /// Port rudder (rad) whose steady turn has curvature `kappa` (1/m, positive to port).
    fn rudder_for(&self, kappa: f64) -> f64 {
        let k = kappa.abs();
        let i = self.turns.partition_point(|&t| t < k).clamp(1, TURN_TABLE - 1);
        let (k0, k1) = (self.turns[i - 1], self.turns[i]);
        let frac = ((k - k0) / (k1 - k0)).clamp(0.0, 1.0);
        kappa.signum() * self.max_rudder * ((i - 1) as f64 + frac) / (TURN_TABLE - 1) as f64
    }

    /// Largest speed (m/s) from which coasting ends at the target's speed `v` after `gap` metres
    /// of chase.
    fn coast_speed(&self, gap: f64, v: f64) -> f64 {
        v.max(0.3) * coast_ratio(self.coast * gap.max(0.0) * self.cfg.brake_margin)
    }

    /// Room (m) between the walls and the steady turning circle to port (`dir` +1) or
    /// starboard (-1) from this pose; negative when the circle leaves the pool.
    fn turn_room(&self, v: &VehicleState, dir: f64) -> f64 {
        let r = self.min_radius * 1.2;
        let (cx, cy) = (v.x - dir * r * v.s, v.y + dir * r * v.c);
        self.half - cx.abs().max(cy.abs()) - r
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

    /// Turns a desired course away from walls and obstacles in the way.
    fn avoid(&self, pos: (f64, f64), course: f64) -> f64 {
        let mut best = self.avoid_walls(pos, course);
        for o in &self.model.cfg.obstacles {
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

    /// The guidance law: an action (throttle, steering) for a situation. `turning` carries the
    /// direction of a large turn from one call to the next.
    fn guide(&self, sit: &Situation, memory: &mut Memory) -> [f32; 2] {
        let k = &self.cfg;
        let v = &sit.vehicle;
        let pos = (v.x, v.y);
        let len = self.path.length();
        let l_s = sit.l_t - k.side_offset;
        // The loop point followed: the nearest one, unless the one followed so far is nearly
        // as near (near the loop's centre the nearest side flips back and forth).
        let (s_g, l_g) = self.path.project(pos);
        let (s_a, l_a) = if memory.s_a.is_nan() {
            (s_g, l_g)
        } else {
            let (s_n, l_n, d_n) = self.path.project_near(pos, memory.s_a, 3.0);
            if l_g.abs() < d_n - 1.0 { (s_g, l_g) } else { (s_n, l_n) }
        };
        memory.s_a = s_a;
        let station = self.station_at(sit.s_t, l_s);
        let distance = (station.0 - pos.0).hypot(station.1 - pos.1);

        // Line-of-sight onto the station track, with a lookahead that grows with the
        // cross-track error so that a merge from afar is flown within the turning radius.
        let cross = l_a - l_s;
        let lookahead = (1.5 * cross.abs()).clamp(k.lookahead, 2.0 * self.min_radius);
        let (_, (tx, ty)) = self.path.at(s_a);
        let course = ty.atan2(tx) - (cross / lookahead).atan();
        // Speed along the loop: the target's plus what coasting can shed over the gap behind it
        // (negative when just ahead), scaled by the track's length relative to the loop on
        // curves, and no faster than coasting can shed before reaching the station.
        let behind = (sit.s_t - s_a).rem_euclid(len);
        let gap = if behind > len - k.ahead_tolerance { behind - len } else { behind };
        let closing = if gap >= 0.0 {
            (k.along_gain * gap).min(k.max_closing).min(self.coast_speed(gap, sit.v_t) - sit.v_t.max(0.3))
        } else {
            k.along_gain * gap
        };
        let kappa = self.path.curvature(s_a);
        let speed =
            ((sit.v_t + closing) * (1.0 - kappa * l_s).max(0.2)).min(self.coast_speed(distance, sit.v_t));
        let course = self.avoid(pos, course);
        let (u, r) = (v.u, v.r);
        // Course over ground differs from heading by the drift angle (sideslip and current).
        let (cb_u, cb_v) = v.world_to_body(sit.current.0, sit.current.1);
        let (gu, gv) = (u + cb_u, v.v + cb_v);
        let slip = if gu.hypot(gv) > 0.2 { gv.atan2(gu) } else { 0.0 };
        let mut heading_err = wrap(course - slip - v.heading());
        // A large turn goes the way chosen when it began: towards the side whose turning
        // circle fits in the pool.
        let turning = &mut memory.turning;
        if heading_err.abs() > PI / 2.0 {
            if *turning == 0.0 {
                let short = heading_err.signum();
                let (near, far) = (self.turn_room(v, short), self.turn_room(v, -short));
                *turning = if near < 0.5 && far > near { -short } else { short };
            }
            if heading_err.signum() != *turning {
                heading_err += *turning * 2.0 * PI;
            }
        } else if heading_err.abs() < PI / 3.0 {
            *turning = 0.0;
        }
        // `speed` is over ground along the track; the water carries the vehicle by the current's
        // component along it, so that much less (or more) is asked of the surge through the water.
        let along_current =
            if k.current_feed_forward { sit.current.0 * tx + sit.current.1 * ty } else { 0.0 };
        let u_d = if heading_err.abs() > PI / 3.0 {
            k.turn_speed
        } else {
            (speed - along_current).clamp(k.min_speed, k.max_speed)
        };

        // Rudder: a curvature demand (pure pursuit of the course over the steering lookahead)
        // through the model's turn table, plus yaw-rate feedback scheduled by speed.
        let u_eff = u.max(0.2);
        let kappa_max = 1.0 / self.min_radius;
        let kappa_d = if heading_err.abs() > PI / 2.0 {
            heading_err.signum() * kappa_max
        } else {
            (2.0 * heading_err.sin() / k.steering_lookahead).clamp(-kappa_max, kappa_max)
        };
        let port_rudder = self.rudder_for(kappa_d) + k.yaw_rate_gain * (u_eff * kappa_d - r) / u_eff;
        // Surge: drag feed-forward plus feedback; zero thrust coasts.
        let thrust = self.surge_drag * u_d * u_d + k.speed_gain * (u_d - u);
        [
            (2.0 * (thrust / self.max_thrust).clamp(0.0, 1.0) - 1.0) as f32,
            (port_rudder / self.max_rudder).clamp(-1.0, 1.0) as f32,
        ]
    }

    /// Cost of a manoeuvre followed by the guidance law, simulated to the horizon with the
    /// vehicle model against the target's predicted motion along its loop: the sum over plan
    /// steps of the distance to the station, the final distance counted `TERMINAL_WEIGHT` more
    /// times, and contact penalties; infinite when the simulation diverges.
    fn plan_cost(&self, sit: &Situation, act: ActuatorState, plan: Manoeuvre, cost_bound: f64) -> f64 {
        let k = &self.cfg;
        let m = &self.model;
        let steps = (k.plan_horizon / k.plan_step).round() as usize;
        let (mut sim, mut act, mut memory) = (*sit, act, self.memory);
        let l_s = sit.l_t - k.side_offset;
        let mut cost = 0.0;
        let mut last = 0.0;
        for i in 0..steps {
            let a = plan.action(i as f64 * k.plan_step, self.guide(&sim, &mut memory));
            let cmd = m.actuators().command(a[0], a[1]);
            let contacts =
                m.advance(&mut sim.vehicle, &mut act, cmd, k.plan_step, k.plan_substeps, sim.current);
            sim.s_t += sim.v_t * k.plan_step;
            let st = self.station_at(sim.s_t, l_s);
            last = (sim.vehicle.x - st.0).hypot(sim.vehicle.y - st.1);
            if !last.is_finite() {
                // A diverged simulation says nothing about the plan: never choose it.
                return f64::INFINITY;
            }
            cost += last;
            if contacts.obstacle {
                return cost + COLLISION_COST;
            }
            if contacts.wall {
                cost += k.wall_cost;
            }
            if cost >= cost_bound {
                return cost;
            }
        }
        cost + TERMINAL_WEIGHT * last
    }

    /// Planning pays near the target (overshoots, station keeping) and near walls and
    /// obstacles; far from all of them a plan cannot see past the first turn, so the guidance
    /// law alone decides.
    fn worth_planning(&self, sit: &Situation) -> bool {
        let k = &self.cfg;
        let v = &sit.vehicle;
        let st = self.station_at(sit.s_t, sit.l_t - k.side_offset);
        let near_target = (st.0 - v.x).hypot(st.1 - v.y) < k.plan_distance;
        let near_wall = v.x.abs().max(v.y.abs()) > self.half - k.plan_distance / 2.0;
        let near_obstacle = self
            .model
            .cfg
            .obstacles
            .iter()
            .any(|o| (o.x - v.x).hypot(o.y - v.y) < o.radius + k.plan_distance / 2.0);
        near_target || near_wall || near_obstacle
    }

    /// The candidate manoeuvres besides the guidance law: every action of the grid, held.
    fn holds(&self) -> impl Iterator<Item = Manoeuvre> {
        let hold = self.cfg.plan_hold;
        THROTTLES.iter().flat_map(move |&t| STEERINGS.iter().map(move |&s| Manoeuvre::Hold([t, s], hold)))
    }

    /// The cheapest manoeuvre from this situation.
    fn choose(&self, sit: &Situation, act: ActuatorState) -> Manoeuvre {
        let mut best = Manoeuvre::Guide;
        let mut best_cost = self.plan_cost(sit, act, best, f64::INFINITY);
        for plan in self.holds() {
            let cost = self.plan_cost(sit, act, plan, best_cost);
            if cost < best_cost {
                (best, best_cost) = (plan, cost);
            }
        }
        best
    }

    /// The situation the observation shows, with the velocity through the water taken as the
    /// velocity over ground less the estimated current.
    fn situation(&self, obs: &[f32]) -> (Situation, ActuatorState) {
        let g = |i: usize| f64::from(obs[i]);
        let (c, s) = (g(OBS_HEADING), g(OBS_HEADING + 1));
        let mut vehicle = VehicleState {
            x: g(OBS_AUV_POS),
            y: g(OBS_AUV_POS + 1),
            c,
            s,
            u: 0.0,
            v: 0.0,
            r: g(OBS_BODY_VEL + 2),
        };
        let (cu, cv) = vehicle.world_to_body(self.current.0, self.current.1);
        (vehicle.u, vehicle.v) = (g(OBS_BODY_VEL) - cu, g(OBS_BODY_VEL + 1) - cv);
        let (s_t, l_t) = self.path.project((g(OBS_TARGET_POS), g(OBS_TARGET_POS + 1)));
        let v_t = g(OBS_TARGET_VEL_BODY).hypot(g(OBS_TARGET_VEL_BODY + 1));
        let act = ActuatorState {
            thrust: g(OBS_ACTUATORS) * self.max_thrust,
            rudder: -g(OBS_ACTUATORS + 1) * self.max_rudder,
        };
        (Situation { vehicle, current: self.current, s_t, l_t, v_t }, act)
    }

    /// Updates the current estimate from where the model put the vehicle after the last action
    /// and where the observation shows it (skipped after contacts, which the model does not
    /// predict well).
    fn update_current(&mut self, obs: &[f32]) {
        let Some((mut v, mut act, a)) = self.last else { return };
        let m = &self.model;
        let dt = m.cfg.episode.dt;
        let cmd = m.actuators().command(a[0], a[1]);
        let contacts = m.advance(&mut v, &mut act, cmd, dt, m.cfg.episode.substeps, self.current);
        if contacts.wall || contacts.obstacle {
            return;
        }
        let gain = self.cfg.current_gain;
        self.current.0 += gain * (f64::from(obs[OBS_AUV_POS]) - v.x) / dt;
        self.current.1 += gain * (f64::from(obs[OBS_AUV_POS + 1]) - v.y) / dt;
        let speed = self.current.0.hypot(self.current.1);
        if speed > MAX_CURRENT {
            self.current = (self.current.0 * MAX_CURRENT / speed, self.current.1 * MAX_CURRENT / speed);
        }
    }
}

impl Policy for Expert {
    fn name(&self) -> String {
        "expert".into()
    }

    fn reset(&mut self) {
        self.memory = Memory::NEW;
        self.current = (0.0, 0.0);
        self.last = None;
        self.manoeuvre = Manoeuvre::Guide;
        self.elapsed = f64::INFINITY;
    }

    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        self.update_current(obs);
        let (sit, act) = self.situation(obs);
        if self.cfg.plan && self.elapsed >= self.cfg.replan_every - 1e-9 {
            self.manoeuvre =
                if self.worth_planning(&sit) { self.choose(&sit, act) } else { Manoeuvre::Guide };
            self.elapsed = 0.0;
        }
        let mut memory = self.memory;
        let guided = self.guide(&sit, &mut memory);
        self.memory = memory;
        let a = self.manoeuvre.action(self.elapsed, guided);
        self.elapsed += self.model.cfg.episode.dt;
        self.last = Some((sit.vehicle, act, a));
        action[..2].copy_from_slice(&a);
    }

    fn executed(&mut self, action: &[f32]) {
        if let Some(last) = &mut self.last {
            last.2 = [action[0], action[1]];
        }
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

    #[test]
    fn the_turn_table_matches_the_model_and_inverts() {
        let scene = SceneConfig::default();
        let e = Expert::new(&scene);
        // The model turns with about 6.7 m at 10 deg and 5.8 m at 15 deg.
        assert!((1.0 / e.turns[TURN_TABLE - 1] - 5.8).abs() < 0.3, "{:?}", e.turns);
        for kappa in [0.02, 0.1, 0.15, -0.12] {
            let rudder = e.rudder_for(kappa);
            let i = rudder.abs() / e.max_rudder * (TURN_TABLE - 1) as f64;
            let (lo, hi) = (i.floor() as usize, (i.ceil() as usize).min(TURN_TABLE - 1));
            let back = e.turns[lo] + (e.turns[hi] - e.turns[lo]) * (i - i.floor());
            assert!((back - kappa.abs()).abs() < 1e-9 && rudder.signum() == kappa.signum());
        }
    }

    /// Every candidate the expert weighs along a tracking run, in the obstacle scene, simulates
    /// to a finite cost: with one 0.3 s step per plan most of them diverged.
    #[test]
    fn plans_along_a_tracking_run_simulate_without_diverging() {
        use crate::auv_env::{AuvEnv, Mode};
        use crate::env::Env;
        use crate::scene::Scene;
        use mag_protocol::spaces::AUV_OBS_DIM;
        let scene = Scene::load("scene3").unwrap().auv().unwrap().clone();
        let mut expert = Expert::new(&scene);
        let mut env = AuvEnv::new(AuvModel::new(&scene), Mode::Tracking { steps: 400 });
        let mut obs = vec![0.0f32; AUV_OBS_DIM];
        let mut action = [0.0f32; 2];
        let plans: Vec<Manoeuvre> = std::iter::once(Manoeuvre::Guide).chain(expert.holds()).collect();
        for episode in 0..2 {
            env.reset(episode, &mut obs).unwrap();
            expert.reset();
            for step in 0..400 {
                let (sit, act) = expert.situation(&obs);
                for &plan in &plans {
                    let cost = expert.plan_cost(&sit, act, plan, f64::INFINITY);
                    assert!(cost.is_finite(), "episode {episode} step {step}: {plan:?} costs {cost}");
                }
                expert.act(&obs, &mut action);
                env.step(&action, &mut obs).unwrap();
            }
        }
    }
}
