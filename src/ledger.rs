//! The check that the learner's books can fail: each actor's report (written by the actor
//! itself when it exits, its own count of what it published) against what the learner booked
//! for that actor's incarnation. A killed actor writes no report, and its incarnation is not
//! compared.

use std::path::Path;

use mag_actor::service::ActorReport;
use mag_protocol::books::{Accounting, Counts};
use serde::{Deserialize, Serialize};

/// What `mag train` compared.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReportCheck {
    /// Actor reports read and compared.
    pub compared: usize,
    /// Every report whose counts differ from the books.
    pub disagreements: Vec<Disagreement>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Disagreement {
    pub actor: u32,
    pub incarnation: String,
    pub actor_says: Counts,
    pub learner_booked: Counts,
}

impl ReportCheck {
    /// Compares every `actor-<id>.json` in `actors` with the books; a file that does not read is
    /// an error naming it.
    pub fn of(actors: &Path, books: &Accounting) -> std::io::Result<Self> {
        let mut check = Self::default();
        let entries = match std::fs::read_dir(actors) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(check),
            Err(e) => return Err(mag_protocol::run_dir::named(actors, e)),
        };
        let mut paths: Vec<_> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        paths.sort();
        for path in paths {
            let r: ActorReport = mag_protocol::run_dir::read_json(&path)?;
            let says = Counts {
                chunks: r.published_chunks,
                steps: r.published_steps,
                episodes: r.published_episodes,
            };
            let booked = books
                .published_by_actor
                .get(&r.id)
                .and_then(|m| m.get(&r.incarnation))
                .copied()
                .unwrap_or_default();
            check.compared += 1;
            if says != booked {
                check.disagreements.push(Disagreement {
                    actor: r.id,
                    incarnation: r.incarnation,
                    actor_says: says,
                    learner_booked: booked,
                });
            }
        }
        Ok(check)
    }

    pub fn agrees(&self) -> bool {
        self.disagreements.is_empty()
    }
}
