//! What on-policy learners consume: contiguous steps of one environment, in order.

use mag_protocol::message::{TERMINATED, TRUNCATED, TrajectoryChunk};

/// Steps of one environment in order, with one reward per step and signal. Episodes may begin
/// and end inside it (flags); the steps after a done step belong to the next episode.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Segment {
    /// `steps * obs_dim` raw observations.
    pub obs: Vec<f32>,
    /// `steps * act_dim` actions as sampled (before the environment's clipping).
    pub actions: Vec<f32>,
    /// `steps * signals` rewards, step-major: the extrinsic reward first, then e.g. GAIL.
    pub rewards: Vec<f32>,
    /// Per step: [`TERMINATED`] / [`TRUNCATED`] bits.
    pub flags: Vec<u8>,
    /// Final observation of every step that ended its episode, in order.
    pub final_obs: Vec<f32>,
    /// Observation after the last step, to bootstrap from when the episode goes on.
    pub next_obs: Vec<f32>,
    /// The acting policy's memory before the first step (empty for a policy without memory).
    pub memory: Vec<f32>,
}

impl Segment {
    pub fn steps(&self) -> usize {
        self.flags.len()
    }

    /// A segment from a (validated) trajectory chunk, with its extrinsic reward as the only
    /// signal; further signals are appended with [`Segment::add_signal`].
    pub fn from_chunk(c: &TrajectoryChunk) -> Self {
        Self {
            obs: c.obs.to_vec(),
            actions: c.actions.to_vec(),
            rewards: c.rewards.to_vec(),
            flags: c.flags.clone(),
            final_obs: c.final_obs.to_vec(),
            next_obs: c.next_obs.to_vec(),
            memory: c.memory.to_vec(),
        }
    }

    /// Appends one reward per step as a further signal.
    pub fn add_signal(&mut self, rewards: &[f32]) {
        let n = self.steps();
        assert_eq!(rewards.len(), n, "one reward per step");
        let s = self.rewards.len() / n.max(1);
        let mut out = Vec::with_capacity(n * (s + 1));
        for (t, r) in rewards.iter().enumerate() {
            out.extend_from_slice(&self.rewards[t * s..(t + 1) * s]);
            out.push(*r);
        }
        self.rewards = out;
    }

    /// True when the last step ended its episode, so `next_obs` starts a new one.
    pub fn ends_episode(&self) -> bool {
        self.flags.last().is_some_and(|f| f & (TERMINATED | TRUNCATED) != 0)
    }
}
