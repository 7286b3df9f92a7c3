//! The learners' error type.
//!
//! Policy: a bad input batch is an error to the caller, who drops it and goes on; a non-finite
//! loss or gradient skips that one optimiser step and is counted, and only `max_nonfinite` of
//! them in a row stop the learner ([`LearnerError::NonFinite`]); weights that are not finite
//! are never exported or saved ([`LearnerError::NonFiniteWeights`]). Checkpoint problems name the
//! file and what does not fit.

use mag_protocol::checkpoint::CheckpointError;

use crate::config::InvalidConfig;

#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    #[error("config: {0}")]
    Config(#[from] InvalidConfig),
    #[error("{what}: {found} values where {expected} were expected")]
    Shape { what: &'static str, found: usize, expected: usize },
    #[error("{0} non-finite losses or gradients in a row: stopping (see learning rate and inputs)")]
    NonFinite(u32),
    #[error("the network weights are not finite; they are neither exported nor saved")]
    NonFiniteWeights,
    #[error("bc_strength is {0} but the learner was given no demonstrations")]
    NoDemonstrations(f64),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}
