//! The messages between processes. Each has one meaning, documented here, and one envelope
//! kind (see [`crate::codec`]).

use serde::{Deserialize, Serialize};

use crate::codec::{Kind, Message};
use crate::floats::Floats;
use crate::keys::Role;
use crate::snapshot::PolicySnapshot;

/// Per-step flag: the step ended its episode in a terminal state (do not bootstrap).
pub const TERMINATED: u8 = 1;
/// Per-step flag: the step limit cut the episode (bootstrap from the final observation).
pub const TRUNCATED: u8 = 2;

/// A contiguous piece of one environment's experience, produced with one policy version.
///
/// Steps are in order; an actor numbers its chunks per environment with `seq`, from 0 at each
/// process start (`incarnation`), so a receiver can tell a gap (lost chunks) from a restart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryChunk {
    /// Run id; chunks of other runs are dropped.
    pub run: String,
    /// Actor process id.
    pub actor: u32,
    /// Random id drawn at each start of the actor process.
    pub incarnation: u64,
    /// Environment index within the actor.
    pub env: u32,
    /// Chunk number within (incarnation, env), from 0.
    pub seq: u64,
    /// Steps and finished episodes of this (incarnation, env) stream before this chunk, so a
    /// receiver knows exactly how much a sequence gap lost.
    pub first_step: u64,
    pub first_episode: u64,
    /// Version of the policy that chose every action of the chunk.
    pub policy_version: u64,
    pub obs_dim: u32,
    pub act_dim: u32,
    /// Observations the actions were taken in, `steps * obs_dim`.
    pub obs: Floats,
    /// Actions as sampled (before the environment's clipping), `steps * act_dim`.
    pub actions: Floats,
    /// Log-probability of each action under the policy that chose it.
    pub log_probs: Floats,
    /// Reward of each step.
    pub rewards: Floats,
    /// Per step: [`TERMINATED`] and [`TRUNCATED`] bits.
    pub flags: Vec<u8>,
    /// The final observation of every step that ended its episode (terminated or truncated),
    /// in order, `dones * obs_dim`: truncated steps bootstrap from it, and so may reward
    /// signals that treat terminations as non-terminal.
    pub final_obs: Floats,
    /// The observation after the last step, for bootstrapping when the episode goes on in the
    /// next chunk, `obs_dim` floats.
    pub next_obs: Floats,
    /// The acting policy's memory before the chunk's first step, `memory_size` floats (empty
    /// for a policy without memory): where the learner's first sequence of the chunk starts.
    pub memory: Floats,
}

impl TrajectoryChunk {
    pub fn steps(&self) -> usize {
        self.rewards.len()
    }
}

/// What is wrong with a chunk that decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidChunk {
    #[error("observation size {found}, the run uses {expected}")]
    ObsDim { found: u32, expected: u32 },
    #[error("action size {found}, the run uses {expected}")]
    ActDim { found: u32, expected: u32 },
    #[error("field {field} holds {found} values where {expected} were expected")]
    Length { field: &'static str, found: usize, expected: usize },
    #[error("field {field} holds a non-finite value at index {index}")]
    NonFinite { field: &'static str, index: usize },
    #[error("step {step} has invalid flags {flags:#04x}")]
    Flags { step: usize, flags: u8 },
    #[error("the chunk holds no steps")]
    Empty,
}

impl InvalidChunk {
    /// A short, stable name for counting drops by reason.
    pub fn reason(&self) -> &'static str {
        match self {
            InvalidChunk::ObsDim { .. } | InvalidChunk::ActDim { .. } | InvalidChunk::Length { .. } => {
                "shape"
            }
            InvalidChunk::NonFinite { .. } => "non_finite",
            InvalidChunk::Flags { .. } => "flags",
            InvalidChunk::Empty => "empty",
        }
    }
}

impl TrajectoryChunk {
    /// Checks shapes against the run's sizes and that every float is finite, so that receivers
    /// can drop and count bad chunks before they reach a learner. `memory_size` is the run's
    /// policy's (0 without memory).
    pub fn validate(&self, obs_dim: u32, act_dim: u32, memory_size: usize) -> Result<(), InvalidChunk> {
        if self.obs_dim != obs_dim {
            return Err(InvalidChunk::ObsDim { found: self.obs_dim, expected: obs_dim });
        }
        if self.act_dim != act_dim {
            return Err(InvalidChunk::ActDim { found: self.act_dim, expected: act_dim });
        }
        let n = self.steps();
        if n == 0 {
            return Err(InvalidChunk::Empty);
        }
        let (od, ad) = (obs_dim as usize, act_dim as usize);
        let dones = self.flags.iter().filter(|f| **f != 0).count();
        let fields: [(&'static str, &Floats, usize); 7] = [
            ("obs", &self.obs, n * od),
            ("actions", &self.actions, n * ad),
            ("log_probs", &self.log_probs, n),
            ("rewards", &self.rewards, n),
            ("final_obs", &self.final_obs, dones * od),
            ("next_obs", &self.next_obs, od),
            ("memory", &self.memory, memory_size),
        ];
        if self.flags.len() != n {
            return Err(InvalidChunk::Length { field: "flags", found: self.flags.len(), expected: n });
        }
        if let Some(step) = self.flags.iter().position(|f| f & !(TERMINATED | TRUNCATED) != 0) {
            return Err(InvalidChunk::Flags { step, flags: self.flags[step] });
        }
        for (field, values, expected) in fields {
            if values.len() != expected {
                return Err(InvalidChunk::Length { field, found: values.len(), expected });
            }
            if let Some(index) = values.first_non_finite() {
                return Err(InvalidChunk::NonFinite { field, index });
            }
        }
        Ok(())
    }
}

/// A new policy, broadcast by the learner after an update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyUpdate {
    pub run: String,
    pub snapshot: PolicySnapshot,
}

/// A batch of steps for the discriminator to score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreRequest {
    pub run: String,
    /// Chosen by the requester, echoed in the reply.
    pub request_id: u64,
    pub obs_dim: u32,
    pub act_dim: u32,
    /// `steps * obs_dim` observations (raw: the discriminator normalises them itself).
    pub obs: Floats,
    /// `steps * act_dim` actions.
    pub actions: Floats,
}

/// The discriminator's rewards for a [`ScoreRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreReply {
    pub request_id: u64,
    /// Version (training steps) of the discriminator that scored.
    pub discriminator_version: u64,
    /// One GAIL reward per step.
    pub rewards: Floats,
}

/// What a process says about itself when it joins; peers compare it with their own.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hello {
    pub protocol_version: u16,
    pub run: String,
    pub role: Role,
    pub id: u32,
    pub incarnation: u64,
    pub obs_dim: u32,
    pub act_dim: u32,
    /// Hash of the resolved scene config the process runs.
    pub config_hash: u64,
}

/// A peer refused a [`Hello`]: the first field that differs, with both sides' values.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
#[error("{field} differs: ours is {ours}, theirs is {theirs}")]
pub struct Rejection {
    pub field: String,
    pub ours: String,
    pub theirs: String,
}

impl Hello {
    /// Compares a peer's hello with ours; the rejection names both values.
    pub fn check(&self, theirs: &Hello) -> Result<(), Rejection> {
        let fields: [(&str, String, String); 5] = [
            ("protocol_version", self.protocol_version.to_string(), theirs.protocol_version.to_string()),
            ("run", self.run.clone(), theirs.run.clone()),
            ("obs_dim", self.obs_dim.to_string(), theirs.obs_dim.to_string()),
            ("act_dim", self.act_dim.to_string(), theirs.act_dim.to_string()),
            ("config_hash", format!("{:016x}", self.config_hash), format!("{:016x}", theirs.config_hash)),
        ];
        match fields.into_iter().find(|(_, a, b)| a != b) {
            Some((field, ours, theirs)) => Err(Rejection { field: field.into(), ours, theirs }),
            None => Ok(()),
        }
    }
}

/// The learner's permission for an actor's environment stream to send chunks up to (not
/// including) `until_seq`: the application window that bounds what is in flight (Zenoh's Block
/// congestion control alone would let a stalled learner stall a router).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Credit {
    pub run: String,
    pub actor: u32,
    pub incarnation: u64,
    pub env: u32,
    pub until_seq: u64,
    /// The learner's policy version when it granted: an actor holding an older one has missed
    /// a broadcast and fetches the current policy.
    pub policy_version: u64,
}

/// What one environment stream of an actor has published: the actor's own count, against which
/// the learner's books are checked. `chunks` is the next chunk's `seq`, so the stream's first
/// chunk is the one with `seq` 0 and its last the one with `seq` `chunks - 1`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamTally {
    pub env: u32,
    pub chunks: u64,
    pub steps: u64,
    /// Finished episodes (terminated or truncated).
    pub episodes: u64,
}

/// An actor's ledger: per stream what it has published so far. Sent once a second, and with
/// `last` when the actor leaves (told to stop, or shut down): its streams end there, and what a
/// learner has not received of them by then was lost at their tail.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ledger {
    pub run: String,
    pub actor: u32,
    pub incarnation: u64,
    pub last: bool,
    pub streams: Vec<StreamTally>,
}

/// Control of a whole run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Control {
    /// Every process finishes what it is doing and exits.
    Stop { reason: String },
    /// The learner heard nothing from this actor incarnation for longer than its lease and
    /// dropped it: the actor discards what it holds, fetches the current policy and goes on
    /// under a new incarnation. Sent again whenever a chunk of the dropped incarnation arrives.
    LeaseExpired { actor: u32, incarnation: u64 },
}

/// Ties each message type to its envelope kind and the protocol version its layout dates from.
macro_rules! kinds {
    ($($ty:ty => $kind:ident since $since:literal),* $(,)?) => {
        $(impl Message for $ty {
            const KIND: Kind = Kind::$kind;
            const SINCE: u16 = $since;
        })*
    };
}

kinds! {
    // Version 5 added the memory before the chunk.
    TrajectoryChunk => Trajectory since 5,
    // Version 5 added the policy's memory (peers of one run speak one version).
    PolicyUpdate => PolicyUpdate since 5,
    ScoreRequest => ScoreRequest since 2,
    ScoreReply => ScoreReply since 2,
    Hello => Hello since 2,
    Rejection => Rejection since 2,
    // Version 3 added a variant: a version 2 body (a stop) still reads the same.
    Control => Control since 2,
    Credit => Credit since 3,
    Ledger => Ledger since 3,
}
