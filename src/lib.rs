//! The library under the `mag` command line: every subcommand's arguments and what it does, and
//! the types of a run's artifacts, so that tests and other programs read them as types.
//!
//! Layers, each using only those above it:
//! - a run's inputs and artifacts: [`run_config`], [`summary`] (`summary.json`), [`ledger`] (the
//!   actors' reports against the learner's books), [`trace`] (`trace.csv`);
//! - shared pieces: [`policy`] (a policy named on the command line), [`demo`] (demonstrations),
//!   [`plot`], [`table`], [`progress`];
//! - the drivers of a run: [`run_end`] (its start and end, for both), [`sync_run`] and [`learn`]
//!   (`mag learn`, in one process, with [`validation`], its periodic evaluations), [`runtime`]
//!   (the processes and `mag train`, their supervisor);
//! - what builds on runs: [`experiment`] (the paper's suites and report), [`eval`],
//!   [`scene_sweep`], [`inspect`], [`certs`], [`bench`].

pub mod bench;
pub mod certs;
pub mod config_doc;
pub mod demo;
pub mod eval;
pub mod experiment;
pub mod inspect;
pub mod learn;
pub mod ledger;
pub mod onnx;
pub mod plot;
pub mod policy;
pub mod progress;
pub mod run_config;
pub mod run_end;
pub mod runtime;
pub mod scene_sweep;
pub mod setting;
pub mod summary;
pub mod sync_run;
pub mod table;
pub mod trace;
pub mod validation;
