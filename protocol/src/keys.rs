//! Zenoh key expressions, all under one run prefix `mag/<run>/`. They are built here and only
//! here; `ARCHITECTURE.md` lists them.
//!
//! | key | what travels on it |
//! |---|---|
//! | `mag/<run>/traj/<actor>` | trajectory chunks from one actor process |
//! | `mag/<run>/credit/<actor>` | the learner's credits for that actor's streams |
//! | `mag/<run>/ledger/<actor>` | that actor's ledger: what it says it published |
//! | `mag/<run>/policy` | policy updates broadcast by the learner |
//! | `mag/<run>/policy/latest` | queryable: the learner's current policy |
//! | `mag/<run>/hello/<role>/<id>` | queryable (the learner's, on `hello/**`): it answers a joining process's hello with its own; a hello names the key it is sent on |
//! | `mag/<run>/disc/score` | queryable: the discriminator scores a batch of steps |
//! | `mag/<run>/metrics/<role>/<id>` | metrics as JSON, one key per process (the learner has two: `learner/0` its ingest and books, `learner/1` its training) |
//! | `mag/<run>/member/<role>/<id>/<incarnation>` | liveliness token of a process |
//! | `mag/<run>/control` | control messages (stop) |

use std::fmt;

/// Top-level chunk of every key.
pub const ROOT: &str = "mag";

/// A run id that is not a single key chunk of letters, digits, `-` and `_`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("run id '{0}' must be 1-64 characters of letters, digits, '-' and '_'")]
pub struct BadRunId(pub String);

/// The roles of the processes of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Actor,
    Learner,
    Discriminator,
    Monitor,
    /// `mag drive`.
    Controller,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Actor => "actor",
            Role::Learner => "learner",
            Role::Discriminator => "discriminator",
            Role::Monitor => "monitor",
            Role::Controller => "controller",
        }
    }

    pub fn parse(s: &str) -> Option<Role> {
        [Role::Actor, Role::Learner, Role::Discriminator, Role::Monitor, Role::Controller]
            .into_iter()
            .find(|r| r.as_str() == s)
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The keys of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunKeys {
    run: String,
    prefix: String,
}

impl RunKeys {
    pub fn new(run: &str) -> Result<Self, BadRunId> {
        let ok = !run.is_empty()
            && run.len() <= 64
            && run.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !ok {
            return Err(BadRunId(run.to_owned()));
        }
        Ok(Self { run: run.to_owned(), prefix: format!("{ROOT}/{run}") })
    }

    pub fn run(&self) -> &str {
        &self.run
    }

    /// Trajectory chunks of one actor.
    pub fn trajectory(&self, actor: u32) -> String {
        format!("{}/traj/{actor}", self.prefix)
    }

    /// Trajectory chunks of every actor (subscription).
    pub fn trajectories(&self) -> String {
        format!("{}/traj/*", self.prefix)
    }

    /// Credits for one actor's trajectory streams.
    pub fn credit(&self, actor: u32) -> String {
        format!("{}/credit/{actor}", self.prefix)
    }

    /// Where a joining process of `role` and `id` sends its `Hello` and gets the learner's: a
    /// key per identity, so that a secure router lets each send only its own.
    pub fn hello(&self, role: Role, id: u32) -> String {
        format!("{}/hello/{role}/{id}", self.prefix)
    }

    /// The learner's hello queryable: every joining process's key.
    pub fn hellos(&self) -> String {
        format!("{}/hello/**", self.prefix)
    }

    /// Ledgers of one actor (what it says it published).
    pub fn ledger(&self, actor: u32) -> String {
        format!("{}/ledger/{actor}", self.prefix)
    }

    /// Ledgers of every actor (subscription).
    pub fn ledgers(&self) -> String {
        format!("{}/ledger/*", self.prefix)
    }

    /// Policy updates.
    pub fn policy(&self) -> String {
        format!("{}/policy", self.prefix)
    }

    /// The queryable serving the current policy.
    pub fn policy_latest(&self) -> String {
        format!("{}/policy/latest", self.prefix)
    }

    /// The discriminator's scoring queryable.
    pub fn score(&self) -> String {
        format!("{}/disc/score", self.prefix)
    }

    /// Metrics of one process.
    pub fn metrics(&self, role: Role, id: u32) -> String {
        format!("{}/metrics/{role}/{id}", self.prefix)
    }

    /// Metrics of every process (subscription).
    pub fn all_metrics(&self) -> String {
        format!("{}/metrics/**", self.prefix)
    }

    /// The liveliness token of one process; the incarnation makes it unique per process start.
    pub fn member(&self, role: Role, id: u32, incarnation: u64) -> String {
        format!("{}/member/{role}/{id}/{incarnation:016x}", self.prefix)
    }

    /// Every member of the run (liveliness subscription).
    pub fn members(&self) -> String {
        format!("{}/member/**", self.prefix)
    }

    /// Every member of `role` (liveliness query).
    pub fn members_of(&self, role: Role) -> String {
        format!("{}/member/{role}/**", self.prefix)
    }

    /// Parses a member key back into (role, id, incarnation).
    pub fn parse_member(&self, key: &str) -> Option<(Role, u32, u64)> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix("/member/")?;
        let mut parts = rest.split('/');
        let role = Role::parse(parts.next()?)?;
        let id = parts.next()?.parse().ok()?;
        let inc = u64::from_str_radix(parts.next()?, 16).ok()?;
        parts.next().is_none().then_some((role, id, inc))
    }

    /// Control messages.
    pub fn control(&self) -> String {
        format!("{}/control", self.prefix)
    }

    /// A vehicle's messages of one kind: `observation`, `command` or `reset` (see
    /// [`crate::vehicle`]); `*` for every vehicle (subscription).
    pub fn vehicle(&self, id: &str, kind: &str) -> String {
        format!("{}/vehicle/{id}/{kind}", self.prefix)
    }

    /// The vehicle id of a vehicle key of `kind`.
    pub fn parse_vehicle<'k>(&self, key: &'k str, kind: &str) -> Option<&'k str> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix("/vehicle/")?;
        rest.strip_suffix(kind)?.strip_suffix('/')
    }
}

/// A random id for one process start: its member token's last part, and its chunks'
/// `incarnation`.
pub fn incarnation() -> u64 {
    use rand::Rng;
    rand::rng().random()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_live_under_the_run_prefix() {
        let k = RunKeys::new("exp-1").unwrap();
        assert_eq!(k.trajectory(3), "mag/exp-1/traj/3");
        assert_eq!(k.trajectories(), "mag/exp-1/traj/*");
        assert_eq!(k.policy_latest(), "mag/exp-1/policy/latest");
        assert_eq!(k.metrics(Role::Learner, 0), "mag/exp-1/metrics/learner/0");
        let m = k.member(Role::Actor, 7, 0xabc);
        assert_eq!(k.parse_member(&m), Some((Role::Actor, 7, 0xabc)));
        assert_eq!(k.parse_member("mag/other/member/actor/7/0abc"), None);
        assert_eq!(k.vehicle("*", "observation"), "mag/exp-1/vehicle/*/observation");
        assert_eq!(k.parse_vehicle(&k.vehicle("auv-2", "reset"), "reset"), Some("auv-2"));
        assert_eq!(k.parse_vehicle(&k.vehicle("auv-2", "reset"), "command"), None);
    }

    #[test]
    fn run_ids_that_would_break_key_expressions_are_refused() {
        for bad in ["", "a/b", "a*", "x y", "$", &"r".repeat(65)] {
            assert!(RunKeys::new(bad).is_err(), "{bad}");
        }
    }
}
