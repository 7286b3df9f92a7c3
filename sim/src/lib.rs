//! The simulator of mag: the AUV tracking task of the paper (section 2 and 4.1), Gymnasium's
//! Pendulum-v1 behind the same [`env::Env`] trait, the expert that demonstrates the task,
//! rollouts, and the Monte Carlo tracking evaluation.
//!
//! Nothing here depends on a tensor library, on Zenoh or on an async runtime: a policy is
//! anything that implements [`policy::Policy`], and the learner's policy files run through the
//! protocol's pure-Rust forward pass ([`snapshot_policy`]).

pub mod acting;
pub mod actuator;
pub mod auv_env;
pub mod config;
pub mod current;
pub mod env;
pub mod eval;
pub mod expert;
pub mod geometry;
pub mod pendulum;
pub mod point_goal;
pub mod policy;
pub mod rollout;
pub mod scene;
pub mod sensor;
pub mod snapshot_policy;
pub mod target;
pub mod vehicle;
