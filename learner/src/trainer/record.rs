//! What an update did, and the metrics files that hold one row per update: a trainer's
//! `metrics.csv` and a discriminator's `disc-metrics.csv`, with the same names as the JSON
//! metrics on Zenoh.

use std::fs::File;
use std::path::{Path, PathBuf};

use serde::ser::{Serialize, SerializeMap, Serializer};

/// One update (SAC: the updates of 1000 env steps) of a trainer.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateRecord {
    /// Env steps collected so far.
    pub env_steps: u64,
    pub updates: u64,
    pub policy_version: u64,
    /// Episodes finished in all.
    pub episodes: usize,
    /// Mean return and capture rate of the episodes finished since the previous record (NaN
    /// when none did).
    pub episodic_return: f64,
    pub capture_rate: f64,
    /// Env steps per second of this process's training so far.
    pub sps: f64,
    /// Seconds of training, over every start of the run.
    pub wall_time_s: f64,
    /// The learner's statistics (PPO: `approx_kl`, `clipfrac`, `explained_variance_<signal>`,
    /// ...; SAC: `q_loss`, ...), then `gail_reward_mean` when a rewarder scored the buffer.
    pub stats: Vec<(String, f64)>,
    /// The checkpoint cadence fell due with this update.
    pub checkpoint_due: bool,
}

impl UpdateRecord {
    /// The record as named columns, in the order of `metrics.csv`.
    pub fn fields(&self) -> Vec<(String, String)> {
        let mut f = vec![
            ("env_steps".to_string(), self.env_steps.to_string()),
            ("updates".into(), self.updates.to_string()),
            ("policy_version".into(), self.policy_version.to_string()),
            ("episodes".into(), self.episodes.to_string()),
            ("episodic_return".into(), self.episodic_return.to_string()),
            ("capture_rate".into(), self.capture_rate.to_string()),
            ("sps".into(), self.sps.to_string()),
            ("wall_time_s".into(), self.wall_time_s.to_string()),
        ];
        f.extend(self.stats.iter().map(|(k, v)| (k.clone(), v.to_string())));
        f
    }
}

/// The JSON form on Zenoh: the same names as the CSV columns (non-finite values as null).
impl Serialize for UpdateRecord {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(8 + self.stats.len()))?;
        m.serialize_entry("env_steps", &self.env_steps)?;
        m.serialize_entry("updates", &self.updates)?;
        m.serialize_entry("policy_version", &self.policy_version)?;
        m.serialize_entry("episodes", &self.episodes)?;
        m.serialize_entry("episodic_return", &self.episodic_return)?;
        m.serialize_entry("capture_rate", &self.capture_rate)?;
        m.serialize_entry("sps", &self.sps)?;
        m.serialize_entry("wall_time_s", &self.wall_time_s)?;
        for (k, v) in &self.stats {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// Why a metrics file cannot be written, with the file named.
#[derive(Debug, thiserror::Error)]
pub enum MetricsFileError {
    #[error("{}: {source}", path.display())]
    Csv { path: PathBuf, source: csv::Error },
    #[error("{}: the row has columns {found:?}, the file {expected:?}", path.display())]
    Columns { path: PathBuf, found: Vec<String>, expected: Vec<String> },
}

/// A metrics CSV file: the header from the first row's names, every later row with the same
/// columns. A resumed run appends below the rows its predecessor wrote.
pub struct MetricsCsv {
    path: PathBuf,
    writer: csv::Writer<File>,
    columns: Option<Vec<String>>,
}

impl MetricsCsv {
    /// Opens `path`: appends when `resume` and the file exists (its header is kept), else
    /// starts it anew.
    pub fn open(path: &Path, resume: bool) -> Result<Self, MetricsFileError> {
        let err = |source| MetricsFileError::Csv { path: path.to_owned(), source };
        let columns = if resume && path.exists() {
            let mut r = csv::Reader::from_path(path).map_err(err)?;
            Some(r.headers().map_err(err)?.iter().map(str::to_owned).collect::<Vec<_>>())
        } else {
            None
        };
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(columns.is_some())
            .write(true)
            .truncate(columns.is_none())
            .open(path)
            .map_err(|e| err(e.into()))?;
        Ok(Self { path: path.to_owned(), writer: csv::Writer::from_writer(file), columns })
    }

    /// Writes one row (and the header before the first), flushed so that a reader sees it.
    pub fn row(&mut self, fields: &[(String, String)]) -> Result<(), MetricsFileError> {
        let err = |source| MetricsFileError::Csv { path: self.path.clone(), source };
        let names: Vec<String> = fields.iter().map(|(k, _)| k.clone()).collect();
        match &self.columns {
            Some(c) if *c != names => {
                return Err(MetricsFileError::Columns {
                    path: self.path.clone(),
                    found: names,
                    expected: c.clone(),
                });
            }
            Some(_) => {}
            None => {
                self.writer.write_record(&names).map_err(err)?;
                self.columns = Some(names);
            }
        }
        self.writer.write_record(fields.iter().map(|(_, v)| v)).map_err(err)?;
        self.writer.flush().map_err(|e| err(e.into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(v: &str) -> Vec<(String, String)> {
        vec![("env_steps".into(), v.into()), ("approx_kl".into(), "0.5".into())]
    }

    #[test]
    fn a_resumed_file_keeps_its_header_and_refuses_other_columns() {
        let dir = std::env::temp_dir().join(format!("mag-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("metrics.csv");
        MetricsCsv::open(&path, false).unwrap().row(&row("1")).unwrap();
        let mut again = MetricsCsv::open(&path, true).unwrap();
        again.row(&row("2")).unwrap();
        let other = vec![("env_steps".to_string(), "3".to_string())];
        let e = again.row(&other).unwrap_err().to_string();
        assert!(e.contains("metrics.csv") && e.contains("approx_kl"), "{e}");
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text, "env_steps,approx_kl\n1,0.5\n2,0.5\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
