//! A run's `summary.json`, the one file that says what a run did: written by `mag learn` and
//! `mag train`, read by the experiment's report, `mag bench runtime` and the tests.

use mag_learner::trainer::TrainingSummary;
use mag_protocol::books::BooksReport;
use mag_protocol::stats::{Spread, null_as_nan};
use mag_sim::eval::EvalReport;
use serde::{Deserialize, Serialize};

use crate::ledger::ReportCheck;
use crate::run_config::{Algorithm, RunConfig};

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunSummary {
    pub algorithm: Algorithm,
    pub scene: String,
    pub seed: u64,
    #[serde(flatten)]
    pub training: TrainingSummary,
    /// The final test of the trained policy; none when it was skipped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evaluation: Option<Evaluation>,
    /// The paper-style test of the trained policy (AUV scenes): ten 2000-step simulations
    /// started near the target, pooled.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_style: Option<Box<EvalReport>>,
    /// The best policy of the periodic evaluations (`[eval] every`), with the same final tests
    /// on the same seeds as the last policy's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best: Option<Box<BestPolicy>>,
    /// What the processes of a distributed run (`mag train`) did.
    #[serde(flatten)]
    pub runtime: Option<RuntimeReport>,
}

impl RunSummary {
    pub fn new(cfg: &RunConfig, training: TrainingSummary) -> Self {
        Self {
            algorithm: cfg.algorithm,
            scene: cfg.scene.clone(),
            seed: cfg.seed,
            training,
            evaluation: None,
            paper_style: None,
            best: None,
            runtime: None,
        }
    }

    /// The pooled tracking test, when the run had one.
    pub fn tracking(&self) -> Option<&EvalReport> {
        match &self.evaluation {
            Some(Evaluation::Tracking(r)) => Some(r),
            _ => None,
        }
    }
}

/// The final test: the Monte Carlo tracking test in AUV scenes, the returns of the
/// deterministic policy elsewhere (pendulum).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Evaluation {
    Tracking(Box<EvalReport>),
    Returns {
        episodes: usize,
        #[serde(rename = "return")]
        returns: Spread,
    },
}

/// One periodic evaluation of a run's policy (`[eval]`, `crate::validation`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Check {
    pub updates: u64,
    pub env_steps: u64,
    /// Higher is better: in AUV scenes minus the mean distance to the target over every step of
    /// the episodes (m, the tracking test's d, which a policy that loses the target after a
    /// capture pays for); elsewhere the mean return.
    pub score: f64,
    /// Fraction of episodes with a capture (AUV scenes; NaN elsewhere, null in JSON).
    #[serde(deserialize_with = "null_as_nan")]
    pub capture_rate: f64,
    /// Mean distance from each episode's first capture on (m; NaN without a capture).
    #[serde(deserialize_with = "null_as_nan")]
    pub after_capture_d: f64,
}

/// The policy kept as best by the periodic evaluations, and its final tests.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BestPolicy {
    /// The periodic evaluation that chose it.
    pub check: Check,
    pub evaluation: Evaluation,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_style: Option<EvalReport>,
}

impl BestPolicy {
    /// Its tracking test, in AUV scenes.
    pub fn tracking(&self) -> Option<&EvalReport> {
        match &self.evaluation {
            Evaluation::Tracking(r) => Some(r),
            Evaluation::Returns { .. } => None,
        }
    }
}

/// The processes of a `mag train` run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RuntimeReport {
    /// The learner's books of every published chunk; `balanced` here also means that every
    /// actor's report agrees with them (`actor_reports`).
    pub accounting: BooksReport,
    /// The actors' own reports compared with the books.
    #[serde(default)]
    pub actor_reports: ReportCheck,
    /// Actor processes.
    pub actors: u32,
    pub restarts: Restarts,
    /// Seconds from the first process's start to the last one's end.
    pub run_wall_time_s: f64,
    /// Ctrl-C or SIGTERM ended the run.
    pub interrupted: bool,
}

#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Restarts {
    pub learner: u32,
    pub discriminator: u32,
    pub actors: u32,
}

/// The expert's tracking test in an experiment (`expert/<scene>-seed<n>/summary.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExpertSummary {
    pub evaluation: EvalReport,
    /// The expert's paper-style test (summaries written before it existed have none).
    #[serde(default)]
    pub paper_style: Option<EvalReport>,
}

#[cfg(test)]
mod tests {
    use mag_protocol::books::{Accounting, BooksReport, Counts, Limits};

    use super::*;

    /// `runtime` is flattened into the document: a part that fails to read there is silently
    /// `None` (actor ids as map keys did).
    #[test]
    fn a_run_summary_reads_back_its_runtime_report_with_books_keyed_by_actor() {
        let mut books = Accounting::new(false, Limits::default());
        books.published_by_actor.entry(3).or_default().insert("00000000000000aa".into(), Counts::default());
        books.invalid_by_actor.entry(5).or_default().insert("non_finite".into(), Counts::default());
        let summary = RunSummary {
            algorithm: Algorithm::Mag,
            scene: "scene1".into(),
            seed: 1,
            training: serde_json::from_value(serde_json::json!({
                "env_steps": 100, "steps_target": 100, "finished": true, "updates": 1, "policy_version": 1,
                "episodes": 0, "training_reward": {"max": 0.0, "min": 0.0, "mean": 0.0, "var": 0.0},
                "training_capture_rate": 0.0, "wall_time_s": 1.0, "sps": 100.0
            }))
            .unwrap(),
            evaluation: None,
            paper_style: None,
            best: None,
            runtime: Some(RuntimeReport {
                accounting: BooksReport::of(&books),
                actor_reports: Default::default(),
                actors: 2,
                restarts: Restarts::default(),
                run_wall_time_s: 12.5,
                interrupted: false,
            }),
        };
        let text = serde_json::to_string(&summary).unwrap();
        let back: RunSummary = serde_json::from_str(&text).unwrap();
        let runtime = back.runtime.expect("the runtime report reads back");
        assert_eq!(runtime.run_wall_time_s, 12.5);
        assert!(runtime.accounting.accounting.published_by_actor.contains_key(&3));
        assert!(runtime.accounting.accounting.invalid_by_actor.contains_key(&5));
    }
}
