//! A run's `summary.json`, the one file that says what a run did: written by `mag learn` and
//! `mag train`, read by the experiment's report, `mag bench runtime` and the tests.

use mag_actor::eval::EvalReport;
use mag_learner::service::accounting::BooksReport;
use mag_learner::trainer::TrainingSummary;
use mag_protocol::stats::Spread;
use serde::{Deserialize, Serialize};

use crate::run_config::{Algorithm, RunConfig};
use crate::runtime::ledger::ReportCheck;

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
}
