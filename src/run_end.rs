//! The two ends of every run, whichever driver trains it (`mag learn` in one process, `mag
//! train` over processes): at the start the run folder with its resolved `config.toml`, at the
//! end the trained policy's final test and `summary.json`.

use anyhow::Context;
use mag_protocol::run_dir::{self, RunDir};
use mag_protocol::snapshot::PolicySnapshot;
use mag_protocol::stats::Spread;
use mag_sim::eval::{EvalReport, EvalSettings, Trace, evaluate, paper_style};
use mag_sim::pendulum::Pendulum;
use mag_sim::scene::Scene;
use mag_sim::snapshot_policy::deterministic_returns;

use crate::run_config::RunConfig;
use crate::summary::{BestPolicy, Check, Evaluation, RunSummary};

/// The final test of a run's policy: `episodes` episodes of `steps` steps (AUV scenes; Pendulum
/// runs its own episode length) from the run's evaluation seed (`mag_protocol::seeds::evaluation`).
#[derive(Debug, Clone, Copy)]
pub struct FinalTest {
    pub episodes: u32,
    pub steps: u32,
}

/// Creates the run folder and writes the resolved config into it as `config.toml`.
pub fn begin(run_dir: &RunDir, cfg: &RunConfig) -> anyhow::Result<()> {
    run_dir.create()?;
    std::fs::write(run_dir.config(), cfg.to_toml())
        .with_context(|| format!("writing {}", run_dir.config().display()))
}

/// Tests the trained policy (when `test` gives one), records the results in `summary` and
/// writes it as `summary.json`. Returns the summary and, after an AUV test, its first episode's
/// trace.
pub fn conclude(
    run_dir: &RunDir,
    cfg: &RunConfig,
    scene: &Scene,
    mut summary: RunSummary,
    test: Option<(FinalTest, PolicySnapshot)>,
) -> anyhow::Result<(RunSummary, Option<Trace>)> {
    let seed = mag_protocol::seeds::evaluation(cfg.seed);
    let mut trace = None;
    if let Some((t, policy)) = test {
        let tests = test_policy(scene, policy, t, seed)?;
        summary.evaluation = Some(tests.evaluation);
        summary.paper_style = tests.paper_style.map(Box::new);
        trace = tests.first;
        if let Some(best) = best_of(run_dir, cfg)? {
            tracing::info!("the best policy of the periodic evaluations (update {}):", best.0.updates);
            let tests = test_policy(scene, best.1, t, seed)?;
            summary.best = Some(Box::new(BestPolicy {
                check: best.0,
                evaluation: tests.evaluation,
                paper_style: tests.paper_style,
            }));
        }
    }
    run_dir::write_json(&run_dir.summary(), &summary)?;
    Ok((summary, trace))
}

/// The best policy of the periodic evaluations and their row that chose it, when the run had
/// them.
fn best_of(run_dir: &RunDir, cfg: &RunConfig) -> anyhow::Result<Option<(Check, PolicySnapshot)>> {
    let (file, rows) = (run_dir.best_policy(), run_dir.validation());
    if cfg.eval.every == 0 || !file.exists() || !rows.exists() {
        return Ok(None);
    }
    let Some(row) = crate::validation::read(&rows)?.into_iter().rfind(|r| r.best == 1) else {
        return Ok(None);
    };
    Ok(Some((row.check(), PolicySnapshot::load(&file)?)))
}

/// A policy's final tests: in AUV scenes the tracking test, the paper-style test and the first
/// tracking episode's trace; in Pendulum the deterministic returns.
struct PolicyTests {
    evaluation: Evaluation,
    paper_style: Option<EvalReport>,
    first: Option<Trace>,
}

fn test_policy(
    scene: &Scene,
    policy: PolicySnapshot,
    t: FinalTest,
    seed: u64,
) -> anyhow::Result<PolicyTests> {
    Ok(match scene {
        Scene::Auv(_) => {
            let tests = auv_tests(scene, policy, t.episodes, t.steps, seed)?;
            PolicyTests {
                evaluation: Evaluation::Tracking(Box::new(tests.tracking)),
                paper_style: Some(tests.paper_style),
                first: Some(tests.first),
            }
        }
        Scene::Pendulum(pc) => {
            let returns = deterministic_returns(&policy, Pendulum::new(pc.clone()), t.episodes, seed)?;
            let s = Spread::of(returns.iter().copied());
            println!("evaluation: mean return {:.1} over {} episodes", s.mean, returns.len());
            PolicyTests {
                evaluation: Evaluation::Returns { episodes: returns.len(), returns: s },
                paper_style: None,
                first: None,
            }
        }
    })
}

/// The tests of a trained policy in an AUV scene.
struct AuvTests {
    /// The Monte Carlo tracking test, from the scene's own starts.
    tracking: EvalReport,
    /// The paper-style test: ten 2000-step simulations started near the target.
    paper_style: EvalReport,
    /// The first episode of the tracking test, step by step.
    first: Trace,
}

/// Runs the Monte Carlo tracking test and the paper-style test of a trained policy at the end
/// of a run, both from `seed`, and logs a line for each.
fn auv_tests(
    scene: &Scene,
    snapshot: mag_protocol::snapshot::PolicySnapshot,
    episodes: u32,
    steps: u32,
    seed: u64,
) -> anyhow::Result<AuvTests> {
    use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
    let cfg = scene.auv()?;
    let mut policy = mag_sim::snapshot_policy::SnapshotPolicy::new(
        "policy.magpol".into(),
        snapshot,
        AUV_OBS_DIM,
        AUV_ACT_DIM,
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (tracking, mut traces) =
        evaluate(cfg, scene.config_hash(), &mut policy, None, EvalSettings { episodes, steps, seed })?;
    let t = &tracking.pooled.tracking;
    let after = tracking.pooled.after_capture.as_ref();
    tracing::info!(
        "evaluation: d {:.3} m, Var_d {:.3}, collisions {}, capture rate {:.2}, d after capture {}",
        t.mean_distance,
        t.var_distance,
        t.collisions,
        tracking.pooled.capture_rate,
        after.map_or("-".into(), |a| format!("{:.3} m", a.mean_distance))
    );
    let (paper_style, _) = paper_style(cfg, scene.config_hash(), &mut policy, seed)?;
    let p = &paper_style.pooled.tracking;
    tracing::info!("paper-style test: d {:.3} m, Var_d {:.3}", p.mean_distance, p.var_distance);
    Ok(AuvTests { tracking, paper_style, first: traces.swap_remove(0) })
}
