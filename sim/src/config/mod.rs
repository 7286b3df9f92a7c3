//! Scene configuration: every physical parameter of a scene, with its unit and default.
//!
//! A scene is a TOML file (see `configs/`). Sections and fields that a file leaves out take the
//! defaults documented here; an unknown field is an error. [`SceneConfig::validate`] names the
//! first field whose value cannot be simulated.

use serde::{Deserialize, Serialize};

mod expert;

pub use self::expert::ExpertConfig;

/// A complete AUV tracking scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Scene name, as given on the command line and written into demonstration headers.
    /// Default "scene1".
    pub name: String,
    pub vehicle: VehicleConfig,
    pub actuators: ActuatorConfig,
    pub pool: PoolConfig,
    pub target: TargetConfig,
    pub current: CurrentConfig,
    /// Cylindrical obstacles standing on the pool floor. Default none.
    pub obstacles: Vec<Obstacle>,
    pub sensor: SensorConfig,
    pub reward: RewardConfig,
    pub episode: EpisodeConfig,
    /// The expert that demonstrates this scene and gives every table its reference row.
    pub expert: ExpertConfig,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            name: "scene1".into(),
            vehicle: VehicleConfig::default(),
            actuators: ActuatorConfig::default(),
            pool: PoolConfig::default(),
            target: TargetConfig::default(),
            current: CurrentConfig::default(),
            obstacles: Vec::new(),
            sensor: SensorConfig::default(),
            reward: RewardConfig::default(),
            episode: EpisodeConfig::default(),
            expert: ExpertConfig::default(),
        }
    }
}

/// Rigid-body and hydrodynamic coefficients of the 3-DOF (surge, sway, yaw) model, eqs. (1)-(6)
/// of the paper. Defaults: the REMUS 100 identified by Prestero (2001). Force coefficients are in
/// SI units (kg, kg/m, kg m, kg/rad ...), as in the thesis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    /// Mass m (kg). Default 30.48 (weight 299 N).
    pub mass: f64,
    /// Yaw moment of inertia I_zz (kg m^2). Default 3.45.
    pub izz: f64,
    /// Added mass in surge X_udot (kg). Default -0.93.
    pub x_udot: f64,
    /// Added mass in sway Y_vdot (kg). Default -35.5.
    pub y_vdot: f64,
    /// Added mass coupling Y_rdot (kg m). Default 1.93.
    pub y_rdot: f64,
    /// Added mass coupling N_vdot (kg m). Default 1.93.
    pub n_vdot: f64,
    /// Added inertia in yaw N_rdot (kg m^2). Default -4.88.
    pub n_rdot: f64,
    /// Surge drag X_u|u| (kg/m). Default -1.62.
    pub x_uu: f64,
    /// Added-mass cross term X_vr (kg). Default 35.5.
    pub x_vr: f64,
    /// Added-mass cross term X_rr (kg m). Default -1.93.
    pub x_rr: f64,
    /// Sway drag Y_v|v| (kg/m). Default -1310.
    pub y_vv: f64,
    /// Cross-flow drag Y_r|r| (kg m). Default 0.632.
    pub y_rr: f64,
    /// Body lift and fin lift Y_uv (kg/m). Default -28.6.
    pub y_uv: f64,
    /// Added mass, lift and fin term Y_ur (kg). Default 5.22.
    pub y_ur: f64,
    /// Rudder lift Y_uu delta (kg/(m rad)). Default 9.64.
    pub y_uudr: f64,
    /// Cross-flow drag N_v|v| (kg). Default -3.18.
    pub n_vv: f64,
    /// Yaw drag N_r|r| (kg m^2). Default -94.0.
    pub n_rr: f64,
    /// Body and fin lift moment N_uv (kg). Default -24.0.
    pub n_uv: f64,
    /// Added mass, lift and fin moment N_ur (kg m). Default -2.00.
    pub n_ur: f64,
    /// Rudder moment N_uu delta (kg/rad). Default -6.15.
    pub n_uudr: f64,
    /// Half the hull length (m): the hull is a capsule of this half-length around the centre.
    /// Default 0.665 (length 1.33 m).
    pub half_length: f64,
    /// Hull radius (m). Default 0.095 (diameter 0.19 m).
    pub hull_radius: f64,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        Self {
            mass: 299.0 / 9.81,
            izz: 3.45,
            x_udot: -0.93,
            y_vdot: -35.5,
            y_rdot: 1.93,
            n_vdot: 1.93,
            n_rdot: -4.88,
            x_uu: -1.62,
            x_vr: 35.5,
            x_rr: -1.93,
            y_vv: -1310.0,
            y_rr: 0.632,
            y_uv: -28.6,
            y_ur: 5.22,
            y_uudr: 9.64,
            n_vv: -3.18,
            n_rr: -94.0,
            n_uv: -24.0,
            n_ur: -2.00,
            n_uudr: -6.15,
            half_length: 0.665,
            hull_radius: 0.095,
        }
    }
}

/// Propeller and rudder: the input side of eq. (5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorConfig {
    /// Maximum propeller thrust T_max (N); throttle -1..1 maps linearly to 0..T_max.
    /// Default 9.0, a top speed of about 2.36 m/s (the REMUS 100 is rated to about 2.5 m/s).
    pub max_thrust: f64,
    /// Maximum rudder angle (deg). Default 15.
    pub max_rudder_deg: f64,
    /// Maximum rate of change of thrust (N/s). Default 9.0 (zero to full in 1 s, the propeller's
    /// time constant).
    pub thrust_rate: f64,
    /// Maximum rudder rate (deg/s). Default 60.
    pub rudder_rate_deg: f64,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        Self { max_thrust: 9.0, max_rudder_deg: 15.0, thrust_rate: 9.0, rudder_rate_deg: 60.0 }
    }
}

/// The pool: a square centred at (0, 0) (section 4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoolConfig {
    /// Side length (m). Default 25.
    pub size: f64,
}

impl Default for PoolConfig {
    fn default() -> Self {
        Self { size: 25.0 }
    }
}

/// The target: it circles the loop wp1 (-h, -h) -> wp2 (h, -h) -> wp3 (h, h) -> wp4 (-h, h) -> wp1,
/// counter-clockwise, with noise on its speed and heading, so it wanders smoothly about the loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetConfig {
    /// Half the side of the waypoint square, h (m). Default 8.
    pub half_size: f64,
    /// Radius of the rounded corners (m). Default 6: the vehicle's tightest steady turn is about
    /// 5.8 m, so a loop with sharper corners cannot be followed closely by any controller.
    pub corner_radius: f64,
    /// Mean speed along the loop (m/s). Default 0.5.
    pub speed: f64,
    /// Standard deviation of the speed noise, as a fraction of the mean speed. Default 0.05.
    pub speed_noise: f64,
    /// Standard deviation of the noise on the target's heading relative to its loop (rad).
    /// Default 0.1.
    pub heading_noise: f64,
    /// The target steers back towards its loop with a heading of -offset / lateral_return
    /// (m). Default 3.
    pub lateral_return: f64,
    /// Correlation time of the speed and heading noises, Ornstein-Uhlenbeck processes (s).
    /// Default 5.
    pub noise_time: f64,
    /// Contact radius of the target (m). Default 0.25.
    pub radius: f64,
    /// Time constant with which a pushed target returns to its loop (s). Default 2.
    pub return_time: f64,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            half_size: 8.0,
            corner_radius: 6.0,
            speed: 0.5,
            speed_noise: 0.05,
            heading_noise: 0.1,
            lateral_return: 3.0,
            noise_time: 5.0,
            radius: 0.25,
            return_time: 2.0,
        }
    }
}

/// Ocean current (scene 2), acting through the velocity relative to the water. Its speed is a
/// first-order Gauss-Markov process reverting to the speed drawn at reset, its direction a
/// random walk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CurrentConfig {
    /// Whether there is a current at all. Default false.
    pub enabled: bool,
    /// Lowest mean speed drawn at reset (m/s). Default 0.1.
    pub min_speed: f64,
    /// Highest mean speed drawn at reset (m/s). Default 0.3.
    pub max_speed: f64,
    /// Speed is kept within 0..limit (m/s). Default 0.5.
    pub speed_limit: f64,
    /// Reversion rate mu of the speed (1/s). Default 0.05.
    pub reversion: f64,
    /// Intensity of the speed's white noise (m/s per sqrt(s)). Default 0.02.
    pub speed_noise: f64,
    /// Intensity of the direction's random walk (rad per sqrt(s)). Default 0.05.
    pub direction_noise: f64,
    /// Width of the layer along the pool walls in which the flow towards a wall fades linearly
    /// to nothing at the wall, since no water flows through it (m). 0 makes the current uniform
    /// up to the walls, pressing anything there into them. Default 3.
    pub wall_layer: f64,
}

impl Default for CurrentConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            min_speed: 0.1,
            max_speed: 0.3,
            speed_limit: 0.5,
            reversion: 0.05,
            speed_noise: 0.02,
            direction_noise: 0.05,
            wall_layer: 3.0,
        }
    }
}

/// A vertical cylinder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Radius (m).
    pub radius: f64,
}

/// The light sensor (section 4.1): a cone of rays from the vehicle's centre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Half-angle of the cone (deg). Default 60.
    pub half_angle_deg: f64,
    /// Range (m). Default 1.5.
    pub range: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self { half_angle_deg: 60.0, range: 1.5 }
    }
}

/// The reward of eq. (11).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// Capture distance epsilon between the centres of vehicle and target (m). Default 1.0.
    pub capture_distance: f64,
    /// Reward for a capture, which ends the episode. Default 1.0.
    pub capture: f64,
    /// Reward for an obstacle collision, which ends the episode. Default -0.1.
    pub collision: f64,
    /// Reward for every other step. Default -0.001.
    pub step: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self { capture_distance: 1.0, capture: 1.0, collision: -0.1, step: -0.001 }
    }
}

/// Episode timing and start conditions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeConfig {
    /// Control step (s). Default 0.1.
    pub dt: f64,
    /// RK4 sub-steps per control step. Default 2.
    pub substeps: u32,
    /// Steps after which a training episode is truncated. Default 1000.
    pub max_steps: u32,
    /// Smallest start distance between vehicle and target (m). Default 5.
    pub min_start_distance: f64,
    /// Smallest start clearance of the hull from walls and obstacles (m). Default 1.5.
    pub start_clearance: f64,
    /// Free water required ahead of the start pose (m): the hull moved this far along its
    /// heading must still be clear, so that no episode starts nose-first into a wall it cannot
    /// turn away from (the vehicle turns with a radius of about 6 m and cannot reverse).
    /// Default 4.
    pub start_heading_room: f64,
    /// Where training episodes and recorded demonstrations start. Default `far`.
    pub start: Start,
    /// Where the episodes of the Monte Carlo tracking test start (`mag eval`, the runs' final
    /// test), kept apart from `start` so that policies trained from other starts are tested
    /// alike. Default `far`. The paper-style test always starts near.
    pub test_start: Start,
    /// How far behind the target a near start puts the vehicle's centre, measured along the
    /// target's loop (m). Default 3: beyond the capture distance, so that the first steps are a
    /// short approach, as in the paper, whose training episodes all capture within about 190 steps.
    pub near_distance: f64,
    /// With `start = "mixed"`, the fraction of episodes that start near (0..=1). Default 0.5.
    pub near_fraction: f64,
}

/// The start distribution of episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Start {
    /// At rest (relative to the ground), anywhere in the pool at least `min_start_distance` from
    /// the target, with any heading that leaves `start_heading_room` of free water ahead.
    #[default]
    Far,
    /// `near_distance` behind the target on its loop, heading along the loop at the target's
    /// speed with the thrust that holds that speed: the vehicle is already tracking, as at the
    /// start of the paper's tests (its mean coordinates cover part of one lap).
    Near,
    /// Near with probability `near_fraction`, far otherwise.
    Mixed,
}

impl Start {
    /// As written in a scene file.
    pub fn name(self) -> &'static str {
        match self {
            Start::Far => "far",
            Start::Near => "near",
            Start::Mixed => "mixed",
        }
    }
}

impl std::str::FromStr for Start {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        [Start::Far, Start::Near, Start::Mixed]
            .into_iter()
            .find(|x| x.name() == s)
            .ok_or_else(|| format!("'{s}' is not a start distribution: far, near or mixed"))
    }
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            dt: 0.1,
            substeps: 2,
            max_steps: 1000,
            min_start_distance: 5.0,
            start_clearance: 1.5,
            start_heading_room: 4.0,
            start: Start::Far,
            test_start: Start::Far,
            near_distance: 3.0,
            near_fraction: 0.5,
        }
    }
}

/// A config value that cannot be simulated, with the field named.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct InvalidField {
    pub field: String,
    pub message: String,
}

fn check(ok: bool, field: &str, message: &str) -> Result<(), InvalidField> {
    if ok { Ok(()) } else { Err(InvalidField { field: field.into(), message: message.into() }) }
}

fn positive(v: f64, field: &str) -> Result<(), InvalidField> {
    check(v.is_finite() && v > 0.0, field, &format!("must be a finite number > 0, got {v}"))
}

fn non_negative(v: f64, field: &str) -> Result<(), InvalidField> {
    check(v.is_finite() && v >= 0.0, field, &format!("must be a finite number >= 0, got {v}"))
}

impl SceneConfig {
    /// Checks that every value can be simulated; the error names the first field that cannot.
    pub fn validate(&self) -> Result<(), InvalidField> {
        check(!self.name.is_empty() && self.name.len() <= 255, "name", "must be 1..=255 bytes")?;
        let v = &self.vehicle;
        positive(v.mass, "vehicle.mass")?;
        positive(v.izz, "vehicle.izz")?;
        let coeffs = [
            v.x_udot, v.y_vdot, v.y_rdot, v.n_vdot, v.n_rdot, v.x_uu, v.x_vr, v.x_rr, v.y_vv, v.y_rr, v.y_uv,
            v.y_ur, v.y_uudr, v.n_vv, v.n_rr, v.n_uv, v.n_ur, v.n_uudr,
        ];
        check(coeffs.iter().all(|c| c.is_finite()), "vehicle", "coefficients must be finite")?;
        check(v.x_uu < 0.0, "vehicle.x_uu", "must be < 0 (drag opposes motion)")?;
        let m22 = v.mass - v.y_vdot;
        let m33 = v.izz - v.n_rdot;
        check(
            v.mass - v.x_udot > 0.0 && m22 > 0.0 && m22 * m33 - v.y_rdot * v.n_vdot > 0.0,
            "vehicle",
            "the mass matrix M of eq. (4) must be positive definite",
        )?;
        positive(v.half_length, "vehicle.half_length")?;
        positive(v.hull_radius, "vehicle.hull_radius")?;
        let a = &self.actuators;
        positive(a.max_thrust, "actuators.max_thrust")?;
        positive(a.max_rudder_deg, "actuators.max_rudder_deg")?;
        check(a.max_rudder_deg < 90.0, "actuators.max_rudder_deg", "must be < 90")?;
        positive(a.thrust_rate, "actuators.thrust_rate")?;
        positive(a.rudder_rate_deg, "actuators.rudder_rate_deg")?;
        positive(self.pool.size, "pool.size")?;
        let half = self.pool.size / 2.0;
        let t = &self.target;
        positive(t.half_size, "target.half_size")?;
        check(t.half_size < half, "target.half_size", "the loop must lie inside the pool")?;
        non_negative(t.corner_radius, "target.corner_radius")?;
        check(t.corner_radius <= t.half_size, "target.corner_radius", "must be <= half_size")?;
        positive(t.speed, "target.speed")?;
        non_negative(t.speed_noise, "target.speed_noise")?;
        non_negative(t.heading_noise, "target.heading_noise")?;
        positive(t.lateral_return, "target.lateral_return")?;
        positive(t.noise_time, "target.noise_time")?;
        positive(t.radius, "target.radius")?;
        positive(t.return_time, "target.return_time")?;
        let c = &self.current;
        non_negative(c.min_speed, "current.min_speed")?;
        check(c.max_speed >= c.min_speed, "current.max_speed", "must be >= min_speed")?;
        check(c.speed_limit >= c.max_speed, "current.speed_limit", "must be >= max_speed")?;
        non_negative(c.reversion, "current.reversion")?;
        non_negative(c.speed_noise, "current.speed_noise")?;
        non_negative(c.direction_noise, "current.direction_noise")?;
        non_negative(c.wall_layer, "current.wall_layer")?;
        check(c.wall_layer < half, "current.wall_layer", "must be less than half the pool size")?;
        for (i, o) in self.obstacles.iter().enumerate() {
            let f = |n: &str| format!("obstacles[{i}].{n}");
            check(o.x.is_finite() && o.x.abs() < half, &f("x"), "must lie inside the pool")?;
            check(o.y.is_finite() && o.y.abs() < half, &f("y"), "must lie inside the pool")?;
            positive(o.radius, &f("radius"))?;
        }
        let s = &self.sensor;
        positive(s.half_angle_deg, "sensor.half_angle_deg")?;
        check(s.half_angle_deg <= 180.0, "sensor.half_angle_deg", "must be <= 180")?;
        positive(s.range, "sensor.range")?;
        let r = &self.reward;
        positive(r.capture_distance, "reward.capture_distance")?;
        check(
            [r.capture, r.collision, r.step].iter().all(|x| x.is_finite()),
            "reward",
            "rewards must be finite",
        )?;
        let e = &self.episode;
        positive(e.dt, "episode.dt")?;
        check(e.substeps >= 1, "episode.substeps", "must be >= 1")?;
        check(e.max_steps >= 1, "episode.max_steps", "must be >= 1")?;
        non_negative(e.min_start_distance, "episode.min_start_distance")?;
        non_negative(e.start_clearance, "episode.start_clearance")?;
        non_negative(e.start_heading_room, "episode.start_heading_room")?;
        positive(e.near_distance, "episode.near_distance")?;
        check(
            (0.0..=1.0).contains(&e.near_fraction),
            "episode.near_fraction",
            &format!("must be in 0..=1, got {}", e.near_fraction),
        )?;
        check(
            e.min_start_distance < self.pool.size,
            "episode.min_start_distance",
            "must be smaller than the pool",
        )?;
        let x = &self.expert;
        check(x.side_offset.is_finite(), "expert.side_offset", "must be finite")?;
        for (v, n) in [
            (x.lookahead, "lookahead"),
            (x.steering_lookahead, "steering_lookahead"),
            (x.min_speed, "min_speed"),
            (x.turn_speed, "turn_speed"),
            (x.wall_lookahead, "wall_lookahead"),
            (x.plan_horizon, "plan_horizon"),
            (x.plan_step, "plan_step"),
            (x.replan_every, "replan_every"),
            (x.brake_margin, "brake_margin"),
        ] {
            positive(v, &format!("expert.{n}"))?;
        }
        for (v, n) in [
            (x.along_gain, "along_gain"),
            (x.max_closing, "max_closing"),
            (x.ahead_tolerance, "ahead_tolerance"),
            (x.yaw_rate_gain, "yaw_rate_gain"),
            (x.speed_gain, "speed_gain"),
            (x.obstacle_clearance, "obstacle_clearance"),
            (x.wall_margin, "wall_margin"),
            (x.plan_hold, "plan_hold"),
            (x.plan_distance, "plan_distance"),
            (x.wall_cost, "wall_cost"),
            (x.current_gain, "current_gain"),
        ] {
            non_negative(v, &format!("expert.{n}"))?;
        }
        check(x.plan_substeps >= 1, "expert.plan_substeps", "must be >= 1")?;
        check(x.max_speed >= x.min_speed, "expert.max_speed", "must be >= min_speed")?;
        check(x.brake_margin <= 1.0, "expert.brake_margin", "must be <= 1")?;
        check(x.current_gain <= 1.0, "expert.current_gain", "must be <= 1")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        SceneConfig::default().validate().unwrap();
    }

    #[test]
    fn invalid_values_name_their_field() {
        let mut c = SceneConfig::default();
        c.actuators.max_thrust = -1.0;
        assert_eq!(c.validate().unwrap_err().field, "actuators.max_thrust");
        let mut c = SceneConfig::default();
        c.obstacles.push(Obstacle { x: 40.0, y: 0.0, radius: 1.0 });
        assert_eq!(c.validate().unwrap_err().field, "obstacles[0].x");
        let mut c = SceneConfig::default();
        c.episode.dt = f64::NAN;
        assert_eq!(c.validate().unwrap_err().field, "episode.dt");
        let mut c = SceneConfig::default();
        c.expert.plan_step = 0.0;
        assert_eq!(c.validate().unwrap_err().field, "expert.plan_step");
        let mut c = SceneConfig::default();
        c.episode.near_fraction = 1.5;
        assert_eq!(c.validate().unwrap_err().field, "episode.near_fraction");
        let e = toml::from_str::<SceneConfig>("[episode]\nstart = \"sideways\"").unwrap_err().to_string();
        assert!(e.contains("sideways") && e.contains("near"), "{e}");
    }
}
