//! Resolving `--policy` arguments to something that acts.

use std::path::Path;

use mag_protocol::snapshot::PolicySnapshot;
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_sim::config::SceneConfig;
use mag_sim::expert::Expert;
use mag_sim::policy::Policy;
use mag_sim::snapshot_policy::SnapshotPolicy;

/// `expert` (the built-in controller for the scene) or the path of a policy file.
pub fn resolve(spec: &str, scene: &SceneConfig) -> anyhow::Result<Box<dyn Policy>> {
    if spec == "expert" {
        return Ok(Box::new(Expert::new(scene)));
    }
    let path = Path::new(spec);
    if !path.exists() {
        anyhow::bail!("unknown policy '{spec}': give 'expert' or the path of a policy file");
    }
    let snapshot = PolicySnapshot::load(path)?;
    let name = path.file_name().map_or_else(|| spec.to_owned(), |n| n.to_string_lossy().into_owned());
    let policy = SnapshotPolicy::new(name, snapshot, AUV_OBS_DIM, AUV_ACT_DIM)
        .map_err(|e| anyhow::anyhow!("policy file {}: {e}", path.display()))?;
    Ok(Box::new(policy))
}
