//! TensorBoard event files: the scalars of every metrics row, so that `tensorboard --logdir`
//! on a run folder (or on a folder of runs) plots them without conversion.
//!
//! The format is TensorFlow's: a file of TFRecords (little-endian u64 length, masked CRC-32C
//! of the length, the bytes, masked CRC-32C of the bytes), each holding one `Event` protocol
//! buffer. The first event names the file version; a resumed writer then logs a session start
//! just past its checkpoint's step, which tells TensorBoard to drop the points a killed
//! predecessor wrote after that checkpoint (those steps are trained again).

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;

/// `tensorflow.Event`, with the fields this writer sets.
#[derive(Clone, PartialEq, prost::Message)]
struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    wall_time: f64,
    #[prost(int64, tag = "2")]
    step: i64,
    #[prost(string, optional, tag = "3")]
    file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    summary: Option<Summary>,
    #[prost(message, optional, tag = "7")]
    session_log: Option<SessionLog>,
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, prost::Message)]
struct Summary {
    #[prost(message, repeated, tag = "1")]
    value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value` holding a scalar.
#[derive(Clone, PartialEq, prost::Message)]
struct SummaryValue {
    #[prost(string, tag = "1")]
    tag: String,
    #[prost(float, optional, tag = "2")]
    simple_value: Option<f32>,
}

/// `tensorflow.SessionLog`.
#[derive(Clone, PartialEq, prost::Message)]
struct SessionLog {
    /// 1 is `START`.
    #[prost(int32, tag = "1")]
    status: i32,
}

const SESSION_START: i32 = 1;

/// The CRC TFRecord stores: CRC-32C rotated and offset, so that a CRC of data holding CRCs
/// stays well distributed.
fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One TFRecord around `data`.
fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

fn now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// One event file, new for each process that writes to the folder.
pub struct EventFile {
    path: PathBuf,
    file: File,
}

impl EventFile {
    /// Creates `events.out.tfevents.<unix seconds>.<microseconds>.<name>.<pid>` in `dir` (and
    /// `dir`), with a `.<n>` suffix if that name is taken. A writer
    /// resumed from a checkpoint taken at step `resumed_at` logs a session start just after it:
    /// TensorBoard keeps the points before a session start's step and drops the later ones.
    pub fn create(dir: &Path, name: &str, resumed_at: Option<u64>) -> std::io::Result<Self> {
        let named = |e| mag_protocol::run_dir::named(dir, e);
        std::fs::create_dir_all(dir).map_err(named)?;
        // TensorBoard reads a folder's files in name order: the time to the microsecond keeps a
        // restarted process's file (and its session start) after its predecessor's.
        let t = now();
        let base = format!(
            "events.out.tfevents.{:010}.{:06}.{name}.{}",
            t as u64,
            (t.fract() * 1e6) as u64,
            std::process::id()
        );
        // A process restarted within the same second under the same pid (pid 1 in a container)
        // gets a file of its own, never its predecessor's truncated.
        let mut n = 0;
        let (path, file) = loop {
            let path = dir.join(if n == 0 { base.clone() } else { format!("{base}.{n}") });
            match File::options().write(true).create_new(true).open(&path) {
                Ok(f) => break (path, f),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && n < 1000 => n += 1,
                Err(e) => return Err(mag_protocol::run_dir::named(&path, e)),
            }
        };
        let mut w = Self { path, file };
        w.event(&Event {
            wall_time: now(),
            file_version: Some("brain.Event:2".into()),
            ..Default::default()
        })?;
        if let Some(step) = resumed_at {
            w.event(&Event {
                wall_time: now(),
                step: step as i64 + 1,
                session_log: Some(SessionLog { status: SESSION_START }),
                ..Default::default()
            })?;
        }
        Ok(w)
    }

    /// Writes the finite values as scalars at `step` (TensorBoard draws no point for NaN, which
    /// the CSV keeps for "no episode ended"), flushed so that a reader sees them.
    pub fn scalars(&mut self, step: u64, values: &[(String, f64)]) -> std::io::Result<()> {
        let value = values
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|(tag, v)| SummaryValue { tag: tag.clone(), simple_value: Some(*v as f32) })
            .collect();
        self.event(&Event {
            wall_time: now(),
            step: step as i64,
            summary: Some(Summary { value }),
            ..Default::default()
        })
    }

    fn event(&mut self, e: &Event) -> std::io::Result<()> {
        let bytes = record(&e.encode_to_vec());
        self.file
            .write_all(&bytes)
            .and_then(|()| self.file.flush())
            .map_err(|e| mag_protocol::run_dir::named(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_masked_crc_matches_tensorflows_for_a_known_record_header() {
        // CRC-32C of "123456789" is 0xE3069283 (the standard check value); the mask rotates it
        // right by 15 and adds 0xa282ead8.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(masked_crc(b"123456789"), 0xe306_9283u32.rotate_right(15).wrapping_add(0xa282_ead8));
    }

    #[test]
    fn a_record_frames_its_data_with_length_and_both_crcs() {
        let r = record(b"abc");
        assert_eq!(r.len(), 8 + 4 + 3 + 4);
        assert_eq!(u64::from_le_bytes(r[..8].try_into().unwrap()), 3);
        assert_eq!(u32::from_le_bytes(r[8..12].try_into().unwrap()), masked_crc(&r[..8]));
        assert_eq!(&r[12..15], b"abc");
        assert_eq!(u32::from_le_bytes(r[15..].try_into().unwrap()), masked_crc(b"abc"));
    }

    #[test]
    fn scalars_decode_back_with_their_tags_and_step_and_skip_nan() {
        let dir = std::env::temp_dir().join(format!("mag-events-{}", std::process::id()));
        let mut w = EventFile::create(&dir, "test", Some(7)).unwrap();
        w.scalars(10, &[("approx_kl".into(), 0.25), ("episodic_return".into(), f64::NAN)]).unwrap();
        let bytes = std::fs::read(&w.path).unwrap();
        let mut events = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            events.push(Event::decode(&bytes[at + 12..at + 12 + len]).unwrap());
            at += 12 + len + 4;
        }
        assert_eq!(events.len(), 3);
        assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
        assert_eq!((events[1].step, events[1].session_log.clone().unwrap().status), (8, SESSION_START));
        let s = events[2].summary.clone().unwrap();
        assert_eq!(events[2].step, 10);
        assert_eq!(s.value, vec![SummaryValue { tag: "approx_kl".into(), simple_value: Some(0.25) }]);
        let again = EventFile::create(&dir, "test", None).unwrap();
        assert_ne!(again.path, w.path, "a second writer in the same second gets its own file");
        assert_eq!(std::fs::read(&w.path).unwrap(), bytes, "and leaves the first one whole");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
