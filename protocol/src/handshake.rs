//! The handshake a process (an actor, the discriminator) makes before it takes part in a run:
//! it sends its [`Hello`] to the learner's hello queryable, the learner answers with its own,
//! and each side checks the other's (protocol version, run, observation and action sizes, scene
//! config hash). A refused process ends with the [`Rejection`] naming the field and both
//! values; the learner books whatever chunks a refused actor still sends as invalid (`refused`).

use std::time::{Duration, Instant};

use tokio::sync::watch;

use crate::codec::{CodecError, DEFAULT_LIMIT, Message};
use crate::message::{Hello, Rejection};
use crate::transport::{self, Query, Session, TransportError};

/// Queries `key` (with `payload`) until a queryable answers, warning every 10 s that none has;
/// `None` on shutdown.
pub async fn ask<Q: Message, R: Message>(
    session: &Session,
    key: &str,
    payload: Option<&Q>,
    shutdown: &mut watch::Receiver<bool>,
) -> Result<Option<Result<R, CodecError>>, TransportError> {
    let mut warned = Instant::now();
    loop {
        if *shutdown.borrow() {
            return Ok(None);
        }
        if let Some(reply) =
            transport::query(session, key, payload, Duration::from_secs(2), DEFAULT_LIMIT).await?
        {
            return Ok(Some(reply));
        }
        if warned.elapsed() > Duration::from_secs(10) {
            tracing::warn!("no answer on {key} yet; still asking");
            warned = Instant::now();
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// The joining side: sends `ours` until the learner answers, then checks its hello. `None` on
/// shutdown; an undecodable answer (another protocol version's envelope) is an error too.
pub async fn greet(
    session: &Session,
    key: &str,
    ours: &Hello,
    shutdown: &mut watch::Receiver<bool>,
) -> Result<Option<Result<Hello, Refused>>, TransportError> {
    Ok(match ask::<Hello, Hello>(session, key, Some(ours), shutdown).await? {
        None => None,
        Some(Ok(theirs)) => Some(ours.check(&theirs).map(|()| theirs).map_err(Refused::Rejected)),
        Some(Err(e)) => Some(Err(Refused::Undecodable(e))),
    })
}

/// Why a handshake failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refused {
    #[error("the learner's run differs: {0}")]
    Rejected(Rejection),
    #[error("the learner's hello does not decode: {0}")]
    Undecodable(CodecError),
}

/// A hello the learner answered: whose it was (when it decoded) and whether it fits.
#[derive(Debug)]
pub struct Answered {
    pub theirs: Option<Hello>,
    pub verdict: Result<(), Refused>,
}

/// The learner's side: judges one hello query against `ours`. It is answered with
/// [`answer`] once the verdict is recorded (a joining process acts as soon as it is answered).
pub fn judge(query: &Query, ours: &Hello) -> Answered {
    match transport::query_payload::<Hello>(query, 4096) {
        Ok(h) => Answered { verdict: ours.check(&h).map_err(Refused::Rejected), theirs: Some(h) },
        Err(e) => Answered { theirs: None, verdict: Err(Refused::Undecodable(e)) },
    }
}

/// Answers a hello query with `ours`, whatever the verdict, so that the peer can name the
/// difference.
pub async fn answer(query: Query, ours: &Hello) -> Result<(), TransportError> {
    transport::reply(query, ours).await
}
