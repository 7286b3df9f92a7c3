//! Which runs a suite holds: every algorithm in every scene at the paper's long training length,
//! PPO, GAIL and MAG in the first two scenes at its short one (section 4.3), and, asked for, MAG
//! with the paper's memory (an LSTM, `[ppo.memory]` at its defaults) in every scene at the long
//! length, each over a number of seeds. The algorithms' configs are the shipped `configs/runs/*-scene1.toml`, which
//! carry the paper's hyperparameters; the suite sets scene, steps and seed.

use std::path::{Path, PathBuf};

use mag_learner::config::MemoryConfig;

use crate::run_config::{Algorithm, Overrides, RunConfig};
use crate::setting::Setting;

/// The algorithms compared, in table order.
pub const ALGORITHMS: [Algorithm; 4] = [Algorithm::Ppo, Algorithm::Sac, Algorithm::Gail, Algorithm::Mag];

/// The algorithms the paper also trains at the short length (Table 4).
pub const SHORT_ALGORITHMS: [Algorithm; 3] = [Algorithm::Ppo, Algorithm::Gail, Algorithm::Mag];

/// Steps of a recorded tracking demonstration (the training step limit), for the cost estimate.
const EXPERT_STEPS_PER_EPISODE: u32 = 1000;

/// A named set of runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    /// The paper's lengths: 100,000 and 20,000 env steps, evaluated over 10 x 2000 steps.
    Paper,
    /// A first look in a few minutes: 6,144 and 2,048 steps, evaluated over 2 x 500 steps.
    Quick,
}

/// The lengths and test size of a suite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lengths {
    /// Env steps of every algorithm's run (the paper's 100,000).
    pub long: u64,
    /// Env steps of the short runs (the paper's 20,000).
    pub short: u64,
    /// Tracking-test episodes per trained policy.
    pub eval_episodes: u32,
    /// Steps per tracking-test episode.
    pub eval_steps: u32,
    /// Expert episodes recorded as demonstrations for GAIL and MAG, per scene and seed (they
    /// replace the shipped configs' `demo_episodes`).
    pub demo_episodes: u32,
}

impl Suite {
    pub fn lengths(self) -> Lengths {
        match self {
            Suite::Paper => Lengths {
                long: 100_000,
                short: 20_000,
                eval_episodes: 10,
                eval_steps: 2000,
                demo_episodes: 80,
            },
            Suite::Quick => {
                Lengths { long: 6144, short: 2048, eval_episodes: 2, eval_steps: 500, demo_episodes: 3 }
            }
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Suite::Paper => "paper",
            Suite::Quick => "quick",
        }
    }
}

/// One training run of the suite.
#[derive(Debug, Clone)]
pub struct Spec {
    pub algorithm: Algorithm,
    /// Scene as given (built-in name or path).
    pub scene: String,
    /// The scene's own name, for folders and tables.
    pub scene_name: String,
    pub steps: u64,
    pub seed: u64,
    /// MAG with the paper's memory, beside the feed-forward policy of the tables.
    pub memory: bool,
    pub cfg: RunConfig,
}

impl Spec {
    /// The run's folder under the suite's `runs/`.
    pub fn folder(&self, out: &Path) -> PathBuf {
        out.join("runs").join(format!(
            "{}{}-{}-{}k-seed{}",
            algorithm_name(self.algorithm),
            if self.memory { "-memory" } else { "" },
            self.scene_name,
            self.steps / 1000,
            self.seed
        ))
    }

    /// A rough cost in core-seconds on this project's 2-core machine, for starting the longest
    /// runs first and estimating the time left.
    pub fn cost(&self) -> f64 {
        let steps = self.steps as f64;
        match self.algorithm {
            Algorithm::Sac => steps / 70.0 / f64::from(self.cfg.sac.update_every.max(1)),
            Algorithm::Ppo => steps / 7000.0,
            // The update on sequences costs about 4 times the feed-forward one (`mag bench
            // learner`), and the update is most of MAG's time.
            Algorithm::Gail | Algorithm::Mag if self.memory => steps / 1000.0,
            Algorithm::Gail | Algorithm::Mag => steps / 3500.0,
        }
    }

    /// Whether the run learns from demonstrations.
    pub fn uses_demos(&self) -> bool {
        self.algorithm.uses_gail()
    }

    /// The rough cost of recording the run's demonstrations, as [`Spec::cost`].
    pub fn demo_cost(&self) -> f64 {
        f64::from(self.cfg.demo_episodes) * f64::from(EXPERT_STEPS_PER_EPISODE) / 2000.0
    }
}

/// The demonstrations every run of a scene and seed learns from, recorded once: GAIL and MAG
/// at both lengths then imitate the same expert episodes, and the suite records a quarter as
/// much.
pub fn demo_file(out: &Path, scene_name: &str, seed: u64) -> PathBuf {
    out.join("demos").join(format!("{scene_name}-seed{seed}.magdemo"))
}

pub fn algorithm_name(a: Algorithm) -> &'static str {
    match a {
        Algorithm::Ppo => "ppo",
        Algorithm::Sac => "sac",
        Algorithm::Gail => "gail",
        Algorithm::Mag => "mag",
    }
}

pub fn algorithm_label(a: Algorithm) -> &'static str {
    match a {
        Algorithm::Ppo => "PPO",
        Algorithm::Sac => "SAC",
        Algorithm::Gail => "GAIL",
        Algorithm::Mag => "MAG",
    }
}

/// The shipped config of an algorithm, as text.
pub fn base_config(a: Algorithm) -> &'static str {
    match a {
        Algorithm::Ppo => include_str!("../../configs/runs/ppo-scene1.toml"),
        Algorithm::Sac => include_str!("../../configs/runs/sac-scene1.toml"),
        Algorithm::Gail => include_str!("../../configs/runs/gail-scene1.toml"),
        Algorithm::Mag => include_str!("../../configs/runs/mag-scene1.toml"),
    }
}

/// Every run of `suite` over `scenes` (given, named) and seeds `1..=seeds`; with `memory`, also
/// MAG with the paper's memory in every scene at the long length.
pub fn plan(
    suite: Suite,
    scenes: &[(String, String)],
    seeds: u64,
    memory: bool,
    sets: &[Setting],
) -> anyhow::Result<Vec<Spec>> {
    let len = suite.lengths();
    let mut specs = Vec::new();
    for (i, (scene, scene_name)) in scenes.iter().enumerate() {
        let mut lengths = vec![(len.long, &ALGORITHMS[..])];
        if i < 2 {
            lengths.push((len.short, &SHORT_ALGORITHMS[..]));
        }
        for (steps, algorithms) in lengths {
            for &algorithm in algorithms {
                for seed in 1..=seeds {
                    let cfg = run_config(suite, algorithm, scene, steps, seed, sets)?;
                    specs.push(Spec {
                        algorithm,
                        scene: scene.clone(),
                        scene_name: scene_name.clone(),
                        steps,
                        seed,
                        memory: false,
                        cfg,
                    });
                }
            }
        }
        for seed in (1..=seeds).filter(|_| memory) {
            let mut cfg = run_config(suite, Algorithm::Mag, scene, len.long, seed, sets)?;
            cfg.ppo.memory = Some(MemoryConfig::default());
            cfg.validate()?;
            specs.push(Spec {
                algorithm: Algorithm::Mag,
                scene: scene.clone(),
                scene_name: scene_name.clone(),
                steps: len.long,
                seed,
                memory: true,
                cfg,
            });
        }
    }
    for a in specs.iter().filter(|s| s.uses_demos()) {
        for b in specs.iter().filter(|b| b.uses_demos() && b.scene == a.scene && b.seed == a.seed) {
            let (x, y) = (&a.cfg, &b.cfg);
            anyhow::ensure!(
                (x.demo_episodes, x.demo_mode, x.demo_noise.to_bits(), x.demo_start)
                    == (y.demo_episodes, y.demo_mode, y.demo_noise.to_bits(), y.demo_start),
                "the shipped configs of {} and {} record demonstrations differently, so their runs cannot share them",
                algorithm_name(a.algorithm),
                algorithm_name(b.algorithm)
            );
        }
    }
    Ok(specs)
}

fn run_config(
    suite: Suite,
    a: Algorithm,
    scene: &str,
    steps: u64,
    seed: u64,
    sets: &[Setting],
) -> anyhow::Result<RunConfig> {
    let o = Overrides {
        sets: sets.to_vec(),
        scene: Some(scene.to_owned()),
        steps: Some(steps),
        seed: Some(seed),
        ..Overrides::default()
    };
    let origin = format!("the shipped config of {}", algorithm_name(a));
    let mut cfg = RunConfig::parse_with(base_config(a), &origin, &o)?;
    cfg.demo_episodes = suite.lengths().demo_episodes;
    if suite == Suite::Quick {
        cfg.sac.warmup_steps = cfg.sac.warmup_steps.min(steps / 4);
    }
    cfg.resolve();
    cfg.validate()?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_suite_holds_the_papers_runs() {
        let scenes: Vec<(String, String)> =
            (1..=3).map(|i| (format!("scene{i}"), format!("scene{i}"))).collect();
        let specs = plan(Suite::Paper, &scenes, 3, true, &[]).unwrap();
        // 4 algorithms x 3 scenes at 100k, 3 algorithms x 2 scenes at 20k, MAG with memory in 3
        // scenes at 100k, 3 seeds each.
        assert_eq!(specs.len(), (12 + 6 + 3) * 3);
        assert_eq!(specs.iter().filter(|s| s.steps == 100_000).count(), 45);
        let memory: Vec<_> = specs.iter().filter(|s| s.memory).collect();
        assert!(memory.len() == 9 && memory.iter().all(|s| s.cfg.ppo.memory.is_some() && s.steps == 100_000));
        assert!(specs.iter().filter(|s| !s.memory).all(|s| s.cfg.ppo.memory.is_none()));
        assert!(specs.iter().filter(|s| s.steps == 20_000).all(|s| s.scene != "scene3"));
        assert!(specs.iter().all(|s| s.cfg.ppo.max_steps == s.steps));
        let folders: std::collections::HashSet<_> = specs.iter().map(|s| s.folder(Path::new("r"))).collect();
        assert_eq!(folders.len(), specs.len(), "every run has its own folder");
        assert!(specs.iter().all(|s| s.cfg.eval.every > 0), "every run keeps its best policy");
        let plain = plan(Suite::Paper, &scenes, 5, false, &[]).unwrap();
        assert_eq!(plain.len(), (12 + 6) * 5, "without --memory no run has memory");
        assert!(plain.iter().all(|s| !s.memory));
    }
}
