//! `mag_auv._native`: the simulator, the expert, demonstration files and policy files for Python.
//!
//! Thin wrappers over `mag-sim` and `mag-protocol`; the Gymnasium classes are Python
//! (`mag_auv/`). Arrays cross as float32 numpy arrays; bad input (a scene that does not load, an
//! action of the wrong shape or not finite, a damaged file) raises `ValueError` naming it, never
//! aborts the interpreter.

mod envs;
mod files;

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// A Rust error as the Python exception every binding raises for bad input.
fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The seed of episode `episode` of environment `env` in a run seeded `base`, as every
/// environment of mag draws it (`mag eval --seed S` runs episodes `episode_seed(S, 0, i)`).
#[pyfunction]
fn episode_seed(base: u64, env: u64, episode: u64) -> u64 {
    mag_sim::env::episode_seed(base, env, episode)
}

/// Seconds the Rust core takes for `steps` steps of `num_envs` environments of `scene` with
/// uniform random actions drawn in Rust: the reference the Python benchmark compares with.
#[pyfunction]
fn core_step_seconds(py: Python<'_>, scene: &str, num_envs: usize, steps: usize) -> PyResult<f64> {
    use rand::{Rng, SeedableRng};
    let scene = mag_sim::scene::Scene::load(scene).map_err(value_error)?;
    let model = mag_sim::auv_env::AuvModel::new(scene.auv().map_err(value_error)?);
    let envs =
        (0..num_envs).map(|_| mag_sim::auv_env::AuvEnv::new(model.clone(), mag_sim::auv_env::Mode::Training));
    let mut venv = mag_sim::env::VecEnv::new(envs.collect(), 1).map_err(value_error)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut actions = vec![0.0f32; 2 * num_envs];
    py.detach(|| {
        let t = std::time::Instant::now();
        for _ in 0..steps.div_ceil(num_envs.max(1)) {
            actions.iter_mut().for_each(|a| *a = rng.random_range(-1.0..1.0));
            venv.step(&actions)?;
        }
        Ok(t.elapsed().as_secs_f64())
    })
    .map_err(|e: mag_sim::env::EnvError| value_error(e))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<envs::AuvEnv>()?;
    m.add_class::<envs::PendulumEnv>()?;
    m.add_class::<envs::VecEnv>()?;
    m.add_class::<files::Expert>()?;
    m.add_class::<files::Policy>()?;
    m.add_function(wrap_pyfunction!(files::read_demo, m)?)?;
    m.add_function(wrap_pyfunction!(episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(core_step_seconds, m)?)?;
    m.add_function(wrap_pyfunction!(envs::observation_layout, m)?)?;
    m.add("ACTION_NAMES", mag_protocol::spaces::AUV_ACT_NAMES.to_vec())?;
    Ok(())
}
