//! The GAIL discriminator of the paper (eq. 8) on burn 0.22: it learns to tell expert
//! state(-action) samples from the policy's, and its output becomes the imitation reward
//! (eq. 10). A library with the service logic (score a batch, then train on it) that the
//! runtime puts behind Zenoh; it reuses the learner's network blocks and checkpoint encoding.

pub mod config;
pub mod expert;
pub mod gail;
