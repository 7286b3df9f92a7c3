//! Episode statistics of what a trainer trains on: every finished episode's return, length and
//! outcome, and the running episode of every stream. The one place returns and captures are
//! counted, for `mag learn` and `mag learner` alike.

use std::collections::BTreeMap;

use mag_protocol::message::TERMINATED;
use mag_protocol::stats::mean_or_nan;
use serde::{Deserialize, Serialize};

/// A stream of experience: an actor process's environment (`actor`, `incarnation`, `env`);
/// in-process runs use actor 0, incarnation 0.
pub type StreamId = (u32, u64, u32);

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    pub returns: Vec<f64>,
    pub lengths: Vec<u32>,
    /// The episode ended in a terminal step with a positive reward (in the AUV scenes: the
    /// target was reached).
    pub captures: Vec<bool>,
    /// Episodes already reported in a window ([`EpisodeLog::window`]).
    reported: usize,
    /// The running episode of every stream: return so far and steps.
    running: BTreeMap<StreamId, (f64, u32)>,
}

/// The episodes finished since the previous window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Episodes finished in all.
    pub episodes: usize,
    /// Mean return and capture rate of the new ones (NaN when there are none).
    pub episodic_return: f64,
    pub capture_rate: f64,
}

impl EpisodeLog {
    /// One step of `stream` with its extrinsic reward and its flags.
    pub fn record(&mut self, stream: StreamId, reward: f32, flags: u8) {
        let r = self.running.entry(stream).or_insert((0.0, 0));
        r.0 += f64::from(reward);
        r.1 += 1;
        if flags != 0 {
            self.returns.push(r.0);
            self.lengths.push(r.1);
            self.captures.push(flags & TERMINATED != 0 && reward > 0.0);
            *r = (0.0, 0);
        }
    }

    pub fn finished(&self) -> usize {
        self.returns.len()
    }

    /// Fraction of all finished episodes that captured (0 with none).
    pub fn capture_rate(&self) -> f64 {
        if self.captures.is_empty() {
            0.0
        } else {
            self.captures.iter().filter(|c| **c).count() as f64 / self.captures.len() as f64
        }
    }

    /// The episodes finished since the previous call; a resumed run's windows go on where its
    /// checkpoint left them.
    pub fn window(&mut self) -> Window {
        let from = self.reported;
        self.reported = self.returns.len();
        Window {
            episodes: self.returns.len(),
            episodic_return: mean_or_nan(self.returns[from..].iter().copied()),
            capture_rate: mean_or_nan(self.captures[from..].iter().map(|&c| f64::from(u8::from(c)))),
        }
    }
}

#[cfg(test)]
mod tests {
    use mag_protocol::message::TRUNCATED;

    use super::*;

    #[test]
    fn streams_keep_their_own_running_episodes_and_windows_hold_only_new_ones() {
        let mut log = EpisodeLog::default();
        let (a, b) = ((0, 0, 0), (1, 9, 0));
        log.record(a, 0.5, 0);
        log.record(b, -1.0, 0);
        log.record(a, 1.0, TERMINATED);
        log.record(b, 0.25, TRUNCATED);
        assert_eq!(log.returns, vec![1.5, -0.75]);
        assert_eq!(log.lengths, vec![2, 2]);
        assert_eq!(log.captures, vec![true, false]);
        let w = log.window();
        assert_eq!((w.episodes, w.episodic_return, w.capture_rate), (2, 0.375, 0.5));
        let w = log.window();
        assert!(w.episodic_return.is_nan() && w.capture_rate.is_nan());
        // A terminal step without a positive reward (a collision) is no capture.
        log.record(a, -1.0, TERMINATED);
        assert_eq!(log.captures.last(), Some(&false));
    }
}
