//! The AUV tracking environment: vehicle, actuators, current, target, sensor and the reward of
//! eq. (11), stepped at the control rate.

use std::sync::Arc;

use mag_protocol::spaces::{
    AUV_ACT_DIM, AUV_OBS_DIM, OBS_ACTUATORS, OBS_AUV_POS, OBS_BODY_VEL, OBS_HEADING, OBS_RAYS,
    OBS_TARGET_BODY, OBS_TARGET_IN_CONE, OBS_TARGET_POS, OBS_TARGET_VEL_BODY, SENSOR_RAYS,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::actuator::{ActuatorState, Actuators};
use crate::config::{SceneConfig, Start};
use crate::current::Current;
use crate::env::{Env, EnvError, Step, check_action};
use crate::geometry::{Body, Contacts, Hull, Inertia, World, closest_on_segment};
use crate::sensor::Sensor;
use crate::target::{Loop, TargetState};
use crate::vehicle::{Hydrodynamics, VehicleState};

/// How episodes end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Training (eq. 11): capture and obstacle collision terminate, the step limit truncates.
    Training,
    /// The paper's tracking test: nothing terminates; the episode is truncated after `steps`.
    Tracking { steps: u32 },
}

/// What happened in a step, beyond the reward.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AuvInfo {
    /// Distance between the centres of vehicle and target after the step (m).
    pub distance: f64,
    /// The distance is within the capture distance epsilon.
    pub captured: bool,
    /// The hull came into contact with an obstacle in this step (a collision violation).
    pub collision: bool,
    /// The hull is touching a wall.
    pub wall: bool,
    /// The hull touched the target and pushed it.
    pub target_contact: bool,
}

/// Everything that is fixed for a scene, shared by all its environments.
#[derive(Debug)]
pub struct AuvModel {
    pub cfg: SceneConfig,
    hydro: Hydrodynamics,
    actuators: Actuators,
    world: World,
    hull: Hull,
    inertia: Inertia,
    path: Loop,
    sensor: Sensor,
}

impl AuvModel {
    /// Builds the model of a validated scene config.
    pub fn new(cfg: &SceneConfig) -> Arc<Self> {
        Arc::new(Self {
            hydro: Hydrodynamics::new(&cfg.vehicle),
            actuators: Actuators::new(&cfg.actuators),
            world: World { half: cfg.pool.size / 2.0, obstacles: cfg.obstacles.clone() },
            hull: Hull { half_length: cfg.vehicle.half_length, radius: cfg.vehicle.hull_radius },
            inertia: Inertia {
                surge: cfg.vehicle.mass - cfg.vehicle.x_udot,
                sway: cfg.vehicle.mass - cfg.vehicle.y_vdot,
                yaw: cfg.vehicle.izz - cfg.vehicle.n_rdot,
            },
            path: Loop::new(&cfg.target),
            sensor: Sensor::new(&cfg.sensor),
            cfg: cfg.clone(),
        })
    }

    /// Moves vehicle and actuators through one control step of `dt` seconds in `substeps` RK4
    /// sub-steps towards the command `cmd` (thrust N, rudder rad), in a current `cur` (pool
    /// frame, m/s), resolving contacts after every sub-step. Returns the contacts touched.
    pub fn advance(
        &self,
        vehicle: &mut VehicleState,
        act: &mut ActuatorState,
        cmd: (f64, f64),
        dt: f64,
        substeps: u32,
        cur: (f64, f64),
    ) -> Contacts {
        let h = dt / f64::from(substeps);
        let mut touched = Contacts::default();
        for _ in 0..substeps {
            self.actuators.advance(act, cmd, h);
            let mut v = self.hydro.rk4(vehicle, h, act.thrust, act.rudder, cur);
            let (gx, gy) = v.body_to_world(v.u, v.v);
            let mut body = Body { x: v.x, y: v.y, c: v.c, s: v.s, vx: gx + cur.0, vy: gy + cur.1, r: v.r };
            let contacts = self.world.resolve(&self.hull, &self.inertia, &mut body);
            if contacts.wall || contacts.obstacle {
                (v.x, v.y, v.r) = (body.x, body.y, body.r);
                (v.u, v.v) = v.world_to_body(body.vx - cur.0, body.vy - cur.1);
            }
            *vehicle = v;
            touched.wall |= contacts.wall;
            touched.obstacle |= contacts.obstacle;
        }
        touched
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn actuators(&self) -> &Actuators {
        &self.actuators
    }

    pub fn target_loop(&self) -> &Loop {
        &self.path
    }
}

/// One AUV in one pool with one target.
#[derive(Debug, Clone)]
pub struct AuvEnv {
    model: Arc<AuvModel>,
    mode: Mode,
    rng: ChaCha8Rng,
    vehicle: VehicleState,
    act: ActuatorState,
    target: TargetState,
    target_vel: (f64, f64),
    current: Current,
    steps: u32,
    in_contact: bool,
}

/// Attempts at drawing a start pose before giving up.
const START_ATTEMPTS: u32 = 10_000;

impl AuvEnv {
    pub fn new(model: Arc<AuvModel>, mode: Mode) -> Self {
        Self {
            model,
            mode,
            rng: ChaCha8Rng::seed_from_u64(0),
            vehicle: VehicleState::at_rest(0.0, 0.0, 0.0),
            act: ActuatorState::default(),
            target: TargetState::default(),
            target_vel: (0.0, 0.0),
            current: Current::default(),
            steps: 0,
            in_contact: false,
        }
    }

    pub fn model(&self) -> &Arc<AuvModel> {
        &self.model
    }

    pub fn vehicle(&self) -> &VehicleState {
        &self.vehicle
    }

    pub fn target(&self) -> &TargetState {
        &self.target
    }

    pub fn current(&self) -> &Current {
        &self.current
    }

    pub fn actuators(&self) -> &ActuatorState {
        &self.act
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// The current where the vehicle is (m/s, pool frame).
    fn current_here(&self) -> (f64, f64) {
        let m = &self.model;
        self.current.velocity_at(self.vehicle.x, self.vehicle.y, m.world.half, m.cfg.current.wall_layer)
    }

    /// Draws the target's start on its loop, moving along it.
    fn place_target(&mut self) {
        let m = &self.model;
        self.target = TargetState::reset(&m.path, &mut self.rng);
        let speed = self.target.loop_speed(&m.cfg.target);
        let (_, (tx, ty)) = m.path.at(self.target.s);
        self.target_vel = (speed * tx, speed * ty);
    }

    /// [`Start::Far`]: at rest relative to the ground, the water moving past the vehicle.
    fn start_far(&mut self) -> Result<(), EnvError> {
        let m = Arc::clone(&self.model);
        let ep = &m.cfg.episode;
        let half = m.world.half;
        for _ in 0..START_ATTEMPTS {
            let x = self.rng.random_range(-half..half);
            let y = self.rng.random_range(-half..half);
            let psi = self.rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let v = VehicleState::at_rest(x, y, psi);
            let far = (x - self.target.x).hypot(y - self.target.y) >= ep.min_start_distance;
            let room = ep.start_heading_room;
            let (ax, ay) = (x + room * v.c, y + room * v.s);
            if far
                && m.world.is_clear(&m.hull, x, y, v.c, v.s, ep.start_clearance)
                && m.world.is_clear(&m.hull, ax, ay, v.c, v.s, 0.0)
            {
                self.vehicle = v;
                let (cx, cy) = self.current_here();
                (self.vehicle.u, self.vehicle.v) = self.vehicle.world_to_body(-cx, -cy);
                return Ok(());
            }
        }
        Err(EnvError::NoStartPose(START_ATTEMPTS))
    }

    /// [`Start::Near`]: `near_distance` behind the target on its loop, heading along the loop
    /// with the target's ground velocity and the thrust that holds its speed through the water.
    /// A pose without `start_clearance` (an obstacle by the loop) draws the target again.
    fn start_near(&mut self) -> Result<(), EnvError> {
        let m = Arc::clone(&self.model);
        let ep = &m.cfg.episode;
        for _ in 0..START_ATTEMPTS {
            let ((x, y), (tx, ty)) = m.path.at(self.target.s - ep.near_distance);
            let v = VehicleState::at_rest(x, y, ty.atan2(tx));
            if m.world.is_clear(&m.hull, x, y, v.c, v.s, ep.start_clearance) {
                self.vehicle = v;
                let (cx, cy) = self.current_here();
                let (u, w) = v.world_to_body(self.target_vel.0 - cx, self.target_vel.1 - cy);
                (self.vehicle.u, self.vehicle.v) = (u, w);
                // Steady surge: thrust balances the drag X_u|u| u |u|.
                let thrust = -m.cfg.vehicle.x_uu * u * u.abs();
                self.act.thrust = thrust.clamp(0.0, m.actuators.max_thrust());
                return Ok(());
            }
            self.place_target();
        }
        Err(EnvError::NoStartPose(START_ATTEMPTS))
    }

    fn distance(&self) -> f64 {
        (self.vehicle.x - self.target.x).hypot(self.vehicle.y - self.target.y)
    }

    fn observe(&self, obs: &mut [f32]) {
        let m = &self.model;
        let v = &self.vehicle;
        let (cx, cy) = self.current_here();
        let (bcx, bcy) = v.world_to_body(cx, cy);
        let (tbx, tby) = v.world_to_body(self.target.x - v.x, self.target.y - v.y);
        let (tvx, tvy) = v.world_to_body(self.target_vel.0, self.target_vel.1);
        obs[OBS_AUV_POS] = v.x as f32;
        obs[OBS_AUV_POS + 1] = v.y as f32;
        obs[OBS_TARGET_POS] = self.target.x as f32;
        obs[OBS_TARGET_POS + 1] = self.target.y as f32;
        obs[OBS_HEADING] = v.c as f32;
        obs[OBS_HEADING + 1] = v.s as f32;
        obs[OBS_BODY_VEL] = (v.u + bcx) as f32;
        obs[OBS_BODY_VEL + 1] = (v.v + bcy) as f32;
        obs[OBS_BODY_VEL + 2] = v.r as f32;
        obs[OBS_TARGET_BODY] = tbx as f32;
        obs[OBS_TARGET_BODY + 1] = tby as f32;
        obs[OBS_TARGET_VEL_BODY] = tvx as f32;
        obs[OBS_TARGET_VEL_BODY + 1] = tvy as f32;
        m.sensor.read(&m.world, v.x, v.y, v.c, v.s, &mut obs[OBS_RAYS..OBS_RAYS + SENSOR_RAYS]);
        obs[OBS_TARGET_IN_CONE] = f32::from(u8::from(m.sensor.sees(tbx, tby)));
        obs[OBS_ACTUATORS] = (self.act.thrust / m.actuators.max_thrust()) as f32;
        obs[OBS_ACTUATORS + 1] = (-self.act.rudder / m.actuators.max_rudder()) as f32;
    }
}

impl Env for AuvEnv {
    type Info = AuvInfo;

    fn obs_dim(&self) -> usize {
        AUV_OBS_DIM
    }

    fn act_dim(&self) -> usize {
        AUV_ACT_DIM
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        let m = Arc::clone(&self.model);
        let cfg = &m.cfg;
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.current = Current::reset(&cfg.current, &mut self.rng);
        self.place_target();
        let ep = &cfg.episode;
        // A far start draws nothing more, so that its episodes stay those of every earlier version.
        let near = match ep.start {
            Start::Far => false,
            Start::Near => true,
            Start::Mixed => self.rng.random::<f64>() < ep.near_fraction,
        };
        self.act = ActuatorState::default();
        if near {
            self.start_near()?;
        } else {
            self.start_far()?;
        }
        self.steps = 0;
        self.in_contact = false;
        self.observe(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step<AuvInfo>, EnvError> {
        check_action(action, AUV_ACT_DIM)?;
        let m = &*self.model;
        let cfg = &m.cfg;
        let cmd = m.actuators.command(action[0], action[1]);
        let dt = cfg.episode.dt;
        let cur = self.current_here();
        let mut info = AuvInfo::default();
        let contacts = m.advance(&mut self.vehicle, &mut self.act, cmd, dt, cfg.episode.substeps, cur);
        info.wall = contacts.wall;
        let touching = contacts.obstacle;
        info.collision = touching && !self.in_contact;
        self.in_contact = touching;

        let (px, py) = (self.target.x, self.target.y);
        self.target.advance(&cfg.target, &m.path, dt, &mut self.rng);
        let v = self.vehicle;
        let (nose, tail) = m.hull.ends(v.x, v.y, v.c, v.s);
        let q = closest_on_segment((self.target.x, self.target.y), nose, tail);
        let (dx, dy) = (self.target.x - q.0, self.target.y - q.1);
        let gap = dx.hypot(dy);
        let min = cfg.target.radius + m.hull.radius;
        if gap < min && gap > 1e-12 {
            let n = (dx / gap, dy / gap);
            let (gx, gy) = v.body_to_world(v.u, v.v);
            let closing = (gx + cur.0) * n.0 + (gy + cur.1) * n.1;
            self.target.push(n, min - gap, closing);
            info.target_contact = true;
        }
        self.target_vel = ((self.target.x - px) / dt, (self.target.y - py) / dt);
        self.current.advance(&cfg.current, dt, &mut self.rng);
        self.steps += 1;

        info.distance = self.distance();
        info.captured = info.distance <= cfg.reward.capture_distance;
        let r = &cfg.reward;
        let reward = if info.collision {
            r.collision
        } else if info.captured {
            r.capture
        } else {
            r.step
        };
        let (terminated, truncated) = match self.mode {
            Mode::Training => {
                let t = info.collision || info.captured;
                (t, !t && self.steps >= cfg.episode.max_steps)
            }
            Mode::Tracking { steps } => (false, self.steps >= steps),
        };
        self.observe(obs);
        Ok(Step { reward: reward as f32, terminated, truncated, info })
    }
}
