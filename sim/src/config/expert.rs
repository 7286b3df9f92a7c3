//! The `[expert]` section of a scene: the gains of the expert controller ([`crate::expert`]).

use serde::{Deserialize, Serialize};

/// Gains of the expert, the `[expert]` section of a scene; the defaults were tuned on scenes
/// 1-3 with `mag eval`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// Lateral distance of the station point outside the target (m). Default 0.55.
    pub side_offset: f64,
    /// Smallest line-of-sight lookahead on the station track (m); it grows with the cross-track
    /// error up to the turning diameter. Default 2.5.
    pub lookahead: f64,
    /// Gain from along-track gap to closing speed (1/s). Default 0.5.
    pub along_gain: f64,
    /// Largest closing speed relative to the target (m/s). Default 1.8.
    pub max_closing: f64,
    /// Fraction of the coasting distance a closing speed may use (1 = no margin). Default 0.7.
    pub brake_margin: f64,
    /// How far ahead of the target along the loop (m) the vehicle slows for it rather than
    /// going round to catch up. Default 6.
    pub ahead_tolerance: f64,
    /// Pure-pursuit lookahead of the heading loop (m): a heading error a is steered out with
    /// curvature 2 sin(a) / lookahead. Default 4.
    pub steering_lookahead: f64,
    /// Yaw-rate feedback gain (rad of rudder per rad/s of error). Default 0.3.
    pub yaw_rate_gain: f64,
    /// Surge speed feedback gain (N per m/s). Default 8.
    pub speed_gain: f64,
    /// Lowest surge speed commanded, to keep steering authority (m/s). Default 0.3.
    pub min_speed: f64,
    /// Highest surge speed commanded (m/s). Default 2.2.
    pub max_speed: f64,
    /// Surge speed for turns of more than 60 deg (m/s). Default 0.8.
    pub turn_speed: f64,
    /// Clearance the guidance law keeps from obstacles (m). Default 1.2.
    pub obstacle_clearance: f64,
    /// Distance ahead at which the guidance law checks its course against the walls (m).
    /// Default 6.
    pub wall_lookahead: f64,
    /// Distance from the walls that the checked point keeps (m). Default 1.
    pub wall_margin: f64,
    /// Whether to choose among candidate manoeuvres by simulating them; off leaves the
    /// guidance law alone. Default true.
    pub plan: bool,
    /// Length of a simulated plan (s). Default 15.
    pub plan_horizon: f64,
    /// How long a candidate action is held before the guidance law takes over (s). Default 1.5.
    pub plan_hold: f64,
    /// Plans are simulated within this distance of the station (m), and within half of it of a
    /// wall or an obstacle. Default 8.
    pub plan_distance: f64,
    /// Time step of the simulated plans (s). Default 0.3.
    pub plan_step: f64,
    /// RK4 sub-steps per plan step. One 0.3 s step is beyond the stability limit of the
    /// vehicle model's integration: the simulated vehicle blew up to NaN or infinity in most
    /// plans, which were then never chosen. Default 3 (0.1 s).
    pub plan_substeps: u32,
    /// Time between two choices of manoeuvre (s). Default 0.1 (every control step).
    pub replan_every: f64,
    /// Cost of a simulated step in contact with a wall (m, as distance). Default 3.
    pub wall_cost: f64,
    /// Gain of the current estimator: the fraction of each step's unexplained drift added to
    /// the estimate (0 takes the water as still). Default 0.05.
    pub current_gain: f64,
    /// Whether the estimated current's component along the track is taken off the surge speed
    /// asked of the water (a following current otherwise carries the vehicle past the station,
    /// which it cannot brake from; a head current holds it back). Default true.
    pub current_feed_forward: bool,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            side_offset: 0.55,
            lookahead: 2.5,
            along_gain: 0.5,
            max_closing: 1.8,
            brake_margin: 0.7,
            ahead_tolerance: 6.0,
            steering_lookahead: 4.0,
            yaw_rate_gain: 0.3,
            speed_gain: 8.0,
            min_speed: 0.3,
            max_speed: 2.2,
            turn_speed: 0.8,
            obstacle_clearance: 1.2,
            wall_lookahead: 6.0,
            wall_margin: 1.0,
            plan: true,
            plan_horizon: 15.0,
            plan_hold: 1.5,
            plan_distance: 8.0,
            plan_step: 0.3,
            plan_substeps: 3,
            replan_every: 0.1,
            wall_cost: 3.0,
            current_gain: 0.05,
            current_feed_forward: true,
        }
    }
}
