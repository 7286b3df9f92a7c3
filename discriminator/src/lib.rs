//! The GAIL discriminator of the paper (eq. 8) on burn 0.22: it learns to tell expert
//! state(-action) samples from the policy's, and its output becomes the imitation reward
//! (eq. 10). It reuses the learner's network blocks and checkpoint encoding, and gives the
//! trainer its rewards two ways: in the trainer's own process ([`local`]) or as the
//! discriminator service over Zenoh ([`service`], `mag discriminator`).

pub mod config;
pub mod gail;
pub mod local;
pub mod record;
pub mod service;
