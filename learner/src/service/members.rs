//! What the learner serves and watches beside its ingest: the current policy for actors that
//! (re)start, the handshake with joining actors and discriminators, and the run's membership.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex};

use mag_protocol::handshake::{self, Answered};
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{Hello, PolicyUpdate};
use mag_protocol::transport::{self, Members, Server, Session, TransportError};
use tokio::sync::watch;

/// Every membership token seen, by key: whether it is alive.
pub(super) type Live = Arc<Mutex<HashMap<String, bool>>>;
/// Actor incarnations whose hello was refused.
pub(super) type Refusals = Arc<Mutex<HashSet<(u32, u64)>>>;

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

/// Answers the handshake: a joining process's hello is checked against `ours`; a refused
/// actor's incarnation goes into the returned set, and its chunks are booked as invalid.
pub(super) async fn answer_hellos(
    session: &Session,
    keys: &RunKeys,
    ours: Hello,
) -> Result<Refusals, TransportError> {
    let server = Server::declare(session, keys.hello(), 64).await?;
    let refused: Refusals = Arc::new(Mutex::new(HashSet::new()));
    let refusing = refused.clone();
    tokio::spawn(async move {
        while let Ok(q) = server.next().await {
            match handshake::answer(q, &ours).await {
                Ok(Answered { verdict: Ok(()), .. }) => {}
                Ok(Answered { theirs, verdict: Err(e) }) => {
                    let who = theirs.as_ref().map_or("an undecodable hello".to_owned(), |h| {
                        format!("{} {} ({:016x})", h.role, h.id, h.incarnation)
                    });
                    tracing::warn!("refused {who}: {e}");
                    if let Some(h) = theirs.filter(|h| h.role == Role::Actor) {
                        refusing.lock().expect("refusals lock").insert((h.id, h.incarnation));
                    }
                }
                Err(e) => tracing::warn!("hello reply: {e}"),
            }
        }
    });
    Ok(refused)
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
