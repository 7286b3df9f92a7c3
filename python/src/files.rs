//! The expert controller, demonstration files (`.magdemo`) and policy files (`.magpol`).

use std::path::PathBuf;

use mag_protocol::demo::Demonstrations;
use mag_protocol::exploration::Exploration;
use mag_protocol::snapshot::{PolicySnapshot, Scratch};
use mag_sim::policy::Policy as _;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::envs::matrix;
use crate::value_error;

/// The expert that demonstrates a scene: it acts on the observation alone (and the scene's
/// static map), keeping an estimate of the current from episode start.
#[pyclass(module = "mag_auv._native")]
pub struct Expert {
    expert: mag_sim::expert::Expert,
}

#[pymethods]
impl Expert {
    #[new]
    #[pyo3(signature = (scene = "scene1"))]
    fn new(scene: &str) -> PyResult<Self> {
        let s = mag_sim::scene::Scene::load(scene).map_err(value_error)?;
        Ok(Self { expert: mag_sim::expert::Expert::new(s.auv().map_err(value_error)?) })
    }

    /// Forgets the episode so far: call at every episode start.
    fn reset(&mut self) {
        self.expert.reset();
    }

    /// The expert's action (throttle, steering) for an observation of its scene.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let obs = obs.as_slice()?;
        if obs.len() != mag_protocol::spaces::AUV_OBS_DIM {
            return Err(value_error(format!(
                "an observation of {} floats: the expert takes {}",
                obs.len(),
                mag_protocol::spaces::AUV_OBS_DIM
            )));
        }
        let mut action = vec![0.0f32; 2];
        self.expert.act(obs, &mut action);
        Ok(action.into_pyarray(py))
    }
}

/// A demonstration file's steps as arrays: `observations` `[N, obs_dim]`, `actions`
/// `[N, act_dim]`, `rewards`, `terminated`, `truncated` `[N]`, and its header (`scene`,
/// `scene_hash`, `episodes`).
#[pyfunction]
pub fn read_demo<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let d = Demonstrations::read(&path).map_err(value_error)?;
    let (n, h) = (d.len(), &d.header);
    let out = PyDict::new(py);
    out.set_item("scene", h.scene.clone())?;
    out.set_item("scene_hash", h.scene_hash)?;
    out.set_item("episodes", d.episodes())?;
    out.set_item("observations", matrix(py, d.observations.clone(), n, h.obs_dim)?)?;
    out.set_item("actions", matrix(py, d.actions.clone(), n, h.act_dim)?)?;
    out.set_item("rewards", d.rewards.clone().into_pyarray(py))?;
    out.set_item("terminated", d.terminated.clone().into_pyarray(py))?;
    out.set_item("truncated", d.truncated.clone().into_pyarray(py))?;
    Ok(out)
}

/// A trained policy file, run with the protocol's forward pass (the one actors and `mag eval`
/// run). A recurrent policy's memory is passed in and returned, one row per environment.
#[pyclass(module = "mag_auv._native")]
pub struct Policy {
    snapshot: PolicySnapshot,
    scratch: Scratch,
    exploration: Exploration,
    rng: ChaCha8Rng,
}

impl Policy {
    /// `memory` as floats for `rows` environments (zeros when not given), checked.
    fn memory_in(&self, memory: Option<&[f32]>, rows: usize) -> PyResult<Vec<f32>> {
        let size = rows * self.snapshot.memory_size();
        match memory {
            None => Ok(vec![0.0; size]),
            Some(m) if m.len() == size => Ok(m.to_vec()),
            Some(m) => Err(value_error(format!(
                "a memory of {} floats: {rows} observation(s) of this policy take {size}",
                m.len()
            ))),
        }
    }

    /// The rows of a `[n, obs_dim]` observation array, checked.
    fn rows(&self, obs: &PyReadonlyArray2<'_, f32>) -> PyResult<usize> {
        let shape = obs.shape();
        if shape[1] != self.snapshot.obs_dim as usize {
            return Err(value_error(format!(
                "observations of shape {shape:?}: this policy takes [n, {}]",
                self.snapshot.obs_dim
            )));
        }
        Ok(shape[0])
    }
}

#[pymethods]
impl Policy {
    /// Loads and checks a policy file; `seed` seeds the sampling of [`Policy::sample`].
    #[new]
    #[pyo3(signature = (path, seed = 0))]
    fn new(path: PathBuf, seed: u64) -> PyResult<Self> {
        let snapshot = PolicySnapshot::load(&path).map_err(value_error)?;
        snapshot.validate().map_err(|e| value_error(format!("{}: {e}", path.display())))?;
        Ok(Self {
            snapshot,
            scratch: Scratch::default(),
            exploration: Exploration::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// The deterministic action for one observation, and the memory after it.
    #[allow(clippy::type_complexity)]
    #[pyo3(signature = (obs, memory = None))]
    fn mean_action<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray1<'py, f32>,
        memory: Option<PyReadonlyArray1<'py, f32>>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>)> {
        let obs = obs.as_slice()?;
        if obs.len() != self.snapshot.obs_dim as usize {
            return Err(value_error(format!(
                "an observation of {} floats: this policy takes {}",
                obs.len(),
                self.snapshot.obs_dim
            )));
        }
        let mut memory = self.memory_in(memory.as_ref().map(|m| m.as_slice()).transpose()?, 1)?;
        let mut action = vec![0.0; self.snapshot.act_dim as usize];
        self.snapshot.mean_action(obs, &mut memory, &mut action, &mut self.scratch);
        Ok((action.into_pyarray(py), memory.into_pyarray(py)))
    }

    /// Deterministic actions for `[n, obs_dim]` observations, and the memories after them.
    #[allow(clippy::type_complexity)]
    #[pyo3(signature = (obs, memory = None))]
    fn mean_actions<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        memory: Option<PyReadonlyArray2<'py, f32>>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<f32>>)> {
        let n = self.rows(&obs)?;
        let mut memory = self.memory_in(memory.as_ref().map(|m| m.as_slice()).transpose()?, n)?;
        let ad = self.snapshot.act_dim as usize;
        let mut actions = vec![0.0; n * ad];
        self.snapshot.mean_actions(obs.as_slice()?, &mut memory, &mut actions, &mut self.scratch);
        let ms = self.snapshot.memory_size();
        Ok((matrix(py, actions, n, ad)?, matrix(py, memory, n, ms)?))
    }

    /// Actions sampled as actors sample them (row `i` with environment `i`'s exploration
    /// noise), their log-probabilities, and the memories after them.
    #[allow(clippy::type_complexity)]
    #[pyo3(signature = (obs, memory = None))]
    fn sample<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        memory: Option<PyReadonlyArray2<'py, f32>>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>, Bound<'py, PyArray2<f32>>)> {
        let n = self.rows(&obs)?;
        let mut memory = self.memory_in(memory.as_ref().map(|m| m.as_slice()).transpose()?, n)?;
        let (ad, ow) = (self.snapshot.act_dim as usize, self.snapshot.out_width());
        let mut raw = vec![0.0; n * ow];
        self.snapshot.head_outputs(obs.as_slice()?, &mut memory, &mut raw, &mut self.scratch);
        let mut actions = vec![0.0; n * ad];
        let log_probs: Vec<f32> = (0..n)
            .map(|i| {
                let (row, action) = (&raw[i * ow..(i + 1) * ow], &mut actions[i * ad..(i + 1) * ad]);
                self.exploration.sample(&self.snapshot, i, row, action, &mut self.rng)
            })
            .collect();
        let ms = self.snapshot.memory_size();
        Ok((matrix(py, actions, n, ad)?, log_probs.into_pyarray(py), matrix(py, memory, n, ms)?))
    }

    /// Environment `env`'s episode ended: its next sample draws new exploration noise.
    fn episode_ended(&mut self, env: usize) {
        self.exploration.episode_ended(env);
    }

    #[getter]
    fn obs_dim(&self) -> u32 {
        self.snapshot.obs_dim
    }

    #[getter]
    fn act_dim(&self) -> u32 {
        self.snapshot.act_dim
    }

    /// Floats of memory per environment (0: feed-forward).
    #[getter]
    fn memory_size(&self) -> usize {
        self.snapshot.memory_size()
    }

    /// The learner's policy version the file holds.
    #[getter]
    fn version(&self) -> u64 {
        self.snapshot.version
    }
}
