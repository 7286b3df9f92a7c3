//! `mag eval`: the paper's Monte Carlo tracking test.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use mag_sim::config::Start;
use mag_sim::eval::{EvalReport, EvalSettings, Trace, TrackingSummary, evaluate};
use mag_sim::policy::Policy;
use mag_sim::scene::Scene;

use crate::trace::{TRACE_COLUMNS, trace_fields};

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Built-in scene name or path to a scene TOML file. Default: the `--run`'s, else `scene1`.
    #[arg(long)]
    scene: Option<String>,
    /// Policy to evaluate: `expert` or a policy file. Default: the `--run`'s, else `expert`.
    #[arg(long)]
    policy: Option<String>,
    /// A run folder (`mag learn`, `mag train`): its trained policy (`policy.magpol`) in the
    /// scene of its `config.toml`.
    #[arg(long, value_name = "DIR")]
    run: Option<PathBuf>,
    /// Number of tracking episodes.
    #[arg(long, default_value_t = 20)]
    episodes: u32,
    /// Steps per episode.
    #[arg(long, default_value_t = 2000)]
    steps: u32,
    /// Run seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Start distribution of the episodes instead of the scene's `test_start` (`far`, `near`,
    /// `mixed`): `--start near --episodes 10 --steps 2000` is the paper-style test.
    #[arg(long)]
    start: Option<Start>,
    /// Write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write PNG figures of the first episode into this folder.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write every episode step by step (positions, heading, surge, actions, contacts, and what
    /// the shadow policy would have done in the same state) as CSV to this file.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Policy asked, in `--trace`, for its action in every state the tested policy meets:
    /// `expert` or a policy file (`--policy expert --shadow FILE` asks a trained policy on the
    /// expert's own states).
    #[arg(long, default_value = "expert", requires = "trace")]
    shadow: String,
}

/// The scene and policy of a test: the flags', else the run folder's, else scene 1 and the expert.
fn what_to_test(a: &EvalArgs) -> anyhow::Result<(String, String)> {
    let Some(run) = &a.run else {
        return Ok((
            a.scene.clone().unwrap_or_else(|| "scene1".into()),
            a.policy.clone().unwrap_or_else(|| "expert".into()),
        ));
    };
    let dir = mag_protocol::run_dir::RunDir::new(run);
    let cfg = crate::run_config::RunConfig::load(&dir.config())
        .with_context(|| format!("--run {}", run.display()))?;
    let policy = dir.policy();
    anyhow::ensure!(
        a.policy.is_some() || policy.exists(),
        "--run {}: no trained policy yet ({} is missing)",
        run.display(),
        policy.display()
    );
    Ok((
        a.scene.clone().unwrap_or(cfg.scene),
        a.policy.clone().unwrap_or_else(|| policy.display().to_string()),
    ))
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.episodes > 0, "--episodes must be at least 1");
    anyhow::ensure!(a.steps > 0, "--steps must be at least 1");
    let (scene_name, policy_name) = what_to_test(&a)?;
    let scene = Scene::load(&scene_name)?;
    let mut cfg = scene.auv()?.clone();
    if let Some(start) = a.start {
        cfg.episode.test_start = start;
    }
    let cfg = &cfg;
    let mut policy = crate::policy::resolve(&policy_name, cfg)?;
    // Shadowed only for the step trace: the expert plans at every step, which would slow a
    // plain evaluation for nothing.
    let mut shadow = match &a.trace {
        Some(_) => Some(crate::policy::resolve(&a.shadow, cfg).context("--shadow")?),
        None => None,
    };
    let settings = EvalSettings { episodes: a.episodes, steps: a.steps, seed: a.seed };
    let (report, traces) = evaluate(
        cfg,
        scene.config_hash(),
        policy.as_mut(),
        shadow.as_mut().map(|s| s.as_mut() as &mut dyn Policy),
        settings,
    )
    .with_context(|| format!("evaluating in scene '{}'", cfg.name))?;
    print_report(&report);
    if let Some(path) = &a.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &a.trace {
        write_steps(path, &traces)?;
        println!("wrote {}", path.display());
    }
    if let Some(dir) = &a.plot {
        let files = crate::plot::episode_figures(dir, cfg, &traces[0], &report.policy)?;
        for f in files {
            println!("wrote {}", f.display());
        }
    }
    Ok(())
}

/// `--trace`: the columns of a run's `trace.csv` for every step of every episode (numbered from
/// 0 as in the report), then what the vehicle did in the step and what the shadow policy would
/// have done (empty fields for traces evaluated without one).
fn write_steps(path: &Path, traces: &[Trace]) -> anyhow::Result<()> {
    let err = || format!("writing {}", path.display());
    let mut w = csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    let extra = ["heading_deg", "surge", "throttle", "steering", "wall", "collision"];
    let header: Vec<&str> = std::iter::once("episode")
        .chain(TRACE_COLUMNS)
        .chain(extra)
        .chain(["shadow_throttle", "shadow_steering"])
        .collect();
    w.write_record(&header).with_context(err)?;
    for (e, t) in traces.iter().enumerate() {
        for i in 0..t.distance.len() {
            let shadow = t.shadow.get(i).map(|s| [s[0].to_string(), s[1].to_string()]).unwrap_or_default();
            let row = std::iter::once(e.to_string())
                .chain(trace_fields(t, i))
                .chain([
                    t.heading[i].to_degrees().to_string(),
                    t.surge[i].to_string(),
                    t.actions[i][0].to_string(),
                    t.actions[i][1].to_string(),
                    u8::from(t.wall[i]).to_string(),
                    u8::from(t.collision[i]).to_string(),
                ])
                .chain(shadow);
            w.write_record(row).with_context(err)?;
        }
    }
    w.flush().with_context(err)
}

fn print_report(r: &EvalReport) {
    println!(
        "scene {} | policy {} | {} episodes x {} steps | {} starts | seed {}",
        r.scene,
        r.policy,
        r.episodes,
        r.steps_per_episode,
        r.start.name(),
        r.seed
    );
    let mut table = crate::table::new(&[
        "ep",
        "d (m)",
        "Var_d",
        "CV",
        "<=eps",
        "capture@",
        "d after (m)",
        "<=eps after",
        "return",
    ]);
    for (i, e) in r.per_episode.iter().enumerate() {
        let cap = e.first_capture_step.map_or("-".to_string(), |s| s.to_string());
        let after = |f: fn(&TrackingSummary) -> String| e.after_capture.as_ref().map_or("-".into(), f);
        table.add_row(vec![
            i.to_string(),
            format!("{:.4}", e.tracking.mean_distance),
            format!("{:.4}", e.tracking.var_distance),
            e.tracking.collisions.to_string(),
            format!("{:.3}", e.tracking.within_epsilon),
            cap,
            after(|a| format!("{:.4}", a.mean_distance)),
            after(|a| format!("{:.3}", a.within_epsilon)),
            format!("{:.4}", e.training_return),
        ]);
    }
    println!("{table}");
    let p = &r.pooled;
    let t = &p.tracking;
    println!(
        "pooled: d = {:.4} m, Var_d = {:.4}, CV = {}, within eps = {:.3}, capture rate = {:.2}",
        t.mean_distance, t.var_distance, t.collisions, t.within_epsilon, p.capture_rate
    );
    println!(
        "        mean AUV ({:.4}, {:.4}), mean target ({:.4}, {:.4})",
        t.mean_auv[0], t.mean_auv[1], t.mean_target[0], t.mean_target[1]
    );
    println!("        collision violations per 2000-step simulation = {:.2}", p.collisions_per_2000_steps());
    match (&p.after_capture, &p.steps_to_capture) {
        (Some(a), Some(c)) => println!(
            "after the first capture: d = {:.4} m, Var_d = {:.4}, within eps = {:.3}, CV = {}; \
             first capture at step {:.0} on average ({:.0}-{:.0})",
            a.mean_distance, a.var_distance, a.within_epsilon, a.collisions, c.mean, c.min, c.max
        ),
        _ => println!("after the first capture: no episode captured the target"),
    }
    let ret = &p.training_return;
    println!(
        "        training-episode return: max {:.4} min {:.4} mean {:.4} var {:.6}",
        ret.max, ret.min, ret.mean, ret.var
    );
}

#[cfg(test)]
mod tests {
    use mag_sim::eval::paper_style;
    use mag_sim::expert::Expert;

    use super::*;

    /// Full throttle, rudder amidships: bound to run into the walls.
    struct Straight;

    impl Policy for Straight {
        fn name(&self) -> String {
            "straight".into()
        }
        fn act(&mut self, _obs: &[f32], action: &mut [f32]) {
            action.copy_from_slice(&[1.0, 0.0]);
        }
    }

    #[test]
    fn the_step_trace_has_every_step_of_every_episode_and_its_contacts() {
        let scene = Scene::load("scene3").unwrap();
        let cfg = scene.auv().unwrap();
        let settings = EvalSettings { episodes: 3, steps: 400, seed: 5 };
        let mut expert = Expert::new(cfg);
        let (report, traces) =
            evaluate(cfg, scene.config_hash(), &mut Straight, Some(&mut expert), settings).unwrap();
        let path = std::env::temp_dir().join(format!("mag-steps-{}.csv", std::process::id()));
        write_steps(&path, &traces).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(header.len(), 15, "{header:?}");
        let rows: Vec<Vec<f64>> =
            lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect()).collect();
        assert_eq!(rows.len(), 3 * 400);
        assert!(rows.iter().all(|r| r.len() == header.len()));
        let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
        assert_eq!(rows[400][col("episode")], 1.0);
        assert_eq!(rows[400][col("step")], 1.0);
        assert!(rows.iter().all(|r| r[col("throttle")] == 1.0 && r[col("steering")] == 0.0));
        assert!(rows.iter().any(|r| r[col("wall")] == 1.0), "a vehicle that never turns meets a wall");
        let cv: f64 = rows.iter().map(|r| r[col("collision")]).sum();
        assert_eq!(cv, f64::from(report.pooled.tracking.collisions));
        let d = rows.iter().map(|r| r[col("distance")]).sum::<f64>() / rows.len() as f64;
        assert!((d - report.pooled.tracking.mean_distance).abs() < 1e-3, "{d}");
        let steer = col("shadow_steering");
        assert!(rows.iter().all(|r| (-1.0..=1.0).contains(&r[steer])));
        assert!(rows.iter().any(|r| r[steer] != 0.0), "the expert would have turned somewhere");
    }

    /// The shadow sees the states the tested policy meets, step by step and episode by
    /// episode: an expert shadowing the expert agrees with it at every step, and shadowing
    /// leaves the episode as it was.
    #[test]
    fn a_shadow_expert_follows_the_tested_policys_episode() {
        let scene = Scene::load("scene3").unwrap();
        let cfg = scene.auv().unwrap();
        let settings = EvalSettings { episodes: 2, steps: 300, seed: 9 };
        let (mut driver, mut shadow) = (Expert::new(cfg), Expert::new(cfg));
        let (_, traces) =
            evaluate(cfg, scene.config_hash(), &mut driver, Some(&mut shadow), settings).unwrap();
        for t in &traces {
            assert_eq!(t.shadow.len(), t.actions.len());
            assert_eq!(t.shadow, t.actions);
        }
        let (_, plain) = evaluate(cfg, scene.config_hash(), &mut Expert::new(cfg), None, settings).unwrap();
        assert!(plain.iter().all(|t| t.shadow.is_empty()));
        assert_eq!(plain[0].actions, traces[0].actions, "a shadow does not change the episode");
    }

    /// Counted from each episode's first capture, the statistics are those of the trace's steps
    /// from that step on; an episode without a capture has none.
    #[test]
    fn after_capture_statistics_are_those_of_the_steps_from_the_first_capture_on() {
        let scene = Scene::load("scene1").unwrap();
        let cfg = scene.auv().unwrap();
        let settings = EvalSettings { episodes: 2, steps: 1200, seed: 11 };
        let (report, traces) =
            evaluate(cfg, scene.config_hash(), &mut Expert::new(cfg), None, settings).unwrap();
        let mut pooled = Vec::new();
        for (e, t) in report.per_episode.iter().zip(&traces) {
            let first = e.first_capture_step.expect("the expert captures within 1200 steps") as usize;
            let after: Vec<f64> = t.distance[first - 1..].iter().map(|d| f64::from(*d)).collect();
            let a = e.after_capture.as_ref().unwrap();
            let mean = after.iter().sum::<f64>() / after.len() as f64;
            assert!((a.mean_distance - mean).abs() < 1e-4, "{} vs {mean}", a.mean_distance);
            assert!(a.mean_distance < e.tracking.mean_distance, "the approach is the far part");
            assert!(a.within_epsilon >= e.tracking.within_epsilon);
            pooled.extend(after);
        }
        let a = report.pooled.after_capture.as_ref().unwrap();
        let mean = pooled.iter().sum::<f64>() / pooled.len() as f64;
        assert!((a.mean_distance - mean).abs() < 1e-4);
        let c = report.pooled.steps_to_capture.unwrap();
        assert!(c.min >= 1.0 && c.max <= 1200.0 && c.min <= c.mean && c.mean <= c.max, "{c:?}");
        let p = &report.pooled;
        let per_sim = f64::from(p.tracking.collisions) * 2000.0 / 2400.0;
        assert!((p.collisions_per_2000_steps() - per_sim).abs() < 1e-12);

        // Five steps from a start at least 5 m away (epsilon 1 m): no capture, nothing after one.
        let short = EvalSettings { steps: 5, ..settings };
        let (straight, _) = evaluate(cfg, scene.config_hash(), &mut Straight, None, short).unwrap();
        assert!(
            straight.per_episode.iter().all(|e| e.first_capture_step.is_none() && e.after_capture.is_none())
        );
        assert!(straight.pooled.after_capture.is_none() && straight.pooled.steps_to_capture.is_none());
    }

    #[test]
    fn the_paper_style_test_is_ten_2000_step_simulations_from_near_starts() {
        let scene = Scene::load("scene1").unwrap();
        let cfg = scene.auv().unwrap();
        let mut expert = Expert::new(cfg);
        let (report, trace) = paper_style(cfg, scene.config_hash(), &mut expert, 11).unwrap();
        assert_eq!((report.episodes, report.steps_per_episode, report.start), (10, 2000, Start::Near));
        assert_eq!(report.per_episode.len(), 10);
        assert_eq!(report.pooled.steps, 10 * 2000);
        assert_eq!(trace.distance.len(), 2000);
        // It starts 3 m behind the target at its speed: the approach takes seconds (from far
        // starts the expert's first capture comes after 220-770 steps).
        assert!(trace.distance[0] < 3.1, "{}", trace.distance[0]);
        for e in &report.per_episode {
            let first = e.first_capture_step.expect("the expert captures from a near start");
            assert!(first < 400, "first capture at step {first}");
        }
        let far = EvalSettings { episodes: 1, steps: 2000, seed: 11 };
        let (from_far, _) = evaluate(cfg, scene.config_hash(), &mut Expert::new(cfg), None, far).unwrap();
        assert_eq!(from_far.start, Start::Far, "the tracking test keeps the scene's test_start");
        assert!(
            report.pooled.tracking.mean_distance < from_far.pooled.tracking.mean_distance,
            "near {} against far {}",
            report.pooled.tracking.mean_distance,
            from_far.pooled.tracking.mean_distance
        );
    }
}
