//! The environments: one AUV scene, Pendulum-v1, and K of either stepped together in Rust.

use std::sync::Arc;

use mag_protocol::spaces::AUV_OBS_LAYOUT;
use mag_sim::auv_env::{AuvEnv as Sim, AuvModel, Mode};
use mag_sim::config::{SceneConfig, Start};
use mag_sim::env::{Env, VecEnv as SimVec};
use mag_sim::pendulum::{Pendulum, PendulumConfig};
use mag_sim::scene::Scene;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::value_error;

/// Name, lower and upper bound of every observation component of the AUV scenes.
#[pyfunction]
pub fn observation_layout() -> Vec<(&'static str, f32, f32)> {
    AUV_OBS_LAYOUT.to_vec()
}

/// A scene's AUV config, its start distribution replaced by `start` when given (`far`, `near`,
/// `mixed`, or `test`: the scene's `test_start`), and the hash of the scene as loaded (what
/// demonstration files record).
fn auv_scene(scene: &str, start: Option<&str>) -> PyResult<(SceneConfig, u64)> {
    let s = Scene::load(scene).map_err(value_error)?;
    let mut cfg = s.auv().map_err(value_error)?.clone();
    match start {
        None => {}
        // The tracking test's starts (`mag eval`'s episodes).
        Some("test") => cfg.episode.start = cfg.episode.test_start,
        Some(start) => {
            cfg.episode.start = start.parse::<Start>().map_err(|e| value_error(format!("start: {e}")))?;
        }
    }
    Ok((cfg, s.config_hash()))
}

fn pendulum_scene(scene: &str) -> PyResult<PendulumConfig> {
    match Scene::load(scene).map_err(value_error)? {
        Scene::Pendulum(p) => Ok(p),
        Scene::Auv(_) => Err(value_error(format!("scene '{scene}' is an AUV scene, not a pendulum"))),
    }
}

/// Training episodes (capture and collision terminate, the step limit truncates), or the
/// tracking test's (nothing terminates, truncated after `tracking_steps`).
fn mode(tracking_steps: Option<u32>) -> PyResult<Mode> {
    match tracking_steps {
        None => Ok(Mode::Training),
        Some(0) => Err(value_error("tracking_steps must be at least 1")),
        Some(steps) => Ok(Mode::Tracking { steps }),
    }
}

/// One AUV tracking environment.
#[pyclass(module = "mag_auv._native")]
pub struct AuvEnv {
    env: Sim,
    obs: Vec<f32>,
    hash: u64,
    max_steps: u32,
}

#[pymethods]
impl AuvEnv {
    #[new]
    #[pyo3(signature = (scene = "scene1", start = None, tracking_steps = None))]
    fn new(scene: &str, start: Option<&str>, tracking_steps: Option<u32>) -> PyResult<Self> {
        let (cfg, hash) = auv_scene(scene, start)?;
        let max_steps = tracking_steps.unwrap_or(cfg.episode.max_steps);
        let env = Sim::new(AuvModel::new(&cfg), mode(tracking_steps)?);
        Ok(Self { obs: vec![0.0; env.obs_dim()], env, hash, max_steps })
    }

    /// Starts the episode of `seed` (the same seed gives the same episode, bit for bit).
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.env.reset(seed, &mut self.obs).map_err(value_error)?;
        Ok(self.obs.clone().into_pyarray(py))
    }

    /// Applies `action` (throttle, steering in [-1, 1]): the next observation, the reward,
    /// whether the episode terminated and whether it was truncated, and what happened.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f32, bool, bool, Bound<'py, PyDict>)> {
        let s = self.env.step(action.as_slice()?, &mut self.obs).map_err(value_error)?;
        let info = PyDict::new(py);
        info.set_item("distance", s.info.distance)?;
        info.set_item("captured", s.info.captured)?;
        info.set_item("collision", s.info.collision)?;
        info.set_item("wall", s.info.wall)?;
        info.set_item("target_contact", s.info.target_contact)?;
        Ok((self.obs.clone().into_pyarray(py), s.reward, s.terminated, s.truncated, info))
    }

    /// What a top view draws: the pool, the obstacles, the vehicle and its sensor, the target.
    fn render_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let cfg = &self.env.model().cfg;
        let (v, t) = (self.env.vehicle(), self.env.target());
        let d = PyDict::new(py);
        d.set_item("pool_size", cfg.pool.size)?;
        let obstacles: Vec<(f64, f64, f64)> = cfg.obstacles.iter().map(|o| (o.x, o.y, o.radius)).collect();
        d.set_item("obstacles", obstacles)?;
        d.set_item("vehicle", (v.x, v.y, v.s.atan2(v.c)))?;
        d.set_item("half_length", cfg.vehicle.half_length)?;
        d.set_item("hull_radius", cfg.vehicle.hull_radius)?;
        d.set_item("target", (t.x, t.y))?;
        d.set_item("capture_distance", cfg.reward.capture_distance)?;
        d.set_item("sensor", (cfg.sensor.half_angle_deg, cfg.sensor.range))?;
        let rays = mag_protocol::spaces::OBS_RAYS;
        d.set_item("rays", self.obs[rays..rays + mag_protocol::spaces::SENSOR_RAYS].to_vec())?;
        Ok(d)
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.env.act_dim()
    }

    /// Steps after which an episode is truncated.
    #[getter]
    fn max_steps(&self) -> u32 {
        self.max_steps
    }

    /// Hash of the scene's config as loaded, as demonstration files record it.
    #[getter]
    fn config_hash(&self) -> u64 {
        self.hash
    }

    #[getter]
    fn scene_name(&self) -> String {
        self.env.model().cfg.name.clone()
    }
}

/// Gymnasium's Pendulum-v1 as mag simulates it (actions in [-1, 1] of the maximum torque).
#[pyclass(module = "mag_auv._native")]
pub struct PendulumEnv {
    env: Pendulum,
    cfg: PendulumConfig,
    obs: Vec<f32>,
}

#[pymethods]
impl PendulumEnv {
    #[new]
    #[pyo3(signature = (scene = "pendulum"))]
    fn new(scene: &str) -> PyResult<Self> {
        let cfg = pendulum_scene(scene)?;
        Ok(Self { env: Pendulum::new(cfg.clone()), cfg, obs: vec![0.0; 3] })
    }

    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.env.reset(seed, &mut self.obs).map_err(value_error)?;
        Ok(self.obs.clone().into_pyarray(py))
    }

    /// Starts at angle `theta` (rad, 0 upright) turning at `theta_dot` (rad/s).
    fn set_state<'py>(&mut self, py: Python<'py>, theta: f64, theta_dot: f64) -> Bound<'py, PyArray1<f32>> {
        self.env.set_state(theta, theta_dot, &mut self.obs);
        self.obs.clone().into_pyarray(py)
    }

    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f32, bool, bool)> {
        let s = self.env.step(action.as_slice()?, &mut self.obs).map_err(value_error)?;
        Ok((self.obs.clone().into_pyarray(py), s.reward, s.terminated, s.truncated))
    }

    #[getter]
    fn max_torque(&self) -> f64 {
        self.cfg.max_torque
    }

    #[getter]
    fn max_speed(&self) -> f64 {
        self.cfg.max_speed
    }

    #[getter]
    fn max_steps(&self) -> u32 {
        self.cfg.max_steps
    }
}

/// K environments of one scene, stepped together.
enum Envs {
    Auv(SimVec<Sim>),
    Pendulum(SimVec<Pendulum>),
}

/// What a vector's environments are made of.
#[derive(Clone)]
enum Kind {
    Auv(Arc<AuvModel>, Mode),
    Pendulum(PendulumConfig),
}

/// One step of K environments: next observations (the next episode's first where one ended),
/// rewards, flags, and the final observation of every environment whose episode ended.
struct Stepped {
    obs: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    final_obs: Vec<f32>,
    distance: Vec<f64>,
}

impl Envs {
    fn step(&mut self, actions: &[f32]) -> Result<Stepped, mag_sim::env::EnvError> {
        fn collect<E: Env>(v: &SimVec<E>, distance: impl Fn(&E::Info) -> f64) -> Stepped {
            let od = v.obs_dim();
            let mut final_obs = v.obs().to_vec();
            for i in (0..v.len()).filter(|i| v.steps()[*i].done()) {
                final_obs[i * od..(i + 1) * od].copy_from_slice(v.final_obs(i));
            }
            Stepped {
                obs: v.obs().to_vec(),
                rewards: v.steps().iter().map(|s| s.reward).collect(),
                terminated: v.steps().iter().map(|s| s.terminated).collect(),
                truncated: v.steps().iter().map(|s| s.truncated).collect(),
                final_obs,
                distance: v.steps().iter().map(|s| distance(&s.info)).collect(),
            }
        }
        match self {
            Envs::Auv(v) => {
                v.step(actions)?;
                Ok(collect(v, |i| i.distance))
            }
            Envs::Pendulum(v) => {
                v.step(actions)?;
                Ok(collect(v, |_| f64::NAN))
            }
        }
    }

    fn obs(&self) -> &[f32] {
        match self {
            Envs::Auv(v) => v.obs(),
            Envs::Pendulum(v) => v.obs(),
        }
    }
}

/// K environments of one scene stepped together in Rust, the interpreter's lock released while
/// they step. Environment `k`'s episodes are those of a single environment with `env_index` k.
#[pyclass(module = "mag_auv._native")]
pub struct VecEnv {
    kind: Kind,
    num_envs: usize,
    obs_dim: usize,
    act_dim: usize,
    envs: Option<Envs>,
}

#[pymethods]
impl VecEnv {
    #[new]
    #[pyo3(signature = (scene = "scene1", num_envs = 1, start = None, tracking_steps = None))]
    fn new(scene: &str, num_envs: usize, start: Option<&str>, tracking_steps: Option<u32>) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(value_error("num_envs must be at least 1"));
        }
        let (kind, obs_dim, act_dim) = match Scene::load(scene).map_err(value_error)? {
            Scene::Pendulum(p) => (Kind::Pendulum(p), 3, 1),
            Scene::Auv(_) => {
                let (cfg, _) = auv_scene(scene, start)?;
                let model = AuvModel::new(&cfg);
                (Kind::Auv(model, mode(tracking_steps)?), mag_protocol::spaces::AUV_OBS_DIM, 2)
            }
        };
        Ok(Self { kind, num_envs, obs_dim, act_dim, envs: None })
    }

    /// Starts every environment afresh: environment `k` at episode `episode_seed(seed, k, 0)`.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let k = self.num_envs;
        let envs = match &self.kind {
            Kind::Auv(model, mode) => Envs::Auv(
                SimVec::new((0..k).map(|_| Sim::new(model.clone(), *mode)).collect(), seed)
                    .map_err(value_error)?,
            ),
            Kind::Pendulum(p) => Envs::Pendulum(
                SimVec::new((0..k).map(|_| Pendulum::new(p.clone())).collect(), seed).map_err(value_error)?,
            ),
        };
        let obs = envs.obs().to_vec();
        self.envs = Some(envs);
        matrix(py, obs, k, self.obs_dim)
    }

    /// Steps every environment with its row of `actions` (`[num_envs, act_dim]`); an
    /// environment whose episode ended starts its next one in the same step. Returns the
    /// observations, rewards, terminated and truncated flags, the final observations (equal to
    /// the observations where no episode ended) and each step's distance to the target (NaN
    /// for the pendulum).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f32>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f64>>,
    )> {
        let shape = actions.shape().to_vec();
        if shape != [self.num_envs, self.act_dim] {
            return Err(value_error(format!(
                "actions of shape {shape:?}: this vector takes [{}, {}]",
                self.num_envs, self.act_dim
            )));
        }
        let actions = actions.as_slice()?.to_vec();
        let Some(envs) = self.envs.as_mut() else { return Err(value_error("step before reset")) };
        let s = py.detach(|| envs.step(&actions)).map_err(value_error)?;
        let (k, od) = (self.num_envs, self.obs_dim);
        Ok((
            matrix(py, s.obs, k, od)?,
            s.rewards.into_pyarray(py),
            s.terminated.into_pyarray(py),
            s.truncated.into_pyarray(py),
            matrix(py, s.final_obs, k, od)?,
            s.distance.into_pyarray(py),
        ))
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.act_dim
    }
}

/// `values` as a `[rows, cols]` array.
pub fn matrix<'py>(
    py: Python<'py>,
    values: Vec<f32>,
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    values.into_pyarray(py).reshape([rows, cols])
}
