//! The learner's books: every chunk of every actor stream it sees is consumed, dropped as stale,
//! dropped as invalid (by reason), counted after the stop, or, where the sequence has a gap,
//! counted as lost, in chunks, steps and finished episodes. Chunks carry their stream's step
//! and episode counts, so a gap's loss is known exactly and the books balance:
//! published = consumed + stale + invalid + lost + after_stop.
//!
//! The books of one learner process start at the first chunk it sees of each stream (a
//! restarted learner keeps its own books; what came before belongs to its predecessor).

use std::collections::{BTreeMap, HashMap};

use mag_protocol::message::TrajectoryChunk;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    pub chunks: u64,
    pub steps: u64,
    pub episodes: u64,
}

impl Counts {
    pub fn of(c: &TrajectoryChunk) -> Self {
        Self {
            chunks: 1,
            steps: c.steps() as u64,
            episodes: c.flags.iter().filter(|f| **f != 0).count() as u64,
        }
    }

    pub fn add(&mut self, o: Counts) {
        self.chunks += o.chunks;
        self.steps += o.steps;
        self.episodes += o.episodes;
    }
}

/// `accounting.json`, and the `accounting` of a run's summary: the books and whether they
/// balance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BooksReport {
    pub accounting: Accounting,
    pub balanced: bool,
}

impl BooksReport {
    pub fn of(books: &Accounting) -> Self {
        Self { accounting: books.clone(), balanced: books.balanced() }
    }
}

/// What happens to a chunk.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    Consume,
    Stale,
    Invalid(String),
    /// Already seen (replayed or reordered): outside the balance, counted apart.
    Duplicate,
    AfterStop,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Position {
    next_seq: u64,
    next_step: u64,
    next_episode: u64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Accounting {
    pub published: Counts,
    pub consumed: Counts,
    pub stale: Counts,
    pub invalid: BTreeMap<String, Counts>,
    /// The invalid chunks again, per actor id and reason: which actor sends what.
    pub invalid_by_actor: BTreeMap<u32, BTreeMap<String, Counts>>,
    pub lost: Counts,
    pub after_stop: Counts,
    pub duplicates: Counts,
    /// Messages on the trajectory key that did not decode, by reason.
    pub undecodable: BTreeMap<String, u64>,
    pub streams: usize,
    #[serde(skip)]
    positions: HashMap<(u32, u64, u32), Position>,
}

impl Accounting {
    /// Books a decoded chunk and says what to do with it. `problem` is the reason it failed
    /// validation, if it did; `stale` whether its policy is too old; `stopped` whether training
    /// has ended.
    pub fn admit(
        &mut self,
        c: &TrajectoryChunk,
        problem: Option<&str>,
        stale: bool,
        stopped: bool,
    ) -> Verdict {
        let counts = Counts::of(c);
        let stream = (c.actor, c.incarnation, c.env);
        match self.positions.get_mut(&stream) {
            Some(p) if c.seq < p.next_seq => {
                self.duplicates.add(counts);
                return Verdict::Duplicate;
            }
            Some(p) => {
                if c.seq > p.next_seq {
                    let lost = Counts {
                        chunks: c.seq - p.next_seq,
                        steps: c.first_step.saturating_sub(p.next_step),
                        episodes: c.first_episode.saturating_sub(p.next_episode),
                    };
                    self.lost.add(lost);
                    self.published.add(lost);
                }
                *p = Position {
                    next_seq: c.seq + 1,
                    next_step: c.first_step + counts.steps,
                    next_episode: c.first_episode + counts.episodes,
                };
            }
            None => {
                self.streams += 1;
                self.positions.insert(
                    stream,
                    Position {
                        next_seq: c.seq + 1,
                        next_step: c.first_step + counts.steps,
                        next_episode: c.first_episode + counts.episodes,
                    },
                );
            }
        }
        self.published.add(counts);
        if let Some(reason) = problem {
            self.invalid.entry(reason.to_owned()).or_default().add(counts);
            self.invalid_by_actor
                .entry(c.actor)
                .or_default()
                .entry(reason.to_owned())
                .or_default()
                .add(counts);
            Verdict::Invalid(reason.to_owned())
        } else if stopped {
            self.after_stop.add(counts);
            Verdict::AfterStop
        } else if stale {
            self.stale.add(counts);
            Verdict::Stale
        } else {
            self.consumed.add(counts);
            Verdict::Consume
        }
    }

    /// Chunks handed to the trainer that it did not train on because the run ended (a
    /// partial buffer, or queued behind the last update): moved from consumed to after_stop.
    pub fn unused(&mut self, c: Counts) {
        self.consumed.chunks -= c.chunks;
        self.consumed.steps -= c.steps;
        self.consumed.episodes -= c.episodes;
        self.after_stop.add(c);
    }

    pub fn undecodable(&mut self, reason: &str) {
        *self.undecodable.entry(reason.to_owned()).or_default() += 1;
    }

    /// published == consumed + stale + invalid + lost + after_stop, in chunks, steps and episodes.
    pub fn balanced(&self) -> bool {
        let mut sum = self.consumed;
        sum.add(self.stale);
        sum.add(self.lost);
        sum.add(self.after_stop);
        for c in self.invalid.values() {
            sum.add(*c);
        }
        sum == self.published
    }
}

#[cfg(test)]
mod tests {
    use mag_protocol::floats::Floats;

    use super::*;

    fn chunk(seq: u64, first_step: u64, first_episode: u64, done_at: Option<usize>) -> TrajectoryChunk {
        let mut flags = vec![0u8; 4];
        if let Some(i) = done_at {
            flags[i] = 1;
        }
        TrajectoryChunk {
            run: "r".into(),
            actor: 1,
            incarnation: 7,
            env: 0,
            seq,
            first_step,
            first_episode,
            policy_version: 0,
            obs_dim: 1,
            act_dim: 1,
            obs: Floats(vec![0.0; 4]),
            actions: Floats(vec![0.0; 4]),
            log_probs: Floats(vec![0.0; 4]),
            rewards: Floats(vec![0.0; 4]),
            flags,
            final_obs: Floats(vec![0.0; usize::from(done_at.is_some())]),
            next_obs: Floats(vec![0.0]),
        }
    }

    #[test]
    fn gaps_stale_invalid_and_duplicates_are_booked_and_the_books_balance() {
        let mut a = Accounting::default();
        assert_eq!(a.admit(&chunk(0, 0, 0, None), None, false, false), Verdict::Consume);
        assert_eq!(a.admit(&chunk(1, 4, 0, Some(2)), None, true, false), Verdict::Stale);
        // Chunks 2 and 3 (8 steps, one episode) never arrive.
        assert_eq!(
            a.admit(&chunk(4, 16, 2, None), Some("non_finite"), false, false),
            Verdict::Invalid("non_finite".into())
        );
        assert_eq!(a.admit(&chunk(4, 16, 2, None), None, false, false), Verdict::Duplicate);
        assert_eq!(a.admit(&chunk(5, 20, 2, Some(0)), None, false, true), Verdict::AfterStop);
        assert_eq!(a.lost, Counts { chunks: 2, steps: 8, episodes: 1 });
        assert_eq!(a.published, Counts { chunks: 6, steps: 24, episodes: 3 });
        assert_eq!(a.duplicates.chunks, 1);
        assert_eq!(a.invalid_by_actor[&1]["non_finite"], Counts { chunks: 1, steps: 4, episodes: 0 });
        assert!(a.balanced(), "{a:?}");
    }
}
