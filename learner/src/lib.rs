//! Learners on burn 0.22 (Flex CPU backend): the PPO generator of the paper and SAC for the
//! comparison, with crash-safe checkpoints in the protocol's checkpoint format.
//!
//! The learners are driven by one training core, the [`trainer::Trainer`], which both ways of
//! training share: `mag learn` feeds it from environments in the same thread, the learner
//! service ([`service`], `mag learner`) from actors' chunks over Zenoh. Policies leave as
//! protocol [`mag_protocol::snapshot::PolicySnapshot`]s, which actors run without burn.

pub mod activations;
pub mod config;
pub mod error;
pub mod gae;
pub mod guarded_step;
pub mod lstm;
pub mod nets;
pub mod nonfinite;
pub mod normalizer;
pub mod ppo;
pub mod replay;
pub mod sac;
pub mod segment;
pub mod service;
pub mod state;
pub mod tensors;
pub mod trainer;
pub mod twin_q;
