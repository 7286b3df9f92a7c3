//! Access-rule denials in the log: zenoh's access control says what it denies only at TRACE
//! level, among a line per allowed message. This layer takes those events alone and says each
//! distinct denial once at WARN (`access denied: <zid> on <interface>+CertCommonName(actor)+...
//! is unauthorized to Put (ingress) on mag/<run>/policy`), so that a router's log shows who tried
//! what without tracing everything.
//!
//! Zenoh 1.10.2 (pinned) also evaluates every message kind when it first caches a key's
//! permissions: one event saying it caches, then exactly [`CACHED_KINDS`] decisions on the same
//! thread, none of them a message that was sent. Those are skipped; a decision taken for a
//! message, from the cache or not, is said.

use std::collections::HashSet;
use std::fmt::Write;
use std::sync::Mutex;

use tracing::field::{Field, Visit};
use tracing_subscriber::filter::Targets;
use tracing_subscriber::layer::Context;

/// The target of zenoh's access-control events.
const TARGET: &str = "zenoh::net::routing::interceptor::access_control";

/// Denials said so far (beyond this many distinct ones, the rest are not said).
const MAX_SAID: usize = 1000;

/// The message kinds zenoh's permission cache holds (its `Cache` struct).
const CACHED_KINDS: u32 = 9;

thread_local! {
    /// Decisions still to come of the permission cache being computed on this thread.
    static CACHING: std::cell::Cell<u32> = const { std::cell::Cell::new(0) };
}

#[derive(Default)]
pub struct Denials {
    said: Mutex<HashSet<String>>,
}

impl Denials {
    /// The filter this layer runs under: zenoh's access-control events down to TRACE.
    pub fn filter() -> Targets {
        Targets::new().with_target(TARGET, tracing::Level::TRACE)
    }
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for Denials {
    fn on_event(&self, event: &tracing::Event<'_>, _ctx: Context<'_, S>) {
        let mut m = Message(String::new());
        event.record(&mut m);
        if m.0.contains("caching permissions for") {
            CACHING.set(CACHED_KINDS);
            return;
        }
        let decision = m.0.contains(" is authorized to ") || m.0.contains(" is unauthorized to ");
        if !decision {
            return;
        }
        let cached = m.0.starts_with("Using cached result: ");
        if !cached && CACHING.get() > 0 {
            CACHING.set(CACHING.get() - 1);
            return;
        }
        if !m.0.contains(" is unauthorized to ") {
            return;
        }
        let what = m.0.trim_start_matches("Using cached result: ").to_owned();
        let mut said = self.said.lock().unwrap_or_else(|e| e.into_inner());
        if said.len() < MAX_SAID && said.insert(what.clone()) {
            drop(said);
            tracing::warn!(target: "mag::access", "access denied: {what}");
        }
    }
}
