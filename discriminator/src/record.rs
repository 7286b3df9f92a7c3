//! A discriminator's training pass as a row of `disc-metrics.csv` and as its JSON metrics on
//! Zenoh, under the same names, whether it runs in the trainer's process or as the service.

use serde::ser::{Serialize, SerializeMap, Serializer};

use crate::gail::{DiscCounters, DiscStats};

#[derive(Debug, Clone, PartialEq)]
pub struct DiscRecord {
    pub counters: DiscCounters,
    pub stats: DiscStats,
}

impl DiscRecord {
    /// The column of [`DiscRecord::values`] that TensorBoard draws the others over.
    pub const STEP: &str = "scored_steps";

    /// The record as named values, in the order of `disc-metrics.csv`; `scored_steps` counts
    /// the policy steps scored over the run.
    pub fn values(&self) -> Vec<(String, f64)> {
        let mut v = vec![
            ("version".to_string(), self.counters.version as f64),
            ("updates".into(), self.counters.updates as f64),
            (Self::STEP.into(), self.counters.policy_steps as f64),
        ];
        v.extend(self.stats.metrics());
        v.push(("nonfinite_skipped".into(), f64::from(self.stats.nonfinite_skipped)));
        v
    }
}

impl Serialize for DiscRecord {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let values = self.values();
        let mut m = s.serialize_map(Some(values.len() + 1))?;
        m.serialize_entry("role", "discriminator")?;
        for (k, v) in &values {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}
