//! What a trainer reports at the end of a run: the training part of a run's `summary.json`
//! (and the learner process's `learner-summary.json`).

use mag_protocol::stats::Spread;
use serde::{Deserialize, Serialize};

/// Flattened into a run's summary, so unknown fields are the summary's own, not refused here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// Env steps collected (the last PPO buffer, if partial, is collected but not trained on).
    pub env_steps: u64,
    /// The run's step count.
    pub steps_target: u64,
    /// The run reached its step count (false: it was stopped before).
    pub finished: bool,
    pub updates: u64,
    pub policy_version: u64,
    /// Training episodes finished.
    pub episodes: usize,
    /// Spread of the training episodes' returns (Table 1).
    pub training_reward: Spread,
    /// Fraction of training episodes that ended in a capture.
    pub training_capture_rate: f64,
    /// Seconds of training, over every start of the run.
    pub wall_time_s: f64,
    /// Env steps per second of the last start.
    pub sps: f64,
}
