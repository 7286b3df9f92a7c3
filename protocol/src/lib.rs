//! The contract between mag processes.
//!
//! Everything two processes must agree on lives here: the observation and action spaces
//! ([`spaces`]), demonstration files ([`demo`]), key expressions ([`keys`]), messages
//! ([`message`]) in their envelope ([`codec`]), the policy snapshot with the forward pass every
//! process computes identically ([`snapshot`]) and the exploration noise environments act with
//! ([`exploration`]), the Zenoh transport ([`transport`]) and the
//! handshake a joining process makes ([`handshake`]). Nothing
//! here depends on a simulator or on a tensor library. The [`checkpoint`] container is shared by
//! the processes that train; the run folder's files are named in [`run_dir`], the seeds a run
//! derives in [`seeds`], a secure run's certificates, passwords and access rules in [`secure`].

pub mod atomic_file;
pub mod books;
pub mod checkpoint;
pub mod codec;
pub mod demo;
pub mod expert;
pub mod exploration;
pub mod floats;
#[cfg(feature = "transport")]
pub mod handshake;
pub mod hash;
pub mod keys;
pub mod message;
pub mod run_dir;
#[cfg(feature = "transport")]
pub mod secure;
pub mod seeds;
pub mod snapshot;
pub mod spaces;
pub mod stats;
#[cfg(feature = "transport")]
pub mod transport;
pub mod vehicle;
