//! The distributed runtime: actor, learner and discriminator processes over Zenoh, the
//! router, the monitor, and `mag train`, which runs them all on one machine.

pub mod accounting;
pub mod actor;
pub mod discriminator;
pub mod learner;
pub mod monitor;
pub mod net;
pub mod router;
pub mod train;
