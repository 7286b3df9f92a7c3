//! `mag scene-sweep`: the expert's tracking test over a grid of disturbances (current speed and
//! target noise) applied to one scene, against the same test in a reference scene, so that a
//! scene's disturbance is chosen from measured figures rather than guessed.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use anyhow::Context;
use clap::Args;
use mag_sim::config::SceneConfig;
use mag_sim::eval::{EvalSettings, evaluate};
use mag_sim::expert::Expert;
use mag_sim::scene::Scene;

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// Scene whose disturbance is varied (built-in name or TOML path); all else is kept.
    #[arg(long, default_value = "scene2")]
    scene: String,
    /// Scene whose expert is the yardstick: every cell's after-capture d is given as a ratio
    /// to this scene's, tested on the same seeds.
    #[arg(long, default_value = "scene1")]
    reference: String,
    /// Current speeds (m/s), each the mean speed of every episode (min = max speed); 0 turns
    /// the current off.
    #[arg(long, value_delimiter = ',', default_value = "0,0.05,0.1,0.2,0.3")]
    currents: Vec<f64>,
    /// Target noise levels, each SPEED:HEADING (fraction of the mean speed : rad).
    #[arg(long, value_delimiter = ',', default_value = "0.05:0.1,0.2:0.3")]
    noise: Vec<Noise>,
    /// Expert variants: `guidance` (its guidance law alone, `plan = false`) and `planner`.
    #[arg(long, value_delimiter = ',', default_value = "guidance,planner")]
    experts: Vec<Variant>,
    /// Test seeds; each runs `--episodes` episodes from the scene's test starts.
    #[arg(long, value_delimiter = ',', default_value = "1001,1002,1003")]
    seeds: Vec<u64>,
    /// Episodes per seed.
    #[arg(long, default_value_t = 10)]
    episodes: u32,
    /// Steps per episode.
    #[arg(long, default_value_t = 2000)]
    steps: u32,
    /// Folder for `sweep.csv` (a row per cell and seed) and `sweep.md` (a row per cell).
    #[arg(long)]
    out: PathBuf,
}

/// Target noise: relative speed noise and heading noise (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    pub speed: f64,
    pub heading: f64,
}

impl FromStr for Noise {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("'{s}': expected SPEED:HEADING, two non-negative numbers such as 0.05:0.1");
        let (a, b) = s.split_once(':').ok_or_else(bad)?;
        let (speed, heading) =
            (a.trim().parse::<f64>().map_err(|_| bad())?, b.trim().parse::<f64>().map_err(|_| bad())?);
        if !(speed >= 0.0 && heading >= 0.0 && speed.is_finite() && heading.is_finite()) {
            return Err(bad());
        }
        Ok(Noise { speed, heading })
    }
}

/// Which expert a cell runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Variant {
    /// The guidance law alone.
    Guidance,
    /// The guidance law with the planner that simulates candidate manoeuvres.
    Planner,
}

/// One cell of the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    pub current: f64,
    pub noise: Noise,
    pub expert: Variant,
}

impl Cell {
    /// The scene of this cell: `base` with the cell's current, noise and expert.
    pub fn apply(&self, base: &SceneConfig) -> SceneConfig {
        let mut s = base.clone();
        s.current.enabled = self.current > 0.0;
        if s.current.enabled {
            s.current.min_speed = self.current;
            s.current.max_speed = self.current;
            s.current.speed_limit = s.current.speed_limit.max(self.current);
        }
        s.target.speed_noise = self.noise.speed;
        s.target.heading_noise = self.noise.heading;
        s.expert.plan = self.expert == Variant::Planner;
        s
    }
}

/// The expert's test in one scene on one seed.
#[derive(Debug, Clone, Copy)]
pub struct Outcome {
    /// Mean distance from each episode's first capture on (m); NaN when nothing was captured.
    pub after_capture_d: f64,
    /// Fraction of the steps after the first capture within epsilon.
    pub after_capture_within: f64,
    /// Fraction of episodes with a capture.
    pub capture_rate: f64,
    /// Mean distance over all steps (m).
    pub d: f64,
}

/// Runs the expert's tracking test in `scene` on `seed`.
pub fn test_expert(scene: &SceneConfig, seed: u64, episodes: u32, steps: u32) -> anyhow::Result<Outcome> {
    let hash = Scene::Auv(Box::new(scene.clone())).config_hash();
    let mut expert = Expert::new(scene);
    let settings = EvalSettings { episodes, steps, seed };
    let (report, _) = evaluate(scene, hash, &mut expert, None, settings)
        .with_context(|| format!("testing the expert in scene '{}'", scene.name))?;
    let p = &report.pooled;
    let after = p.after_capture.as_ref();
    Ok(Outcome {
        after_capture_d: after.map_or(f64::NAN, |a| a.mean_distance),
        after_capture_within: after.map_or(0.0, |a| a.within_epsilon),
        capture_rate: p.capture_rate,
        d: p.tracking.mean_distance,
    })
}

/// Runs `jobs` on every core, keeping their order.
fn run_all<T: Send>(jobs: Vec<Box<dyn FnOnce() -> T + Send + '_>>) -> Vec<T> {
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(jobs.len().max(1));
    let queue = std::sync::Mutex::new(jobs.into_iter().enumerate().collect::<Vec<_>>());
    let done = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let next = queue.lock().expect("the sweep's queue").pop();
                    let Some((i, job)) = next else { break };
                    let out = job();
                    done.lock().expect("the sweep's results").push((i, out));
                }
            });
        }
    });
    let mut done = done.into_inner().expect("the sweep's results");
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, o)| o).collect()
}

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = xs.collect();
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

pub fn run(a: SweepArgs) -> anyhow::Result<()> {
    crate::experiment::source_commit();
    anyhow::ensure!(a.episodes > 0 && a.steps > 0, "--episodes and --steps must be at least 1");
    anyhow::ensure!(!a.seeds.is_empty(), "--seeds: give at least one seed");
    for &c in &a.currents {
        anyhow::ensure!(c.is_finite() && c >= 0.0, "--currents: {c} is not a speed (m/s, at least 0)");
    }
    let base = Scene::load(&a.scene)?.auv()?.clone();
    let reference = Scene::load(&a.reference)?.auv()?.clone();
    let mut cells = Vec::new();
    for &expert in &a.experts {
        for &noise in &a.noise {
            cells.extend(a.currents.iter().map(|&current| Cell { current, noise, expert }));
        }
    }
    for c in &cells {
        c.apply(&base).validate().with_context(|| format!("--scene {} with {c:?}", a.scene))?;
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let (episodes, steps) = (a.episodes, a.steps);
    let mut jobs: Vec<Box<dyn FnOnce() -> anyhow::Result<Outcome> + Send>> = Vec::new();
    for &seed in &a.seeds {
        let r = reference.clone();
        jobs.push(Box::new(move || test_expert(&r, seed, episodes, steps)));
    }
    for c in &cells {
        for &seed in &a.seeds {
            let scene = c.apply(&base);
            jobs.push(Box::new(move || test_expert(&scene, seed, episodes, steps)));
        }
    }
    tracing::info!("{} tests of {episodes} x {steps} steps", jobs.len());
    let outcomes = run_all(jobs).into_iter().collect::<anyhow::Result<Vec<_>>>()?;
    let (refs, rest) = outcomes.split_at(a.seeds.len());
    let ref_d = mean(refs.iter().map(|o| o.after_capture_d));
    let rows: Vec<(Cell, &[Outcome])> = cells.iter().copied().zip(rest.chunks(a.seeds.len())).collect();
    write_csv(&a.out.join("sweep.csv"), &a.seeds, refs, &rows)?;
    let md = markdown(&a, ref_d, &rows);
    let path = a.out.join("sweep.md");
    std::fs::write(&path, &md).with_context(|| format!("writing {}", path.display()))?;
    print!("{md}");
    println!("wrote {} and {}", a.out.join("sweep.csv").display(), path.display());
    Ok(())
}

fn write_csv(
    path: &Path,
    seeds: &[u64],
    refs: &[Outcome],
    rows: &[(Cell, &[Outcome])],
) -> anyhow::Result<()> {
    let err = || format!("writing {}", path.display());
    let mut w = csv::Writer::from_path(path).with_context(err)?;
    w.write_record([
        "scene",
        "current_mps",
        "speed_noise",
        "heading_noise_rad",
        "expert",
        "seed",
        "after_capture_d_m",
        "after_capture_within_eps",
        "capture_rate",
        "d_m",
    ])
    .with_context(err)?;
    let mut put = |scene: &str, cell: Option<&Cell>, seed: u64, o: &Outcome| {
        let f = |x: f64| format!("{x:.4}");
        let (current, speed, heading, expert) = match cell {
            Some(c) => {
                (f(c.current), f(c.noise.speed), f(c.noise.heading), format!("{:?}", c.expert).to_lowercase())
            }
            None => Default::default(),
        };
        w.write_record([
            scene.to_string(),
            current,
            speed,
            heading,
            expert,
            seed.to_string(),
            f(o.after_capture_d),
            f(o.after_capture_within),
            f(o.capture_rate),
            f(o.d),
        ])
    };
    for (seed, o) in seeds.iter().zip(refs) {
        put("reference", None, *seed, o).with_context(err)?;
    }
    for (c, outs) in rows {
        for (seed, o) in seeds.iter().zip(outs.iter()) {
            put("swept", Some(c), *seed, o).with_context(err)?;
        }
    }
    w.flush().with_context(err)
}

fn markdown(a: &SweepArgs, ref_d: f64, rows: &[(Cell, &[Outcome])]) -> String {
    let list = |v: Vec<String>| v.join(",");
    let command = format!(
        "mag scene-sweep --scene {} --reference {} --currents {} --noise {} --experts {} --seeds {} --episodes {} --steps {}",
        a.scene,
        a.reference,
        list(a.currents.iter().map(f64::to_string).collect()),
        list(a.noise.iter().map(|n| format!("{}:{}", n.speed, n.heading)).collect()),
        list(a.experts.iter().map(|e| format!("{e:?}").to_lowercase()).collect()),
        list(a.seeds.iter().map(u64::to_string).collect()),
        a.episodes,
        a.steps
    );
    let mut s = format!(
        "Expert in `{}` over current speed and target noise; yardstick `{}` (its expert's after-capture d \
         {ref_d:.2} m on the same seeds). Seeds {:?}, {} episodes x {} steps each, from the scenes' test \
         starts. \"x yardstick\": the cell's after-capture d over the yardstick's; \"worst seed x\": its worst \
         seed's over the yardstick's mean. Made by `{command}` at commit {}.\n\n",
        a.scene,
        a.reference,
        a.seeds,
        a.episodes,
        a.steps,
        crate::experiment::source_commit()
    );
    s.push_str("| expert | target noise (speed, heading) | current (m/s) | after capture d (m) | x yardstick | worst seed x | within eps after | capture rate |\n");
    s.push_str("|---|---|---|---|---|---|---|---|\n");
    for (c, outs) in rows {
        let d = mean(outs.iter().map(|o| o.after_capture_d));
        let worst = outs.iter().map(|o| o.after_capture_d).fold(f64::NAN, f64::max);
        s.push_str(&format!(
            "| {} | {}, {} | {} | {d:.2} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
            format!("{:?}", c.expert).to_lowercase(),
            c.noise.speed,
            c.noise.heading,
            c.current,
            d / ref_d,
            worst / ref_d,
            mean(outs.iter().map(|o| o.after_capture_within)),
            mean(outs.iter().map(|o| o.capture_rate)),
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_parses_and_bad_noise_is_named() {
        assert_eq!("0.2:0.3".parse::<Noise>().unwrap(), Noise { speed: 0.2, heading: 0.3 });
        for bad in ["0.2", "a:0.1", "-1:0.1", "0.1:inf"] {
            let e = bad.parse::<Noise>().unwrap_err();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn a_cell_sets_only_its_disturbance() {
        let base = Scene::load("scene2").unwrap().auv().unwrap().clone();
        let cell =
            Cell { current: 0.05, noise: Noise { speed: 0.05, heading: 0.1 }, expert: Variant::Planner };
        let s = cell.apply(&base);
        assert!(s.current.enabled && s.current.min_speed == 0.05 && s.current.max_speed == 0.05);
        assert!(s.expert.plan && s.target.speed_noise == 0.05 && s.target.heading_noise == 0.1);
        assert_eq!(s.vehicle, base.vehicle);
        assert_eq!(s.episode, base.episode);
        let still = Cell { current: 0.0, ..cell }.apply(&base);
        assert!(!still.current.enabled);
        s.validate().unwrap();
    }
}
