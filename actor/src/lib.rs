//! The actor side of mag: the AUV tracking simulator of the paper (section 2 and 4.1), the
//! expert that demonstrates the task, rollouts, and the Monte Carlo tracking evaluation.
//!
//! Nothing here depends on a tensor library: a policy is anything that implements
//! [`policy::Policy`]. The actor process ([`service`]) runs environments with the learner's
//! policy snapshot and publishes their experience over Zenoh.

pub mod actuator;
pub mod auv_env;
pub mod config;
pub mod current;
pub mod env;
pub mod eval;
pub mod expert;
pub mod geometry;
pub mod pendulum;
pub mod policy;
pub mod rollout;
pub mod scene;
pub mod sensor;
pub mod service;
pub mod snapshot_policy;
pub mod target;
pub mod vehicle;
