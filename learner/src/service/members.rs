//! What the learner serves and watches beside its ingest: the current policy for actors that
//! (re)start, the handshake with joining actors and discriminators, and the run's membership.

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use mag_protocol::handshake::{self, Answered};
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{Hello, PolicyUpdate};
use mag_protocol::run_dir;
use mag_protocol::transport::{self, Members, Server, Session, TransportError};
use tokio::sync::watch;

/// Every membership token seen, by key: whether it is alive.
pub(super) type Live = Arc<Mutex<HashMap<String, bool>>>;
pub(super) fn live_members(live: &Live) -> usize {
    live.lock().expect("members lock").values().filter(|v| **v).count()
}

/// The (id, incarnation) of every actor that is a member now.
pub(super) fn live_actors(live: &Live, keys: &RunKeys) -> HashSet<(u32, u64)> {
    let live = live.lock().expect("members lock");
    live.iter()
        .filter(|(_, alive)| **alive)
        .filter_map(|(k, _)| match keys.parse_member(k) {
            Some((Role::Actor, id, inc)) => Some((id, inc)),
            _ => None,
        })
        .collect()
}

/// Serves the current policy on `policy/latest` to actors that (re)start.
pub(super) async fn serve_policy(
    session: &Session,
    keys: &RunKeys,
    policy: watch::Receiver<PolicyUpdate>,
) -> Result<(), TransportError> {
    let server = Server::declare(session, keys.policy_latest(), 64).await?;
    tokio::spawn(async move {
        while let Ok(q) = server.next().await {
            let msg = policy.borrow().clone();
            if let Err(e) = transport::reply(q, &msg).await {
                tracing::warn!("policy reply: {e}");
            }
        }
    });
    Ok(())
}

/// What the learner knows of an actor incarnation from its hello.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Standing {
    Admitted,
    Refused,
    /// No hello of it was heard (or the books keep no more incarnations).
    Unknown,
}

/// The actor incarnations whose hello the learner accepted or refused, at most `limit` of each,
/// kept in the run folder (`admissions.json`): a restarted learner goes on with its
/// predecessor's, since actors do not greet again. Only a hello sent on its own key counts
/// (`hello/actor/<id>`, which a secure router lets only that actor send), and an admitted
/// incarnation stays admitted: a message cannot refuse someone else.
#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Admissions {
    admitted: HashSet<(u32, u64)>,
    refused: HashSet<(u32, u64)>,
    #[serde(skip)]
    limit: usize,
    #[serde(skip)]
    file: PathBuf,
}

/// The admissions, shared by the hello server and the ingest.
pub(super) type SharedAdmissions = Arc<Mutex<Admissions>>;

impl Admissions {
    /// The admissions kept in `file`, or none if there is no such file.
    pub(super) fn load(file: PathBuf, limit: usize) -> std::io::Result<Self> {
        let mut a: Admissions =
            if file.exists() { run_dir::read_json(&file)? } else { Admissions::default() };
        a.limit = limit;
        a.file = file;
        Ok(a)
    }

    pub(super) fn standing(&self, actor: u32, incarnation: u64) -> Standing {
        if self.admitted.contains(&(actor, incarnation)) {
            Standing::Admitted
        } else if self.refused.contains(&(actor, incarnation)) {
            Standing::Refused
        } else {
            Standing::Unknown
        }
    }

    /// Records a verdict on an actor incarnation's hello, in the file too before the hello is
    /// answered; `false` if the books keep no more incarnations (its chunks are then refused).
    fn record(&mut self, actor: u32, incarnation: u64, accepted: bool) -> std::io::Result<bool> {
        let id = (actor, incarnation);
        if self.admitted.contains(&id) || (!accepted && self.refused.contains(&id)) {
            return Ok(true);
        }
        let set = if accepted { &mut self.admitted } else { &mut self.refused };
        if set.len() >= self.limit {
            return Ok(false);
        }
        set.insert(id);
        self.refused.remove(&id);
        run_dir::write_json(&self.file, self)?;
        Ok(true)
    }
}

/// Answers the handshake on `hello/**`: a joining process's hello is checked against `ours`,
/// and an actor's verdict recorded in `admissions` before it is answered. A hello on another
/// identity's key is answered and otherwise ignored.
pub(super) async fn answer_hellos(
    session: &Session,
    keys: &RunKeys,
    ours: Hello,
    admissions: SharedAdmissions,
) -> Result<(), TransportError> {
    let server = Server::declare(session, keys.hellos(), 64).await?;
    let keys = keys.clone();
    tokio::spawn(async move {
        while let Ok(q) = server.next().await {
            let key = q.key_expr().as_str().to_owned();
            let Answered { theirs, verdict } = handshake::judge(&q, &ours);
            let who = theirs.as_ref().map_or("an undecodable hello".to_owned(), |h| {
                format!("{} {} ({:016x})", h.role, h.id, h.incarnation)
            });
            let own_key = theirs.as_ref().is_none_or(|h| key == keys.hello(h.role, h.id));
            match &theirs {
                _ if !own_key => tracing::warn!("a hello of {who} on {key}, not its own key: ignored"),
                Some(h) if h.role == Role::Actor => {
                    let recorded = admissions.lock().expect("admissions lock").record(
                        h.id,
                        h.incarnation,
                        verdict.is_ok(),
                    );
                    match recorded {
                        Ok(true) => {}
                        Ok(false) => tracing::warn!(
                            "{who}: the learner keeps no more actor incarnations (--max-incarnations); \
                             its chunks are refused"
                        ),
                        Err(e) => tracing::warn!("{who}: recording its hello: {e}"),
                    }
                }
                _ => {}
            }
            if let (true, Err(e)) = (own_key, &verdict) {
                tracing::warn!("refused {who}: {e}");
            }
            if let Err(e) = handshake::answer(q, &ours).await {
                tracing::warn!("hello reply: {e}");
            }
        }
    });
    Ok(())
}

/// Watches joins and leaves, logged and kept in the returned map.
pub(super) async fn watch_members(session: &Session, keys: &RunKeys) -> Result<Live, TransportError> {
    let members = Members::watch(session, keys.members(), 256).await?;
    let live: Live = Arc::new(Mutex::new(HashMap::new()));
    let writer = live.clone();
    let keys = keys.clone();
    tokio::spawn(async move {
        while let Ok(ev) = members.next().await {
            if let Some((role, id, inc)) = keys.parse_member(&ev.key) {
                tracing::info!("{} {role} {id} ({inc:016x})", if ev.joined { "joined:" } else { "left:" });
            }
            writer.lock().expect("members lock").insert(ev.key, ev.joined);
        }
    });
    Ok(live)
}
