//! What an update did, and the metrics files that hold one row per update: a trainer's
//! `metrics.csv` and a discriminator's `disc-metrics.csv`, with the same names as the JSON
//! metrics on Zenoh, and beside each its TensorBoard event files.

use std::fs::File;
use std::path::{Path, PathBuf};

use serde::ser::{Serialize, SerializeMap, Serializer};

use super::events::EventFile;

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
    /// The column of [`UpdateRecord::values`] that TensorBoard draws the others over.
    pub const STEP: &str = "env_steps";

    /// The record as named values, in the order of `metrics.csv`.
    pub fn values(&self) -> Vec<(String, f64)> {
        let mut v = vec![
            (Self::STEP.to_string(), self.env_steps as f64),
            ("updates".into(), self.updates as f64),
            ("policy_version".into(), self.policy_version as f64),
            ("episodes".into(), self.episodes as f64),
            ("episodic_return".into(), self.episodic_return),
            ("capture_rate".into(), self.capture_rate),
            ("sps".into(), self.sps),
            ("wall_time_s".into(), self.wall_time_s),
        ];
        v.extend(self.stats.iter().cloned());
        v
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
    #[error("TensorBoard events: {0}")]
    Events(#[from] std::io::Error),
    #[error("{}: no column '{step}', the step of its rows", path.display())]
    NoStep { path: PathBuf, step: String },
}

/// Where one process's metrics go: a row of its CSV and the same values as TensorBoard scalars
/// (every column but the step, under the column's name), at the step the column `step` holds.
pub struct MetricsLog {
    csv: MetricsCsv,
    events: EventFile,
    step: &'static str,
}

impl MetricsLog {
    /// Opens the CSV at `csv` and a new event file in `tb`, named `name`. A log resumed from a
    /// checkpoint taken at step `resumed_at` keeps in both only what was written up to it: the
    /// run does the later updates again.
    pub fn open(
        csv: &Path,
        tb: &Path,
        name: &str,
        step: &'static str,
        resumed_at: Option<u64>,
    ) -> Result<Self, MetricsFileError> {
        let csv = MetricsCsv::open(csv, step, resumed_at)?;
        let events = EventFile::create(tb, name, resumed_at)?;
        Ok(Self { csv, events, step })
    }

    pub fn write(&mut self, values: &[(String, f64)]) -> Result<(), MetricsFileError> {
        let fields: Vec<(String, String)> = values.iter().map(|(k, v)| (k.clone(), v.to_string())).collect();
        self.csv.row(&fields)?;
        let Some(&(_, step)) = values.iter().find(|(k, _)| k == self.step) else {
            return Err(MetricsFileError::NoStep { path: self.csv.path.clone(), step: self.step.to_owned() });
        };
        let rest: Vec<(String, f64)> = values.iter().filter(|(k, _)| k != self.step).cloned().collect();
        self.events.scalars(step as u64, &rest)?;
        Ok(())
    }
}

/// A metrics CSV file: the header from the first row's names, every later row with the same
/// columns. A resumed run appends below the rows its predecessor wrote.
struct MetricsCsv {
    path: PathBuf,
    writer: csv::Writer<File>,
    columns: Option<Vec<String>>,
}

impl MetricsCsv {
    /// Opens `path`. A run resumed from a checkpoint taken at `step` = `resumed_at` keeps the
    /// header and the rows up to that step and appends below them: the rows a killed
    /// predecessor wrote after its checkpoint are of updates the run does again. Otherwise the
    /// file starts anew.
    fn open(path: &Path, step: &str, resumed_at: Option<u64>) -> Result<Self, MetricsFileError> {
        let err = |source| MetricsFileError::Csv { path: path.to_owned(), source };
        let columns = match resumed_at {
            Some(at) if path.exists() => Some(Self::keep_until(path, step, at)?),
            _ => None,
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

    /// Rewrites `path` (whole or not at all) without its rows past step `at`; returns its header.
    fn keep_until(path: &Path, step: &str, at: u64) -> Result<Vec<String>, MetricsFileError> {
        let err = |source| MetricsFileError::Csv { path: path.to_owned(), source };
        let mut r = csv::Reader::from_path(path).map_err(err)?;
        let header = r.headers().map_err(err)?.clone();
        let Some(k) = header.iter().position(|h| h == step) else {
            return Err(MetricsFileError::NoStep { path: path.to_owned(), step: step.to_owned() });
        };
        let mut kept = csv::Writer::from_writer(Vec::new());
        kept.write_record(&header).map_err(err)?;
        let mut dropped = 0usize;
        for row in r.records() {
            let row = row.map_err(err)?;
            // Steps are integers written as f64; one that does not parse is kept.
            if row.get(k).and_then(|v| v.parse::<f64>().ok()).is_some_and(|v| v > at as f64) {
                dropped += 1;
            } else {
                kept.write_record(&row).map_err(err)?;
            }
        }
        if dropped > 0 {
            let bytes = kept.into_inner().map_err(|e| err(e.into_error().into()))?;
            mag_protocol::atomic_file::write(path, &bytes).map_err(|e| err(e.into()))?;
        }
        Ok(header.iter().map(str::to_owned).collect())
    }

    /// Writes one row (and the header before the first), flushed so that a reader sees it.
    fn row(&mut self, fields: &[(String, String)]) -> Result<(), MetricsFileError> {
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

    fn row(step: f64) -> Vec<(String, f64)> {
        vec![("env_steps".into(), step), ("approx_kl".into(), 0.5)]
    }

    #[test]
    fn a_resumed_log_keeps_the_rows_up_to_its_checkpoint_and_refuses_other_columns() {
        let dir = std::env::temp_dir().join(format!("mag-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (path, tb) = (dir.join("metrics.csv"), dir.join("tb"));
        let mut first = MetricsLog::open(&path, &tb, "t", "env_steps", None).unwrap();
        for step in [1.0, 2.0, 3.0] {
            first.write(&row(step)).unwrap();
        }
        // Killed after step 3, resumed from the checkpoint of step 2: step 3 is done again.
        let mut again = MetricsLog::open(&path, &tb, "t", "env_steps", Some(2)).unwrap();
        again.write(&row(3.0)).unwrap();
        let other = vec![("env_steps".to_string(), 4.0)];
        let e = again.write(&other).unwrap_err().to_string();
        assert!(e.contains("metrics.csv") && e.contains("approx_kl"), "{e}");
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text, "env_steps,approx_kl\n1,0.5\n2,0.5\n3,0.5\n");
        let e = MetricsLog::open(&path, &tb, "t", "scored_steps", Some(1)).err().unwrap().to_string();
        assert!(e.contains("no column 'scored_steps'"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
