//! The command lines of the distributed runtime: the actor, learner and discriminator processes
//! (each a thin wrapper over its crate's `service`), the router, the monitor, and `mag train`,
//! which supervises them all on one machine; and `drive`, a trained policy steering vehicles.

pub mod actor;
pub mod denials;
pub mod discriminator;
pub mod drive;
pub mod learner;
pub mod monitor;
pub mod net;
pub mod router;
pub mod train;
