//! Propeller and rudder: the action of eq. (7) mapped through the input matrix, rate-limited.

use crate::config::ActuatorConfig;

/// Current thrust (N) and rudder angle (rad; positive gives a clockwise turn, as in the model).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActuatorState {
    pub thrust: f64,
    pub rudder: f64,
}

/// Limits in SI units, converted once from the config.
#[derive(Debug, Clone, Copy)]
pub struct Actuators {
    max_thrust: f64,
    max_rudder: f64,
    thrust_rate: f64,
    rudder_rate: f64,
}

impl Actuators {
    pub fn new(cfg: &ActuatorConfig) -> Self {
        Self {
            max_thrust: cfg.max_thrust,
            max_rudder: cfg.max_rudder_deg.to_radians(),
            thrust_rate: cfg.thrust_rate,
            rudder_rate: cfg.rudder_rate_deg.to_radians(),
        }
    }

    pub fn max_thrust(&self) -> f64 {
        self.max_thrust
    }

    pub fn max_rudder(&self) -> f64 {
        self.max_rudder
    }

    /// Commanded (thrust, rudder) for an action (throttle, steering), each clipped to [-1, 1].
    /// Steering +1 turns to port (counter-clockwise), which with the model's signs is negative
    /// rudder.
    pub fn command(&self, throttle: f32, steering: f32) -> (f64, f64) {
        let t = f64::from(throttle.clamp(-1.0, 1.0));
        let s = f64::from(steering.clamp(-1.0, 1.0));
        ((t + 1.0) * 0.5 * self.max_thrust, -s * self.max_rudder)
    }

    /// Moves the actuators towards the command over `h` seconds at their rate limits.
    pub fn advance(&self, st: &mut ActuatorState, cmd: (f64, f64), h: f64) {
        let dt = self.thrust_rate * h;
        let dr = self.rudder_rate * h;
        st.thrust += (cmd.0 - st.thrust).clamp(-dt, dt);
        st.rudder += (cmd.1 - st.rudder).clamp(-dr, dr);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_map_to_the_full_ranges_and_are_clipped() {
        let a = Actuators::new(&ActuatorConfig::default());
        assert_eq!(a.command(-1.0, 0.0), (0.0, 0.0));
        assert_eq!(a.command(1.0, 0.0).0, 9.0);
        assert_eq!(a.command(7.0, -3.0), (9.0, 15f64.to_radians()));
        assert_eq!(a.command(0.0, 1.0).1, -15f64.to_radians());
    }

    #[test]
    fn actuators_move_at_their_rate_limits() {
        let a = Actuators::new(&ActuatorConfig::default());
        let mut st = ActuatorState::default();
        a.advance(&mut st, a.command(1.0, 1.0), 0.1);
        assert!((st.thrust - 0.9).abs() < 1e-12);
        assert!((st.rudder + 6f64.to_radians()).abs() < 1e-12);
        for _ in 0..20 {
            a.advance(&mut st, a.command(1.0, 1.0), 0.1);
        }
        assert_eq!(st.thrust, 9.0);
        assert!((st.rudder + 15f64.to_radians()).abs() < 1e-12);
    }
}
