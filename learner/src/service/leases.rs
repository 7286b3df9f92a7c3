//! The learner's leases on actor incarnations.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mag_protocol::books::Accounting;

/// The learner's leases on actor incarnations: each is renewed by every chunk or ledger heard
/// from it (an actor sends its ledger at least once a second, also while it waits for credit);
/// one silent for longer than the lease is expired in the books and told so. A pause of the
/// learner process itself (SIGSTOP, or a machine too loaded to run it) is seen by a task that
/// ticks every 100 ms: after one, leases count from its end.
pub(super) struct Leases {
    lease: Duration,
    heard: HashMap<(u32, u64), Instant>,
    reminded: HashMap<(u32, u64), Instant>,
    paused_until: Arc<Mutex<Instant>>,
}

impl Leases {
    pub(super) fn new(lease: Duration) -> Self {
        let paused_until = Arc::new(Mutex::new(Instant::now()));
        let seen = paused_until.clone();
        tokio::spawn(async move {
            let mut last = Instant::now();
            loop {
                tokio::time::sleep(Duration::from_millis(100)).await;
                let now = Instant::now();
                if now.duration_since(last) > Duration::from_secs(1) {
                    *seen.lock().expect("pause lock") = now;
                }
                last = now;
            }
        });
        Self { lease, heard: HashMap::new(), reminded: HashMap::new(), paused_until }
    }

    pub(super) fn heard(&mut self, actor: u32, incarnation: u64, books: &Accounting) {
        if !books.is_expired(actor, incarnation) {
            self.heard.insert((actor, incarnation), Instant::now());
        }
    }

    /// Incarnations whose lease ended now (none after the stop: actors are leaving anyway).
    pub(super) fn expired(&mut self, books: &mut Accounting, stopped: bool) -> Vec<(u32, u64)> {
        if stopped {
            return Vec::new();
        }
        let paused_until = *self.paused_until.lock().expect("pause lock");
        let ended: Vec<_> = self
            .heard
            .iter()
            .filter(|(_, t)| (**t).max(paused_until).elapsed() > self.lease)
            .map(|(k, _)| *k)
            .collect();
        for k in &ended {
            self.heard.remove(k);
            books.expire(k.0, k.1);
            self.reminded.insert(*k, Instant::now());
        }
        ended
    }

    /// Whether to tell an expired incarnation again that it is (at most once a second).
    pub(super) fn remind(&mut self, actor: u32, incarnation: u64) -> bool {
        let now = Instant::now();
        let last = self.reminded.entry((actor, incarnation)).or_insert(now - Duration::from_secs(2));
        let due = now.duration_since(*last) >= Duration::from_secs(1);
        if due {
            *last = now;
        }
        due
    }
}
