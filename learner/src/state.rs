//! Encoding learner state into checkpoint sections: burn records for networks and optimisers,
//! bincode for the rest, and the checks that a checkpoint fits the run resuming from it.

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use mag_protocol::checkpoint::CheckpointError;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::LearnerError;

fn section_error(section: &str, problem: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Section { section: section.to_owned(), problem: problem.to_string() }
}

/// A module's weights as burnpack bytes.
pub fn module_bytes<M: Module>(m: M) -> Result<Vec<u8>, LearnerError> {
    let bytes = m.into_record().into_bytes().map_err(|e| section_error("model", e))?;
    Ok(bytes.to_vec())
}

/// Loads weights into `template`, which must have the same architecture.
pub fn load_module<M: Module>(template: M, bytes: &[u8]) -> Result<M, LearnerError> {
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| section_error("model", e))?;
    template.try_load_record(record).map_err(|e| LearnerError::Checkpoint(section_error("model", e)))
}

pub fn optimizer_bytes(o: &ModuleOptimizer) -> Result<Vec<u8>, LearnerError> {
    Ok(o.into_bytes().map_err(|e| section_error("optimizer", e))?.to_vec())
}

pub fn load_optimizer(template: ModuleOptimizer, bytes: &[u8]) -> Result<ModuleOptimizer, LearnerError> {
    template
        .from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| section_error("optimizer", e).into())
}

pub fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    bincode::serde::encode_to_vec(value, bincode::config::standard()).expect("learner state encodes")
}

pub fn decode<T: DeserializeOwned>(bytes: &[u8], section: &str) -> Result<T, LearnerError> {
    let (v, _) = bincode::serde::decode_from_slice(bytes, bincode::config::standard())
        .map_err(|e| section_error(section, e))?;
    Ok(v)
}

/// The config a checkpoint was written with.
pub fn saved_config<T: DeserializeOwned>(
    ck: &mag_protocol::checkpoint::Checkpoint,
) -> Result<T, LearnerError> {
    toml::from_str(&ck.config).map_err(|e| section_error("config", e).into())
}

/// An error naming both values unless the checkpoint's `saved` equals the run's `wanted`.
pub fn same<T: PartialEq + std::fmt::Display>(what: &str, saved: T, wanted: T) -> Result<(), LearnerError> {
    if saved == wanted {
        Ok(())
    } else {
        Err(CheckpointError::Mismatch(format!(
            "{what} is {saved} in the checkpoint and {wanted} in this run"
        ))
        .into())
    }
}
