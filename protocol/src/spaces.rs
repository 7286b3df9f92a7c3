//! Observation and action spaces of the AUV tracking task.
//!
//! The layout is fixed: every actor, learner, discriminator and demonstration file uses
//! [`AUV_OBS_DIM`] floats per observation, in the order of the `OBS_*` indices below. Units are SI
//! (metres, metres per second, radians per second); rays and actuator states are normalised.
//! A change of layout is a change of [`crate::demo::FORMAT_VERSION`] and of the protocol version.

/// Number of light-sensor rays, evenly spread over the +-60 deg cone (section 4.1 of the paper).
pub const SENSOR_RAYS: usize = 7;

/// AUV position in the pool frame, x then y (m). The pool is centred at (0, 0).
pub const OBS_AUV_POS: usize = 0;
/// Target position in the pool frame, x then y (m).
pub const OBS_TARGET_POS: usize = 2;
/// Heading as (cos psi, sin psi); psi is measured counter-clockwise from the x axis.
pub const OBS_HEADING: usize = 4;
/// Body-frame velocity over ground: surge u (m/s), sway v (m/s, positive to port), yaw rate r (rad/s,
/// positive counter-clockwise).
pub const OBS_BODY_VEL: usize = 6;
/// Target position in the body frame, forward then port (m).
pub const OBS_TARGET_BODY: usize = 9;
/// Target velocity over ground in the body frame, forward then port (m/s), estimated over the last
/// control step (what a tracking sensor reports; a single position does not reveal it).
pub const OBS_TARGET_VEL_BODY: usize = 11;
/// Light-sensor rays: free distance to walls and obstacles divided by the sensor range, in [0, 1]
/// (1 = nothing within range), from the leftmost (+60 deg) to the rightmost (-60 deg) ray.
pub const OBS_RAYS: usize = 13;
/// 1 when the target is inside the sensor cone (within range and +-60 deg), else 0.
pub const OBS_TARGET_IN_CONE: usize = OBS_RAYS + SENSOR_RAYS;
/// Actuator states: thrust / max thrust in [0, 1], rudder / max rudder in [-1, 1] (positive turns to
/// port, i.e. counter-clockwise).
pub const OBS_ACTUATORS: usize = OBS_TARGET_IN_CONE + 1;
/// Observation size of the AUV task.
pub const AUV_OBS_DIM: usize = OBS_ACTUATORS + 2;

/// Action size of the AUV task: (throttle, steering), each in [-1, 1] (eq. 7 of the paper).
/// Throttle -1 is zero thrust and +1 full thrust; steering +1 is full rudder to port.
pub const AUV_ACT_DIM: usize = 2;

/// Name, lower and upper bound of every observation component, in layout order (infinite where
/// the physics sets no bound), for the observation space of a Gymnasium binding.
pub const AUV_OBS_LAYOUT: [(&str, f32, f32); AUV_OBS_DIM] = [
    ("auv_x", f32::NEG_INFINITY, f32::INFINITY),
    ("auv_y", f32::NEG_INFINITY, f32::INFINITY),
    ("target_x", f32::NEG_INFINITY, f32::INFINITY),
    ("target_y", f32::NEG_INFINITY, f32::INFINITY),
    ("cos_heading", -1.0, 1.0),
    ("sin_heading", -1.0, 1.0),
    ("surge", f32::NEG_INFINITY, f32::INFINITY),
    ("sway", f32::NEG_INFINITY, f32::INFINITY),
    ("yaw_rate", f32::NEG_INFINITY, f32::INFINITY),
    ("target_forward", f32::NEG_INFINITY, f32::INFINITY),
    ("target_port", f32::NEG_INFINITY, f32::INFINITY),
    ("target_vel_forward", f32::NEG_INFINITY, f32::INFINITY),
    ("target_vel_port", f32::NEG_INFINITY, f32::INFINITY),
    ("ray_0", 0.0, 1.0),
    ("ray_1", 0.0, 1.0),
    ("ray_2", 0.0, 1.0),
    ("ray_3", 0.0, 1.0),
    ("ray_4", 0.0, 1.0),
    ("ray_5", 0.0, 1.0),
    ("ray_6", 0.0, 1.0),
    ("target_in_cone", 0.0, 1.0),
    ("thrust", 0.0, 1.0),
    ("rudder", -1.0, 1.0),
];

/// Name of every action component, in layout order; each is in [-1, 1].
pub const AUV_ACT_NAMES: [&str; AUV_ACT_DIM] = ["throttle", "steering"];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_contiguous_and_complete() {
        assert_eq!(OBS_TARGET_POS, OBS_AUV_POS + 2);
        assert_eq!(OBS_HEADING, OBS_TARGET_POS + 2);
        assert_eq!(OBS_BODY_VEL, OBS_HEADING + 2);
        assert_eq!(OBS_TARGET_BODY, OBS_BODY_VEL + 3);
        assert_eq!(OBS_TARGET_VEL_BODY, OBS_TARGET_BODY + 2);
        assert_eq!(OBS_RAYS, OBS_TARGET_VEL_BODY + 2);
        assert_eq!(AUV_OBS_DIM, 23);
    }
}
