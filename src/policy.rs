//! Resolving `--policy` arguments to something that acts.

use anyhow::bail;
use mag_actor::config::SceneConfig;
use mag_actor::expert::{Expert, ExpertConfig};
use mag_actor::policy::Policy;

/// `expert`, the built-in controller for the scene.
pub fn resolve(spec: &str, scene: &SceneConfig) -> anyhow::Result<Box<dyn Policy>> {
    match spec {
        "expert" => Ok(Box::new(Expert::new(scene, ExpertConfig::default()))),
        other => bail!("unknown policy '{other}': this build knows 'expert'"),
    }
}
