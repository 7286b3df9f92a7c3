//! The run folder: every file a run writes, named in one place. The learner, the discriminator,
//! `mag train`, `mag learn` and the experiment all find a run's files through [`RunDir`].
//!
//! ```text
//! <run>/config.toml           the resolved run config
//! <run>/expert.magdemo        demonstrations recorded for the run (when it names none)
//! <run>/metrics.csv           the trainer: one row per update (SAC: per 1000 env steps)
//! <run>/disc-metrics.csv      the discriminator: one row per training pass
//! <run>/tb/<process>/         TensorBoard event files of the same metrics (learner, discriminator)
//! <run>/checkpoints/          the trainer's checkpoints (newest two)
//! <run>/disc-checkpoints/     the discriminator service's checkpoints
//! <run>/policy.magpol         the final policy
//! <run>/policy-best.magpol    the policy that did best in the periodic evaluations (`[eval]`)
//! <run>/validation.csv        the periodic evaluations, a row each
//! <run>/learner-summary.json  the learner process's summary (`mag train` merges it)
//! <run>/accounting.json       the learner's books of every published chunk
//! <run>/actors/actor-<i>.json each actor's own count of what it published
//! <run>/logs/<process>.log    each process's log under `mag train`
//! <run>/summary.json          the run's summary; its presence marks a finished run
//! <run>/trace.csv             the first tracking-test episode, step by step
//! ```

use std::path::{Path, PathBuf};

use crate::checkpoint::{CheckpointDir, CheckpointKind};

/// Checkpoints kept in each checkpoint folder: the newest and one to fall back to.
pub const KEEP_CHECKPOINTS: usize = 2;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Creates the folder (and its parents); the error names it.
    pub fn create(&self) -> std::io::Result<()> {
        std::fs::create_dir_all(&self.root).map_err(|e| named(&self.root, e))
    }

    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    pub fn demonstrations(&self) -> PathBuf {
        self.root.join("expert.magdemo")
    }

    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.csv")
    }

    pub fn disc_metrics(&self) -> PathBuf {
        self.root.join("disc-metrics.csv")
    }

    /// The TensorBoard event files of `process` (`learner` or `discriminator`).
    pub fn tensorboard(&self, process: &str) -> PathBuf {
        self.root.join("tb").join(process)
    }

    /// The trainer's checkpoints of `kind`.
    pub fn checkpoints(&self, kind: CheckpointKind) -> CheckpointDir {
        CheckpointDir::new(self.root.join("checkpoints"), kind, KEEP_CHECKPOINTS)
    }

    /// The discriminator service's own checkpoints.
    pub fn disc_checkpoints(&self) -> CheckpointDir {
        CheckpointDir::new(
            self.root.join("disc-checkpoints"),
            CheckpointKind::Discriminator,
            KEEP_CHECKPOINTS,
        )
    }

    pub fn policy(&self) -> PathBuf {
        self.root.join("policy.magpol")
    }

    /// The policy of the update that did best in the periodic evaluations (`[eval] every`).
    pub fn best_policy(&self) -> PathBuf {
        self.root.join("policy-best.magpol")
    }

    /// Every periodic evaluation, a row each.
    pub fn validation(&self) -> PathBuf {
        self.root.join("validation.csv")
    }

    pub fn learner_summary(&self) -> PathBuf {
        self.root.join("learner-summary.json")
    }

    pub fn accounting(&self) -> PathBuf {
        self.root.join("accounting.json")
    }

    /// The actor incarnations whose hello the learner accepted or refused (a restarted learner
    /// reads its predecessor's: actors do not greet again).
    pub fn admissions(&self) -> PathBuf {
        self.root.join("admissions.json")
    }

    pub fn actors(&self) -> PathBuf {
        self.root.join("actors")
    }

    pub fn actor_report(&self, id: u32) -> PathBuf {
        self.actors().join(format!("actor-{id}.json"))
    }

    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }

    pub fn log(&self, process: &str) -> PathBuf {
        self.logs().join(format!("{process}.log"))
    }

    pub fn summary(&self) -> PathBuf {
        self.root.join("summary.json")
    }

    pub fn trace(&self) -> PathBuf {
        self.root.join("trace.csv")
    }
}

/// An I/O error with the path it happened on.
pub fn named(path: &Path, e: std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// Writes `value` as pretty JSON to `path`, whole or not at all.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_vec_pretty(value).map_err(std::io::Error::other)?;
    crate::atomic_file::write(path, &text).map_err(|e| named(path, e))
}

/// Reads the JSON artifact at `path` into `T`; the error names the file and what did not fit.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> std::io::Result<T> {
    let text = std::fs::read(path).map_err(|e| named(path, e))?;
    serde_json::from_slice(&text)
        .map_err(|e| named(path, std::io::Error::new(std::io::ErrorKind::InvalidData, e)))
}
