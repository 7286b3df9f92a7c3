//! The actor process (`mag actor`): simulated environments ([`mag_sim`]) acting with the
//! learner's policy snapshot and publishing their experience over Zenoh ([`service`]).

pub mod service;
