//! Expert samples for the discriminator, read from `mag demo` files and checked against the run.

use std::path::{Path, PathBuf};

use crate::demo::{DemoError, DemoProblem, Demonstrations};

/// Why demonstrations cannot be used, with the file named.
#[derive(Debug, thiserror::Error)]
pub enum ExpertError {
    #[error(transparent)]
    Read(#[from] DemoError),
    #[error("demonstration file {}: {problem} (record demonstrations for this run's scene with `mag demo`)", path.display())]
    Mismatch { path: PathBuf, problem: DemoProblem },
    #[error("no demonstration files given")]
    None,
}

/// Every expert step of one or more files, in flat arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpertSet {
    pub obs_dim: usize,
    pub act_dim: usize,
    /// `len * obs_dim` observations.
    pub obs: Vec<f32>,
    /// `len * act_dim` actions.
    pub actions: Vec<f32>,
}

impl ExpertSet {
    pub fn len(&self) -> usize {
        self.obs.len() / self.obs_dim
    }

    pub fn is_empty(&self) -> bool {
        self.obs.is_empty()
    }

    /// Reads `paths`, refusing any file recorded for another observation or action size or
    /// scene config (the most common reason GAIL "does not help").
    pub fn load(
        paths: &[PathBuf],
        obs_dim: usize,
        act_dim: usize,
        scene_hash: u64,
    ) -> Result<Self, ExpertError> {
        if paths.is_empty() {
            return Err(ExpertError::None);
        }
        let mut set = Self { obs_dim, act_dim, obs: Vec::new(), actions: Vec::new() };
        for path in paths {
            let demos = Demonstrations::read(path)?;
            set.add(path, &demos, scene_hash)?;
        }
        Ok(set)
    }

    /// Adds one file's steps after checking that they fit.
    pub fn add(&mut self, path: &Path, demos: &Demonstrations, scene_hash: u64) -> Result<(), ExpertError> {
        demos
            .check_matches(self.obs_dim, self.act_dim, scene_hash)
            .map_err(|problem| ExpertError::Mismatch { path: path.to_owned(), problem })?;
        self.obs.extend_from_slice(&demos.observations);
        self.actions.extend_from_slice(&demos.actions);
        Ok(())
    }
}
