//! Micro-benchmarks of the simulator: environment steps of scene 1 on one thread (dynamics,
//! target, current, sensor, reward and observation, with environments reset as their episodes
//! end), alone and with the expert acting. Divan reports the median of its samples:
//! `cargo bench -p mag-sim --bench sim`.

use divan::counter::ItemsCount;
use mag_sim::auv_env::{AuvEnv, AuvModel, Mode};
use mag_sim::env::VecEnv;
use mag_sim::expert::Expert;
use mag_sim::policy::Policy;
use mag_sim::scene::Scene;

/// Environments stepped together.
const ENVS: usize = 16;

fn main() {
    divan::main();
}

fn envs() -> (VecEnv<AuvEnv>, mag_sim::config::SceneConfig) {
    let scene = Scene::load("scene1").expect("scene 1 is built in");
    let cfg = scene.auv().expect("an AUV scene").clone();
    let model = AuvModel::new(&cfg);
    let venv = VecEnv::new((0..ENVS).map(|_| AuvEnv::new(model.clone(), Mode::Training)).collect(), 1)
        .expect("environments reset");
    (venv, cfg)
}

/// One step of every environment with a fixed, varied action sequence (no policy).
#[divan::bench]
fn simulator_step_of_16_environments(b: divan::Bencher) {
    let (mut venv, _) = envs();
    let table: Vec<f32> = (0..4096 * 2).map(|i| (i as f32 * 0.618_034).fract() * 2.0 - 1.0).collect();
    let mut round = 0usize;
    b.counter(ItemsCount::new(ENVS)).bench_local(|| {
        let off = (round * 2 * ENVS) % (table.len() - 2 * ENVS);
        round += 1;
        venv.step(&table[off..off + 2 * ENVS]).expect("steps")
    });
}

/// The same with the expert choosing every action (it plans, so it is far slower).
#[divan::bench]
fn simulator_step_of_16_environments_with_the_expert(b: divan::Bencher) {
    let (mut venv, cfg) = envs();
    let mut experts: Vec<Expert> = (0..ENVS).map(|_| Expert::new(&cfg)).collect();
    let mut actions = vec![0.0f32; 2 * ENVS];
    let od = venv.obs_dim();
    b.counter(ItemsCount::new(ENVS)).bench_local(|| {
        for (i, e) in experts.iter_mut().enumerate() {
            e.act(&venv.obs()[i * od..(i + 1) * od], &mut actions[2 * i..2 * i + 2]);
        }
        venv.step(&actions).expect("steps")
    });
}
