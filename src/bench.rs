//! `mag bench`: throughput measurements, reported as medians over repeats.

use std::time::Instant;

use clap::{Args, Subcommand};
use mag_actor::auv_env::{AuvEnv, AuvModel, Mode};
use mag_actor::env::VecEnv;
use mag_actor::expert::Expert;
use mag_actor::policy::Policy;
use mag_actor::scene::Scene;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Subcommand, Debug)]
enum BenchWhat {
    /// The policy forward pass, the codec, and Zenoh on loopback (throughput and latency).
    Protocol {
        /// Repeats; the median is reported.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// PPO and SAC updates and GAIL scoring and training on burn (one thread), and the
    /// process's peak memory.
    Learner {
        /// Repeats; the median is reported.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// The distributed runtime: sampling throughput with 1, 2, 4 and 8 actor processes with
    /// and without training, and the wall time of 100 000-step PPO, GAIL and MAG runs.
    Runtime {
        /// Env steps per run.
        #[arg(long, default_value_t = 100_000)]
        steps: u64,
        /// Scratch folder for the runs.
        #[arg(long, default_value = "runs/bench-runtime")]
        out: std::path::PathBuf,
    },
    /// Environment steps per second on one thread: dynamics, target, current, sensor, reward
    /// and observation, with environments reset as their episodes end.
    Sim {
        /// Built-in scene name or path to a scene TOML file.
        #[arg(long, default_value = "scene1")]
        scene: String,
        /// Environments stepped together.
        #[arg(long, default_value_t = 16)]
        envs: usize,
        /// Environment steps per repeat.
        #[arg(long, default_value_t = 2_000_000)]
        steps: u64,
        /// Environment steps per repeat with the expert acting (it plans, so it is far slower
        /// than the simulator).
        #[arg(long, default_value_t = 20_000)]
        expert_steps: u64,
        /// Repeats; the median is reported.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    match a.what {
        BenchWhat::Protocol { repeats } => crate::bench_protocol::run(repeats),
        BenchWhat::Learner { repeats } => crate::bench_learner::run(repeats),
        BenchWhat::Runtime { steps, out } => crate::bench_runtime::run(steps, &out),
        BenchWhat::Sim { scene, envs, steps, expert_steps, repeats } => {
            sim(&scene, envs, steps, expert_steps, repeats)
        }
    }
}

/// The median of repeated measurements.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn sim(scene: &str, k: usize, steps: u64, expert_steps: u64, repeats: usize) -> anyhow::Result<()> {
    anyhow::ensure!(
        k > 0 && steps > 0 && expert_steps > 0 && repeats > 0,
        "--envs, --steps, --expert-steps and --repeats must be at least 1"
    );
    let scene = Scene::load(scene)?;
    let cfg = scene.auv()?;
    let model = AuvModel::new(cfg);
    let make = || -> anyhow::Result<VecEnv<AuvEnv>> {
        Ok(VecEnv::new((0..k).map(|_| AuvEnv::new(model.clone(), Mode::Training)).collect(), 1)?)
    };
    // A fixed, varied action sequence, so the simulator is measured without a policy.
    let table: Vec<f32> = (0..4096 * 2).map(|i| (i as f32 * 0.618_034).fract() * 2.0 - 1.0).collect();
    let rounds = steps.div_ceil(k as u64);
    let mut env_only = Vec::new();
    let mut with_expert = Vec::new();
    let mut actions = vec![0.0f32; 2 * k];
    for _ in 0..repeats {
        let mut venv = make()?;
        let t0 = Instant::now();
        for r in 0..rounds {
            let off = (r as usize * 2 * k) % (table.len() - 2 * k);
            venv.step(&table[off..off + 2 * k])?;
        }
        env_only.push((rounds * k as u64) as f64 / t0.elapsed().as_secs_f64());

        let mut venv = make()?;
        let mut experts: Vec<Expert> = (0..k).map(|_| Expert::new(cfg)).collect();
        let od = venv.obs_dim();
        let expert_rounds = expert_steps.div_ceil(k as u64);
        let t0 = Instant::now();
        for _ in 0..expert_rounds {
            for (i, e) in experts.iter_mut().enumerate() {
                e.act(&venv.obs()[i * od..(i + 1) * od], &mut actions[2 * i..2 * i + 2]);
            }
            venv.step(&actions)?;
        }
        with_expert.push((expert_rounds * k as u64) as f64 / t0.elapsed().as_secs_f64());
    }
    println!(
        "bench sim: scene {}, {k} environments, {} steps ({} with the expert) x {repeats} repeats, one thread",
        cfg.name,
        rounds * k as u64,
        expert_steps.div_ceil(k as u64) * k as u64
    );
    for (name, v) in [("simulator only", env_only), ("simulator + expert", with_expert)] {
        let (lo, hi) = (v.iter().copied().fold(f64::MAX, f64::min), v.iter().copied().fold(0.0, f64::max));
        println!("  {name:<20} median {:>12.0} steps/s  (min {:.0}, max {:.0})", median(v), lo, hi);
    }
    Ok(())
}
