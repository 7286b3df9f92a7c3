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
    /// Score replies refused so far (another request's, the wrong length, non-finite rewards).
    refused: u64,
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
        Self { session, keys, handle, stop, timeout, obs_dim, act_dim, request: 0, refused: 0 }
    }
}

/// Whether a score reply answers request `request` of `n` steps with finite rewards: the
/// trainer's advantages are computed from them, and one NaN would spoil a whole update.
fn fits(r: &ScoreReply, request: u64, n: usize) -> Result<(), String> {
    if r.request_id != request {
        return Err(format!("it answers request {}, not {request}", r.request_id));
    }
    if r.rewards.len() != n {
        return Err(format!("{} rewards for {n} steps", r.rewards.len()));
    }
    match r.rewards.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(format!("reward {i} is {}", r.rewards[i])),
        None => Ok(()),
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
            let request = self.request;
            let got = self.handle.block_on(transport::query_fitting::<ScoreRequest, ScoreReply>(
                &self.session,
                &self.keys.score(),
                Some(&req),
                self.timeout,
                DEFAULT_LIMIT,
                |r| fits(r, request, n),
            ))?;
            for why in &got.refused {
                self.refused += 1;
                tracing::warn!("discriminator reply refused ({} so far): {why}", self.refused);
            }
            match got.reply {
                Some(r) => return Ok(Some(r.rewards.0)),
                // With no discriminator at all the query returns at once: ask again a little
                // later, and say so once per timeout, not once per try (refused replies were
                // said above).
                None => {
                    if got.refused.is_empty() && warned.is_none_or(|t| t.elapsed() >= self.timeout) {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn reply(request_id: u64, rewards: Vec<f32>) -> ScoreReply {
        ScoreReply { request_id, discriminator_version: 1, rewards: Floats(rewards) }
    }

    #[test]
    fn score_replies_of_another_request_length_or_with_non_finite_rewards_are_refused() {
        assert_eq!(fits(&reply(3, vec![0.1, 0.2]), 3, 2), Ok(()));
        assert!(fits(&reply(2, vec![0.1, 0.2]), 3, 2).unwrap_err().contains("request 2"));
        assert!(fits(&reply(3, vec![0.1]), 3, 2).unwrap_err().contains("1 rewards for 2"));
        assert!(fits(&reply(3, vec![0.1, f32::NAN]), 3, 2).unwrap_err().contains("reward 1 is NaN"));
        assert!(fits(&reply(3, vec![f32::INFINITY, 0.0]), 3, 2).unwrap_err().contains("reward 0 is inf"));
    }
}
