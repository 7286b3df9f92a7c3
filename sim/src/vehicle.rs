//! The 3-DOF vehicle model of eqs. (1)-(6): rigid body plus hydrodynamics, integrated with RK4.
//!
//! The state holds the heading as a unit vector (cos psi, sin psi) rather than the angle, which
//! keeps the kinematics free of trigonometry inside the integrator: psi_dot = r becomes
//! (c, s)_dot = r (-s, c). The velocities (u, v, r) are relative to the water, so a current acts
//! through the hydrodynamic terms while the kinematics add it back (Fossen's relative-velocity
//! form for a slowly varying, irrotational current).

use nalgebra::{Matrix3, Vector3};

use crate::config::VehicleConfig;

/// Position, heading and water-relative body velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Position (m).
    pub x: f64,
    pub y: f64,
    /// Heading unit vector (cos psi, sin psi).
    pub c: f64,
    pub s: f64,
    /// Surge (m/s), sway (m/s, positive to port) and yaw rate (rad/s, positive counter-clockwise),
    /// relative to the water.
    pub u: f64,
    pub v: f64,
    pub r: f64,
}

impl VehicleState {
    /// At rest at (x, y), heading psi (rad).
    pub fn at_rest(x: f64, y: f64, psi: f64) -> Self {
        let (s, c) = psi.sin_cos();
        Self { x, y, c, s, u: 0.0, v: 0.0, r: 0.0 }
    }

    pub fn heading(&self) -> f64 {
        self.s.atan2(self.c)
    }

    /// Body-frame velocity to the pool frame.
    pub fn body_to_world(&self, bx: f64, by: f64) -> (f64, f64) {
        (self.c * bx - self.s * by, self.s * bx + self.c * by)
    }

    /// Pool-frame vector to the body frame.
    pub fn world_to_body(&self, wx: f64, wy: f64) -> (f64, f64) {
        (self.c * wx + self.s * wy, -self.s * wx + self.c * wy)
    }

    fn add_scaled(&self, d: &Derivative, h: f64) -> Self {
        Self {
            x: self.x + h * d.x,
            y: self.y + h * d.y,
            c: self.c + h * d.c,
            s: self.s + h * d.s,
            u: self.u + h * d.u,
            v: self.v + h * d.v,
            r: self.r + h * d.r,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Derivative {
    x: f64,
    y: f64,
    c: f64,
    s: f64,
    u: f64,
    v: f64,
    r: f64,
}

/// The model with its mass matrix inverted once.
#[derive(Debug, Clone)]
pub struct Hydrodynamics {
    cfg: VehicleConfig,
    m_inv: Matrix3<f64>,
}

impl Hydrodynamics {
    /// Precomputes M^-1; the config must have passed validation (M positive definite).
    pub fn new(cfg: &VehicleConfig) -> Self {
        let m = Matrix3::new(
            cfg.mass - cfg.x_udot,
            0.0,
            0.0,
            0.0,
            cfg.mass - cfg.y_vdot,
            -cfg.y_rdot,
            0.0,
            -cfg.n_vdot,
            cfg.izz - cfg.n_rdot,
        );
        let m_inv = m.try_inverse().expect("a validated mass matrix is invertible");
        Self { cfg: cfg.clone(), m_inv }
    }

    /// Body accelerations (u_dot, v_dot, r_dot) for thrust (N) and rudder angle (rad).
    pub fn acceleration(&self, u: f64, v: f64, r: f64, thrust: f64, rudder: f64) -> Vector3<f64> {
        let c = &self.cfg;
        let m = c.mass;
        let uu_d = u * u * rudder;
        let x = c.x_uu * u * u.abs() + (c.x_vr + m) * v * r + c.x_rr * r * r + thrust;
        let y = c.y_vv * v * v.abs()
            + c.y_rr * r * r.abs()
            + c.y_uv * u * v
            + (c.y_ur - m) * u * r
            + c.y_uudr * uu_d;
        let n =
            c.n_vv * v * v.abs() + c.n_rr * r * r.abs() + c.n_uv * u * v + c.n_ur * u * r + c.n_uudr * uu_d;
        self.m_inv * Vector3::new(x, y, n)
    }

    fn derivative(&self, st: &VehicleState, thrust: f64, rudder: f64, cur: (f64, f64)) -> Derivative {
        let a = self.acceleration(st.u, st.v, st.r, thrust, rudder);
        Derivative {
            x: st.c * st.u - st.s * st.v + cur.0,
            y: st.s * st.u + st.c * st.v + cur.1,
            c: -st.s * st.r,
            s: st.c * st.r,
            u: a.x,
            v: a.y,
            r: a.z,
        }
    }

    /// One RK4 step of `h` seconds with thrust, rudder and the current (pool frame, m/s) held.
    pub fn rk4(&self, st: &VehicleState, h: f64, thrust: f64, rudder: f64, cur: (f64, f64)) -> VehicleState {
        let k1 = self.derivative(st, thrust, rudder, cur);
        let k2 = self.derivative(&st.add_scaled(&k1, h / 2.0), thrust, rudder, cur);
        let k3 = self.derivative(&st.add_scaled(&k2, h / 2.0), thrust, rudder, cur);
        let k4 = self.derivative(&st.add_scaled(&k3, h), thrust, rudder, cur);
        let sum = Derivative {
            x: k1.x + 2.0 * (k2.x + k3.x) + k4.x,
            y: k1.y + 2.0 * (k2.y + k3.y) + k4.y,
            c: k1.c + 2.0 * (k2.c + k3.c) + k4.c,
            s: k1.s + 2.0 * (k2.s + k3.s) + k4.s,
            u: k1.u + 2.0 * (k2.u + k3.u) + k4.u,
            v: k1.v + 2.0 * (k2.v + k3.v) + k4.v,
            r: k1.r + 2.0 * (k2.r + k3.r) + k4.r,
        };
        let mut next = st.add_scaled(&sum, h / 6.0);
        let norm = (next.c * next.c + next.s * next.s).sqrt();
        next.c /= norm;
        next.s /= norm;
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Integrates from rest for `seconds` with fixed thrust and rudder; returns the state and
    /// the yaw rate averaged over the last 10 s.
    fn run(thrust: f64, rudder_deg: f64, h: f64, seconds: f64) -> VehicleState {
        let hy = Hydrodynamics::new(&VehicleConfig::default());
        let mut st = VehicleState::at_rest(0.0, 0.0, 0.0);
        for _ in 0..(seconds / h).round() as usize {
            st = hy.rk4(&st, h, thrust, rudder_deg.to_radians(), (0.0, 0.0));
        }
        st
    }

    #[test]
    fn cruise_thrust_gives_steady_surge_of_1_54_m_per_s() {
        let st = run(3.86, 0.0, 0.05, 120.0);
        assert!((st.u - 1.544).abs() / 1.544 < 0.05, "u = {}", st.u);
        assert!(st.v.abs() < 1e-9 && st.r.abs() < 1e-9);
    }

    #[test]
    fn ten_degrees_of_rudder_turns_with_a_radius_of_6_7_m() {
        let st = run(3.86, 10.0, 0.05, 120.0);
        let speed = st.u.hypot(st.v);
        let radius = speed / st.r.abs();
        assert!((radius - 6.7).abs() / 6.7 < 0.05, "radius = {radius}");
        assert!((st.u - 1.33).abs() < 0.05, "u = {}", st.u);
        assert!(st.r < 0.0, "positive rudder turns clockwise, r = {}", st.r);
    }

    #[test]
    fn fifteen_degrees_turns_tighter_than_ten() {
        let st = run(3.86, -15.0, 0.05, 120.0);
        let radius = st.u.hypot(st.v) / st.r.abs();
        assert!((radius - 5.8).abs() / 5.8 < 0.05, "radius = {radius}");
        assert!(st.r > 0.0);
    }

    #[test]
    fn the_control_step_integrates_as_the_fine_step_does() {
        let fine = run(5.0, 8.0, 0.01, 30.0);
        let coarse = run(5.0, 8.0, 0.05, 30.0);
        assert!((fine.x - coarse.x).abs() < 1e-3 && (fine.y - coarse.y).abs() < 1e-3);
        assert!((fine.u - coarse.u).abs() < 1e-5);
    }

    #[test]
    fn without_thrust_the_vehicle_only_coasts_down() {
        let hy = Hydrodynamics::new(&VehicleConfig::default());
        let mut st = VehicleState { u: 1.5, ..VehicleState::at_rest(0.0, 0.0, 0.0) };
        let mut last = st.u;
        for _ in 0..500 {
            st = hy.rk4(&st, 0.05, 0.0, 0.0, (0.0, 0.0));
            assert!(st.u <= last && st.u > 0.0);
            last = st.u;
        }
        // du/dt = -(1.62 / 31.41) u^2 -> u(t) = u0 / (1 + k u0 t)
        let k = 1.62 / (299.0 / 9.81 + 0.93);
        let expected = 1.5 / (1.0 + k * 1.5 * 25.0);
        assert!((st.u - expected).abs() < 1e-6, "{} vs {expected}", st.u);
    }

    #[test]
    fn a_current_carries_a_vehicle_at_rest_with_the_water() {
        let hy = Hydrodynamics::new(&VehicleConfig::default());
        let mut st = VehicleState::at_rest(0.0, 0.0, 0.3);
        for _ in 0..100 {
            st = hy.rk4(&st, 0.1, 0.0, 0.0, (0.2, -0.1));
        }
        assert!((st.x - 2.0).abs() < 1e-9 && (st.y + 1.0).abs() < 1e-9);
        assert!((st.heading() - 0.3).abs() < 1e-12);
    }
}
