//! A ring buffer of transitions for off-policy learning, stored raw (observations are
//! normalised when sampled, with the statistics of that moment).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Replay {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    /// Index the next transition is written to.
    head: usize,
    len: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    /// 1 when the transition ended in a terminal state (no bootstrap), else 0.
    terminals: Vec<f32>,
    next_obs: Vec<f32>,
}

/// A sampled minibatch, row-major.
pub struct Batch {
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminals: Vec<f32>,
    pub next_obs: Vec<f32>,
}

impl Replay {
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            capacity,
            obs_dim,
            act_dim,
            head: 0,
            len: 0,
            obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity * act_dim],
            rewards: vec![0.0; capacity],
            terminals: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Stores one transition, overwriting the oldest when full. `next_obs` is the observation
    /// the action led to (the final one when the episode was truncated).
    pub fn push(&mut self, obs: &[f32], action: &[f32], reward: f32, terminal: bool, next_obs: &[f32]) {
        let (od, ad, i) = (self.obs_dim, self.act_dim, self.head);
        self.obs[i * od..(i + 1) * od].copy_from_slice(obs);
        self.actions[i * ad..(i + 1) * ad].copy_from_slice(action);
        self.rewards[i] = reward;
        self.terminals[i] = if terminal { 1.0 } else { 0.0 };
        self.next_obs[i * od..(i + 1) * od].copy_from_slice(next_obs);
        self.head = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// The transitions at `indices` (each below `len()`).
    pub fn gather(&self, indices: &[usize]) -> Batch {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let mut b = Batch {
            obs: Vec::with_capacity(indices.len() * od),
            actions: Vec::with_capacity(indices.len() * ad),
            rewards: Vec::with_capacity(indices.len()),
            terminals: Vec::with_capacity(indices.len()),
            next_obs: Vec::with_capacity(indices.len() * od),
        };
        for &i in indices {
            b.obs.extend_from_slice(&self.obs[i * od..(i + 1) * od]);
            b.actions.extend_from_slice(&self.actions[i * ad..(i + 1) * ad]);
            b.rewards.push(self.rewards[i]);
            b.terminals.push(self.terminals[i]);
            b.next_obs.extend_from_slice(&self.next_obs[i * od..(i + 1) * od]);
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_buffer_overwrites_the_oldest() {
        let mut r = Replay::new(3, 1, 1);
        for i in 0..5 {
            r.push(&[i as f32], &[0.0], i as f32, i == 4, &[i as f32 + 1.0]);
        }
        assert_eq!(r.len(), 3);
        let b = r.gather(&[0, 1, 2]);
        // Slots 0 and 1 were overwritten by transitions 3 and 4.
        assert_eq!(b.rewards, [3.0, 4.0, 2.0]);
        assert_eq!(b.terminals, [0.0, 1.0, 0.0]);
        assert_eq!(b.next_obs, [4.0, 5.0, 3.0]);
    }
}
