//! The contract between mag processes.
//!
//! Everything that two processes must agree on lives here: the observation and action spaces
//! ([`spaces`]) and the demonstration file format ([`demo`]). Later layers (messages, codec,
//! transport, policy snapshot) are added beside them; nothing here depends on a simulator or on a
//! tensor library.

pub mod demo;
pub mod hash;
pub mod spaces;
