//! The learner's books: every chunk of every actor stream it sees is consumed, dropped as stale,
//! dropped as invalid (by reason), counted after the stop, or, where the sequence has a gap,
//! counted as lost, in chunks, steps and finished episodes. Chunks carry their stream's step
//! and episode counts, so a gap's loss is known exactly; the actors' ledgers say what each
//! stream published in all, so a loss at a stream's head (before the first chunk seen) or tail
//! (after the last one received) is booked too, when the books close. They balance:
//! published = consumed + stale + invalid + lost + expired + after_stop + before_start.
//!
//! That balance is bookkeeping; the check that can fail is against the actors' own word:
//! every stream whose actor sent its last ledger must end with exactly the chunks, steps and
//! episodes the ledger states (`disagreeing_streams`), and `mag train` compares each actor's
//! report file with `published_by_actor`.
//!
//! The books of one learner process start at the first chunk it sees of each stream: a
//! resumed learner books what came before as `before_start` (its predecessor's), a fresh one as
//! lost at the head.

use std::collections::{BTreeMap, HashMap, HashSet};

use crate::message::{Ledger, StreamTally, TrajectoryChunk};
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

    /// Adds `o`; totals saturate rather than wrap (a stream's own positions are checked, see
    /// [`Accounting::admit`]).
    pub fn add(&mut self, o: Counts) {
        self.chunks = self.chunks.saturating_add(o.chunks);
        self.steps = self.steps.saturating_add(o.steps);
        self.episodes = self.episodes.saturating_add(o.episodes);
    }

    /// `self + o`, or `None` where a field would overflow.
    fn checked_add(self, o: Counts) -> Option<Counts> {
        Some(Counts {
            chunks: self.chunks.checked_add(o.chunks)?,
            steps: self.steps.checked_add(o.steps)?,
            episodes: self.episodes.checked_add(o.episodes)?,
        })
    }

    fn of_tally(t: &StreamTally) -> Self {
        Self { chunks: t.chunks, steps: t.steps, episodes: t.episodes }
    }

    /// What `self` has beyond `o`, field by field (zero where it has less).
    fn beyond(self, o: Counts) -> Self {
        Self {
            chunks: self.chunks.saturating_sub(o.chunks),
            steps: self.steps.saturating_sub(o.steps),
            episodes: self.episodes.saturating_sub(o.episodes),
        }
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
    /// Of an actor incarnation whose lease expired.
    Expired,
    AfterStop,
    /// Cannot be its actor's own (see [`Accounting::foreign`]): kept out of the books.
    Foreign(String),
}

/// One stream as the books know it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Stream {
    /// Where the next chunk starts (seq, steps, episodes); `None` until a chunk is seen.
    next: Option<Counts>,
    /// The actor's newest ledger entry for the stream, and whether it was its last.
    tally: Option<Counts>,
    last: bool,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Accounting {
    pub published: Counts,
    pub consumed: Counts,
    pub stale: Counts,
    pub invalid: BTreeMap<String, Counts>,
    /// The invalid chunks again, per actor id and reason: which actor sends what.
    #[serde(with = "actor_keys")]
    pub invalid_by_actor: BTreeMap<u32, BTreeMap<String, Counts>>,
    /// Lost in transit, in all: in gaps, at streams' heads and at their tails.
    pub lost: Counts,
    /// Of `lost`: before the first chunk a fresh learner saw of a stream.
    pub lost_head: Counts,
    /// Of `lost`: after the last chunk received of a stream, up to its actor's ledger.
    pub lost_tail: Counts,
    /// Before the first chunk a resumed learner saw of a stream: its predecessor's, or sent
    /// while no learner ran.
    pub before_start: Counts,
    /// Of actor incarnations whose lease had expired (frozen, or cut off, past the lease).
    pub expired: Counts,
    pub leases_expired: usize,
    pub after_stop: Counts,
    pub duplicates: Counts,
    /// Messages on the trajectory key that did not decode, by reason.
    pub undecodable: BTreeMap<String, u64>,
    /// Chunks that cannot be the actor's own they name, by reason: put on another actor's key
    /// (`key`), or numbered further beyond their stream's last chunk than its credit window lets
    /// an actor send and than its ledger says it published (`beyond_window`). Outside the
    /// balance, like duplicates: booked under the actor they name they would unbalance an
    /// honest actor's books, and taken as its stream's position one forged chunk would make
    /// every later real chunk a duplicate.
    #[serde(default)]
    pub foreign: BTreeMap<String, Counts>,
    /// Ledgers and ledger entries not taken, by reason: put on another actor's key (`key`), of
    /// an actor incarnation that made no hello (`no_hello`), of another run (`run`), not
    /// decodable (`undecodable`), or entries that cannot be true (`implausible`) or would open
    /// one stream more than the books keep (`too_many_streams`).
    #[serde(default)]
    pub ledgers_refused: BTreeMap<String, u64>,
    /// Chunks and ledgers dropped unread because the ingest's queue was full (a flood, or more
    /// in flight than it holds): a shed chunk of a stream shows as its gap, booked lost.
    #[serde(default)]
    pub shed: u64,
    pub streams: usize,
    /// Streams whose actor sent its last ledger (it left cleanly).
    pub streams_ended: usize,
    /// Streams that ended their actor's last ledger with other counts than the books: a chunk
    /// booked that the actor did not publish, or counts that do not add up. Zero, or a bug.
    pub disagreeing_streams: usize,
    /// `published` per actor id and incarnation (hex), for comparing with each actor's report.
    #[serde(with = "actor_keys")]
    pub published_by_actor: BTreeMap<u32, BTreeMap<String, Counts>>,
    #[serde(skip)]
    positions: HashMap<(u32, u64, u32), Stream>,
    #[serde(skip)]
    expired_incarnations: HashSet<(u32, u64)>,
    #[serde(skip)]
    resumed: bool,
    #[serde(skip)]
    limits: Limits,
    #[serde(skip)]
    closed: bool,
}

/// Maps keyed by actor id, read and written with the ids as strings (JSON's object keys). serde
/// reads integer keys from strings only when it parses JSON itself, not when the books are one
/// part of a flattened document (`summary.json`), which then failed to read silently.
mod actor_keys {
    use std::collections::BTreeMap;

    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<V: Serialize, S: Serializer>(m: &BTreeMap<u32, V>, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(m.iter().map(|(k, v)| (k.to_string(), v)))
    }

    pub fn deserialize<'de, V: Deserialize<'de>, D: Deserializer<'de>>(
        d: D,
    ) -> Result<BTreeMap<u32, V>, D::Error> {
        BTreeMap::<String, V>::deserialize(d)?
            .into_iter()
            .map(|(k, v)| {
                k.parse()
                    .map(|k| (k, v))
                    .map_err(|_| serde::de::Error::custom(format!("actor id '{k}' is not a number")))
            })
            .collect()
    }
}

/// Chunks beyond its credit window an honest actor may still send: one each time it waited 3 s
/// for credit in vain, which the learner sees unless every such chunk is lost in transit.
pub const SEQ_SLACK: u64 = 16;

/// What the books believe of a chunk's header, and how much they keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Chunks per stream granted beyond the last one consumed (the credit window). Default 8.
    pub credit_window: u64,
    /// Steps one chunk may hold. Default 256, four times the actors' default chunk length.
    pub chunk_steps: u64,
    /// Streams (actor, incarnation, environment) the books keep. Default 262 144: 4096 actor
    /// incarnations of 64 environments.
    pub streams: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self { credit_window: 8, chunk_steps: 256, streams: 262_144 }
    }
}

impl Accounting {
    /// Books of a learner that resumed from a checkpoint (`resumed`) or started fresh.
    pub fn new(resumed: bool, limits: Limits) -> Self {
        Self { resumed, limits, ..Self::default() }
    }

    /// Books a chunk that cannot be the actor's own it names, by reason.
    pub fn foreign(&mut self, reason: &str, c: Counts) {
        self.foreign.entry(reason.to_owned()).or_default().add(c);
    }

    /// Adds to `published` (and to the actor's share of it) what the books learnt was sent.
    fn publish(&mut self, actor: u32, incarnation: u64, c: Counts) {
        self.published.add(c);
        self.published_by_actor
            .entry(actor)
            .or_default()
            .entry(format!("{incarnation:016x}"))
            .or_default()
            .add(c);
    }

    /// Books a decoded chunk and says what to do with it. `problem` is the reason it failed
    /// validation, if it did; `stale` whether its policy is too old; `stopped` whether training
    /// has ended. A chunk whose header its stream shows cannot be true is foreign (see
    /// [`Accounting::continuation`]).
    pub fn admit(
        &mut self,
        c: &TrajectoryChunk,
        problem: Option<&str>,
        stale: bool,
        stopped: bool,
    ) -> Verdict {
        let counts = Counts::of(c);
        let at = Counts { chunks: c.seq, steps: c.first_step, episodes: c.first_episode };
        let key = (c.actor, c.incarnation, c.env);
        let known = self.positions.get(&key).copied();
        let after = match self.continuation(at, counts, known.as_ref()) {
            Ok(after) => after,
            Err(reason) => {
                self.foreign(reason, counts);
                return Verdict::Foreign(reason.into());
            }
        };
        let missed = match known.and_then(|s| s.next) {
            Some(next) if c.seq < next.chunks => {
                self.duplicates.add(counts);
                return Verdict::Duplicate;
            }
            Some(next) => Some(at.beyond(next)),
            None => None,
        };
        let first = self.positions.entry(key).or_default().next.replace(after).is_none();
        match missed {
            Some(gap) => self.lost.add(gap),
            None if self.resumed => self.before_start.add(at),
            None => {
                self.lost.add(at);
                self.lost_head.add(at);
            }
        }
        self.streams += usize::from(first);
        self.publish(c.actor, c.incarnation, missed.unwrap_or(at));
        self.publish(c.actor, c.incarnation, counts);
        if let Some(reason) = problem {
            self.invalid.entry(reason.to_owned()).or_default().add(counts);
            self.invalid_by_actor
                .entry(c.actor)
                .or_default()
                .entry(reason.to_owned())
                .or_default()
                .add(counts);
            Verdict::Invalid(reason.to_owned())
        } else if self.is_expired(c.actor, c.incarnation) {
            self.expired.add(counts);
            Verdict::Expired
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

    /// Where a chunk that starts `at` (seq, step, episode) and holds `counts` leaves its stream
    /// (`known`), or why it cannot be the actor's own there: more steps than a chunk may hold
    /// (`too_long`); counts past `u64::MAX` (`overflow`); one stream more than the books keep
    /// (`too_many_streams`); numbered beyond what its credit window and its ledger let the actor
    /// have sent (`beyond_window`); or not continuing its stream (`discontinuous`): the next
    /// chunk starts where the last one ended, and a gap of n chunks holds at most n chunks'
    /// steps and no more episodes than steps.
    fn continuation(
        &self,
        at: Counts,
        counts: Counts,
        known: Option<&Stream>,
    ) -> Result<Counts, &'static str> {
        let most = self.limits.chunk_steps;
        if counts.steps > most {
            return Err("too_long");
        }
        let after = at.checked_add(counts).ok_or("overflow")?;
        let next = match known {
            None if self.positions.len() >= self.limits.streams => return Err("too_many_streams"),
            Some(s) => s.next,
            None => None,
        };
        let Some(next) = next else {
            // First seen mid-way: what came before is at most that many full chunks.
            let fits = at.steps <= at.chunks.saturating_mul(most) && at.episodes <= at.steps;
            return if fits { Ok(after) } else { Err("discontinuous") };
        };
        let tally = known.and_then(|s| s.tally);
        if at.chunks >= next.chunks.saturating_add(self.reach())
            && tally.is_none_or(|t| at.chunks >= t.chunks)
        {
            return Err("beyond_window");
        }
        if at.chunks < next.chunks {
            return Ok(after);
        }
        let gap = at.chunks - next.chunks;
        let fits = if gap == 0 {
            at.steps == next.steps && at.episodes == next.episodes
        } else {
            at.steps >= next.steps
                && at.episodes >= next.episodes
                && at.steps - next.steps <= gap.saturating_mul(most)
                && at.episodes - next.episodes <= at.steps - next.steps
        };
        if fits { Ok(after) } else { Err("discontinuous") }
    }

    /// How many chunks beyond a stream's next one an actor may send: the credit window, and
    /// [`SEQ_SLACK`] more.
    fn reach(&self) -> u64 {
        self.limits.credit_window.saturating_add(SEQ_SLACK)
    }

    /// Notes an actor's ledger. Ledgers travel apart from chunks and may be reordered: the one
    /// with the most chunks per stream stands, and a last one stays last. An entry that cannot
    /// be true (more steps than its chunks may hold, more episodes than steps) or that would
    /// open one stream more than the books keep is refused, counted in `ledgers_refused`.
    pub fn ledger(&mut self, l: &Ledger) {
        for t in &l.streams {
            let tally = Counts::of_tally(t);
            let key = (l.actor, l.incarnation, t.env);
            let reason = if tally.steps > tally.chunks.saturating_mul(self.limits.chunk_steps)
                || tally.episodes > tally.steps
            {
                Some("implausible")
            } else if !self.positions.contains_key(&key) && self.positions.len() >= self.limits.streams {
                Some("too_many_streams")
            } else {
                None
            };
            if let Some(reason) = reason {
                self.refuse_ledger(reason);
                continue;
            }
            let stream = self.positions.entry(key).or_default();
            if stream.tally.is_none_or(|old| tally.chunks >= old.chunks) {
                stream.tally = Some(tally);
            }
            stream.last |= l.last;
        }
    }

    /// Counts a ledger (or one entry of it) not taken, by reason.
    pub fn refuse_ledger(&mut self, reason: &str) {
        *self.ledgers_refused.entry(reason.to_owned()).or_default() += 1;
    }

    /// Drops an actor incarnation whose lease expired: what it sends from now on is booked as
    /// expired, never trained on, and the books do not wait for it. False if it already was.
    pub fn expire(&mut self, actor: u32, incarnation: u64) -> bool {
        let new = self.expired_incarnations.insert((actor, incarnation));
        self.leases_expired += usize::from(new);
        new
    }

    pub fn is_expired(&self, actor: u32, incarnation: u64) -> bool {
        self.expired_incarnations.contains(&(actor, incarnation))
    }

    /// Whether every stream of these actor incarnations has sent its last ledger and had every
    /// chunk it states received: the learner then has all it will get from them.
    pub fn settled(&self, live: impl Fn(u32, u64) -> bool) -> bool {
        self.positions.iter().all(|(&(actor, incarnation, _), s)| {
            !live(actor, incarnation)
                || self.is_expired(actor, incarnation)
                || (s.last && s.tally.zip(s.next).is_some_and(|(t, n)| n.chunks >= t.chunks))
        })
    }

    /// Closes the books at the end of a run: what each stream's newest ledger states beyond
    /// the chunks received is lost at its tail (a stream never seen at all is lost at its
    /// head); a stream whose last ledger disagrees with the books is counted.
    pub fn close(&mut self) {
        if std::mem::replace(&mut self.closed, true) {
            return;
        }
        let mut tails = Vec::new();
        for (&(actor, incarnation, _), s) in &self.positions {
            let Some(tally) = s.tally else { continue };
            let next = s.next.unwrap_or_default();
            tails.push((actor, incarnation, tally.beyond(next), s.next.is_none()));
            self.streams_ended += usize::from(s.last);
            let agrees = if next.chunks == tally.chunks {
                next == tally
            } else {
                next.beyond(tally) == Counts::default()
            };
            self.disagreeing_streams += usize::from(s.last && !agrees);
        }
        for (actor, incarnation, tail, unseen) in tails {
            self.lost.add(tail);
            if unseen {
                self.lost_head.add(tail);
            } else {
                self.lost_tail.add(tail);
            }
            self.publish(actor, incarnation, tail);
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

    /// published == consumed + stale + invalid + lost + expired + after_stop + before_start, in
    /// chunks, steps and episodes, and no stream disagrees with its actor's last ledger.
    pub fn balanced(&self) -> bool {
        self.adds_up() && self.disagreeing_streams == 0
    }

    /// published == consumed + stale + invalid + lost + expired + after_stop + before_start, in
    /// chunks, steps and episodes: true whatever arrives (an actor whose ledger lies shows in
    /// `disagreeing_streams` instead).
    pub fn adds_up(&self) -> bool {
        let mut sum = self.consumed;
        sum.add(self.stale);
        sum.add(self.lost);
        sum.add(self.after_stop);
        sum.add(self.before_start);
        sum.add(self.expired);
        for c in self.invalid.values() {
            sum.add(*c);
        }
        sum == self.published
    }
}

#[cfg(test)]
mod tests {
    use crate::floats::Floats;

    use super::*;

    fn limits() -> Limits {
        Limits { credit_window: 4, chunk_steps: 16, streams: 8 }
    }

    fn ledger(env: u32, chunks: u64, steps: u64, episodes: u64, last: bool) -> Ledger {
        Ledger {
            run: "r".into(),
            actor: 1,
            incarnation: 7,
            last,
            streams: vec![StreamTally { env, chunks, steps, episodes }],
        }
    }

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
            memory: Floats::default(),
        }
    }

    #[test]
    fn gaps_stale_invalid_and_duplicates_are_booked_and_the_books_balance() {
        let mut a = Accounting::new(false, limits());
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

    #[test]
    fn losses_at_a_streams_head_and_tail_are_booked_from_the_actors_ledger() {
        let mut a = Accounting::new(false, limits());
        // Chunk 0 (4 steps) is lost; 1 and 2 arrive; the actor's last ledger says 5 chunks,
        // 20 steps, 1 episode: chunks 3 and 4 were lost at the tail.
        a.admit(&chunk(1, 4, 0, None), None, false, false);
        a.admit(&chunk(2, 8, 0, None), None, false, false);
        assert!(!a.settled(|_, _| true), "no last ledger yet");
        assert!(a.settled(|_, _| false), "an actor that left without a ledger is not waited for");
        a.ledger(&ledger(0, 5, 20, 1, true));
        // An older ledger arriving late does not lower what the actor said.
        a.ledger(&ledger(0, 2, 8, 0, false));
        assert!(!a.settled(|_, _| true), "chunks 3 and 4 have not arrived");
        a.close();
        a.close();
        assert_eq!(a.lost_head, Counts { chunks: 1, steps: 4, episodes: 0 });
        assert_eq!(a.lost_tail, Counts { chunks: 2, steps: 8, episodes: 1 });
        assert_eq!(a.published, Counts { chunks: 5, steps: 20, episodes: 1 });
        assert_eq!(a.published_by_actor[&1]["0000000000000007"], a.published);
        assert_eq!((a.streams_ended, a.disagreeing_streams), (1, 0));
        assert!(a.balanced(), "{a:?}");
    }

    #[test]
    fn a_stream_the_actor_says_it_did_not_publish_unbalances_the_books() {
        let mut a = Accounting::new(false, limits());
        a.admit(&chunk(0, 0, 0, None), None, false, false);
        a.admit(&chunk(1, 4, 0, None), None, false, false);
        // The actor says one chunk of 4 steps: the books hold one more than it published.
        a.ledger(&ledger(0, 1, 4, 0, true));
        a.close();
        assert_eq!(a.disagreeing_streams, 1);
        assert!(!a.balanced());
        // Equal chunk counts with other step counts disagree too.
        let mut b = Accounting::new(false, limits());
        b.admit(&chunk(0, 0, 0, None), None, false, false);
        b.ledger(&ledger(0, 1, 5, 0, true));
        b.close();
        assert!(!b.balanced(), "{b:?}");
    }

    #[test]
    fn a_resumed_learner_books_a_streams_earlier_chunks_as_its_predecessors() {
        let mut a = Accounting::new(true, limits());
        a.admit(&chunk(3, 12, 1, None), None, false, false);
        a.ledger(&ledger(0, 4, 16, 1, true));
        a.close();
        assert_eq!(a.before_start, Counts { chunks: 3, steps: 12, episodes: 1 });
        assert_eq!(a.lost, Counts::default());
        assert!(a.settled(|_, _| true) && a.balanced(), "{a:?}");
    }

    #[test]
    fn an_expired_incarnation_is_booked_apart_and_not_waited_for() {
        let mut a = Accounting::new(false, limits());
        a.admit(&chunk(0, 0, 0, None), None, false, false);
        assert!(a.expire(1, 7) && !a.expire(1, 7));
        assert_eq!(a.admit(&chunk(1, 4, 0, Some(1)), None, false, false), Verdict::Expired);
        assert!(a.settled(|_, _| true), "an expired incarnation's last ledger is not waited for");
        a.ledger(&ledger(0, 2, 8, 1, true));
        a.close();
        assert_eq!(a.expired, Counts { chunks: 1, steps: 4, episodes: 1 });
        assert_eq!(a.leases_expired, 1);
        assert!(a.balanced(), "{a:?}");
    }

    #[test]
    fn a_chunk_far_beyond_its_streams_credit_window_does_not_poison_the_stream() {
        let mut a = Accounting::new(false, limits());
        a.admit(&chunk(0, 0, 0, None), None, false, false);
        // A forged chunk numbered a million: were it the stream's position, every later real
        // chunk would be booked as a duplicate and get no credit.
        let forged = chunk(1_000_000, 4_000_000, 0, None);
        assert_eq!(a.admit(&forged, None, false, false), Verdict::Foreign("beyond_window".into()));
        assert_eq!(a.admit(&chunk(1, 4, 0, None), None, false, false), Verdict::Consume);
        // Within the window and its slack a gap is a loss, as before.
        assert_eq!(a.admit(&chunk(2 + 4 + SEQ_SLACK - 1, 84, 0, None), None, false, false), Verdict::Consume);
        // Beyond it, a chunk the actor's own ledger says it published is its own.
        a.ledger(&ledger(0, 151, 604, 0, false));
        assert_eq!(a.admit(&chunk(150, 600, 0, None), None, false, false), Verdict::Consume);
        a.ledger(&ledger(0, 151, 604, 0, true));
        a.close();
        assert_eq!(a.foreign["beyond_window"], Counts { chunks: 1, steps: 4, episodes: 0 });
        assert_eq!(a.duplicates, Counts::default());
        assert!(a.balanced(), "{a:?}");
    }

    #[test]
    fn headers_that_cannot_be_their_streams_are_foreign_by_reason_and_the_stream_goes_on() {
        let mut a = Accounting::new(false, limits());
        assert_eq!(a.admit(&chunk(0, 0, 0, None), None, false, false), Verdict::Consume);
        let foreign = |r: &str| Verdict::Foreign(r.into());
        // Counters at the top of u64: honest streams never get there, and the sums would wrap.
        let top = TrajectoryChunk { seq: u64::MAX, first_step: u64::MAX, ..chunk(0, 0, 0, None) };
        assert_eq!(a.admit(&top, None, false, false), foreign("overflow"));
        let long = TrajectoryChunk { env: 1, ..chunk(0, 0, 0, None) };
        let long = TrajectoryChunk { rewards: Floats(vec![0.0; 17]), ..long };
        assert_eq!(a.admit(&long, None, false, false), foreign("too_long"));
        // The next chunk starts where the last one ended; a gap holds at most its chunks' steps.
        assert_eq!(a.admit(&chunk(1, 5, 0, None), None, false, false), foreign("discontinuous"));
        assert_eq!(a.admit(&chunk(1, 4, 1, None), None, false, false), foreign("discontinuous"));
        assert_eq!(a.admit(&chunk(2, 4 + 33, 0, None), None, false, false), foreign("discontinuous"));
        assert_eq!(a.admit(&chunk(2, 3, 0, None), None, false, false), foreign("discontinuous"));
        // A stream first seen mid-way cannot have more steps before it than full chunks hold.
        let mid = TrajectoryChunk { env: 2, ..chunk(2, 33, 0, None) };
        assert_eq!(a.admit(&mid, None, false, false), foreign("discontinuous"));
        assert_eq!(a.admit(&chunk(1, 4, 0, None), None, false, false), Verdict::Consume);
        a.ledger(&ledger(0, 2, 8, 0, true));
        a.close();
        assert_eq!(a.foreign.values().map(|c| c.chunks).sum::<u64>(), 7, "{:?}", a.foreign);
        assert_eq!((a.duplicates, a.lost), (Counts::default(), Counts::default()));
        assert!(a.balanced(), "{a:?}");
    }

    #[test]
    fn the_books_keep_no_more_streams_than_their_limit_and_refuse_ledgers_that_cannot_be_true() {
        let mut a = Accounting::new(false, limits());
        for env in 0..10 {
            let verdict = a.admit(&TrajectoryChunk { env, ..chunk(0, 0, 0, None) }, None, false, false);
            let expected =
                if env < 8 { Verdict::Consume } else { Verdict::Foreign("too_many_streams".into()) };
            assert_eq!(verdict, expected, "stream {env}");
        }
        a.ledger(&ledger(9, 1, 4, 0, true));
        a.ledger(&ledger(0, 1, 17, 0, false));
        a.ledger(&ledger(0, 1, 4, 5, false));
        assert_eq!(a.ledgers_refused["too_many_streams"], 1);
        assert_eq!(a.ledgers_refused["implausible"], 2);
        assert_eq!(a.positions.len(), 8);
        assert_eq!(a.foreign["too_many_streams"].chunks, 2);
    }
}
