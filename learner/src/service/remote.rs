//! The discriminator service as the trainer's rewarder: a score query on the run's score key,
//! asked again (with a warning) while no discriminator answers.

use std::time::{Duration, Instant};

use mag_protocol::codec::DEFAULT_LIMIT;
use mag_protocol::floats::Floats;
use mag_protocol::keys::RunKeys;
use mag_protocol::message::{ScoreReply, ScoreRequest};
use mag_protocol::transport::{self, Session};
use tokio::sync::watch;

use crate::trainer::{Rewarder, RewarderError};

/// Scores buffers through the discriminator service; used from the trainer's blocking thread.
pub struct RemoteRewarder {
    session: Session,
    keys: RunKeys,
    handle: tokio::runtime::Handle,
    stop: watch::Receiver<bool>,
    /// How long one query waits before the warning and the next try.
    timeout: Duration,
    obs_dim: usize,
    act_dim: usize,
    request: u64,
}

impl RemoteRewarder {
    pub fn new(
        session: Session,
        keys: RunKeys,
        stop: watch::Receiver<bool>,
        timeout: Duration,
        (obs_dim, act_dim): (usize, usize),
    ) -> Self {
        let handle = tokio::runtime::Handle::current();
        Self { session, keys, handle, stop, timeout, obs_dim, act_dim, request: 0 }
    }
}

impl Rewarder for RemoteRewarder {
    fn rewards(&mut self, obs: &[f32], actions: &[f32]) -> Result<Option<Vec<f32>>, RewarderError> {
        let n = obs.len() / self.obs_dim;
        self.request += 1;
        let req = ScoreRequest {
            run: self.keys.run().to_owned(),
            request_id: self.request,
            obs_dim: self.obs_dim as u32,
            act_dim: self.act_dim as u32,
            obs: Floats(obs.to_vec()),
            actions: Floats(actions.to_vec()),
        };
        let mut warned: Option<Instant> = None;
        loop {
            if *self.stop.borrow() {
                return Ok(None);
            }
            let reply = self.handle.block_on(transport::query::<ScoreRequest, ScoreReply>(
                &self.session,
                &self.keys.score(),
                Some(&req),
                self.timeout,
                DEFAULT_LIMIT,
            ))?;
            match reply {
                Some(Ok(r)) if r.request_id == self.request && r.rewards.len() == n => {
                    return Ok(Some(r.rewards.0));
                }
                Some(Ok(r)) => tracing::warn!(
                    "discriminator reply {} of {} rewards does not fit; asking again",
                    r.request_id,
                    r.rewards.len()
                ),
                Some(Err(e)) => tracing::warn!("undecodable discriminator reply: {e}"),
                // With no discriminator at all the query returns at once: ask again a little
                // later, and say so once per timeout, not once per try.
                None => {
                    if warned.is_none_or(|t| t.elapsed() >= self.timeout) {
                        tracing::warn!(
                            "no discriminator answered on {} within {:?}; waiting for it (training pauses)",
                            self.keys.score(),
                            self.timeout
                        );
                        warned = Some(Instant::now());
                    }
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
        }
    }
}
