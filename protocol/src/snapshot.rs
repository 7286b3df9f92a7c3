//! The policy snapshot: everything an actor needs to act, and the pure-Rust forward pass every
//! process computes identically (no tensor library).
//!
//! Network: observation -> normalise ((o - mean) / std, clamped to +-clip) -> hidden layers with
//! an activation -> optionally an LSTM ([`Memory`], where ML-Agents puts it: after the whole
//! encoder) -> a linear output layer read by the [`Head`]: the Gaussian mean with a
//! state-independent log standard deviation per action (PPO), mean and log-std of a Gaussian
//! squashed by tanh (SAC), or the mean with generalized state-dependent exploration (gSDE),
//! whose noise is a linear function of the features the output layer reads (the last hidden
//! layer, or the LSTM's output; see [`crate::exploration`]).
//! Weights are flat f32, layer after layer: the weight matrix `[inputs][outputs]` row-major, then
//! the bias `[outputs]`; the LSTM's come between the last hidden layer's and the output layer's
//! (see [`Memory`]). Saved to a file, the snapshot is the trained controller a vehicle runs.

use std::path::{Path, PathBuf};

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::codec::{self, CodecError, Kind, Message};
use crate::floats::Floats;

/// Widest layer or observation a snapshot may have.
pub const MAX_WIDTH: u32 = 4096;
const HALF_LN_2PI: f32 = 0.918_938_5;
/// Keeps log(1 - tanh(u)^2) finite at saturation (as the SAC learner).
const SQUASH_EPS: f32 = 1e-6;

/// The hidden layers' activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    Tanh,
    Relu,
    /// x * sigmoid(x), as ML-Agents uses.
    Swish,
}

/// How the output layer's values become an action distribution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Head {
    /// Output = mean; the action is mean + exp(log_std) * noise (unbounded; the environment
    /// clips it). `log_std` holds one value per action.
    Gaussian,
    /// Output = [mean, s] per action; log-std = lo + (hi - lo) (tanh(s) + 1) / 2; the action is
    /// tanh(mean + exp(log-std) * noise), its deterministic version tanh(mean). `log_std` is empty.
    Squashed { log_std_min: f32, log_std_max: f32 },
    /// gSDE (Raffin et al. 2021): output = mean; with the last hidden layer's values `phi` the
    /// action is mean + phi W, W `[latent][act]` drawn with entries N(0, exp(log_std)^2) and kept
    /// for `resample_every` steps of an environment (0: for the whole episode) and redrawn at
    /// every episode start. Its marginal is N(mean, sigma^2) with
    /// sigma_j^2 = sum_i phi_i^2 exp(2 log_std_ij) + 1e-6. `log_std` holds `[latent][act]`
    /// values, row-major. With `squashed` the action is tanh of that, as [`Head::Squashed`].
    StateDependent { resample_every: u32, squashed: bool },
}

/// A recurrent layer between the hidden layers and the output layer: an LSTM (Hochreiter and
/// Schmidhuber 1997, with a forget gate and no peepholes, as PyTorch's and ML-Agents') with
/// `size / 2` units. Each environment's memory is `size` floats, the hidden state h then the
/// cell state c, zero at an episode start. One step, with x the last hidden layer's values:
/// `z = x Wx + h Wh + b`, read as four blocks of `size / 2` in the order input, forget, cell,
/// output (PyTorch's); `c' = sigmoid(z_f) c + sigmoid(z_i) tanh(z_c)`,
/// `h' = sigmoid(z_o) tanh(c')`; the output layer (and gSDE's noise) reads h'. Weights: `Wx`
/// `[inputs][2 size]`, `Wh` `[size / 2][2 size]`, `b` `[2 size]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Memory {
    /// Floats of memory per environment (hidden and cell state together, ML-Agents'
    /// `memory_size`): even, 2..=2 * [`MAX_WIDTH`].
    pub size: u32,
}

impl Memory {
    /// The LSTM's units (the width of h and of c).
    pub fn units(&self) -> usize {
        self.size as usize / 2
    }

    /// Weights and biases of the LSTM for `inputs` input values.
    pub fn parameter_count(&self, inputs: usize) -> usize {
        let u = self.units();
        (inputs + u + 1) * 4 * u
    }
}

/// Added to gSDE's variance so that a zero feature vector keeps a density (SB3's epsilon).
pub const SDE_VARIANCE_EPS: f32 = 1e-6;

/// A policy at one version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicySnapshot {
    /// Learner updates that produced it; actors tag their samples with it.
    pub version: u64,
    pub obs_dim: u32,
    pub act_dim: u32,
    /// Widths of the hidden layers.
    pub hidden: Vec<u32>,
    pub activation: Activation,
    /// The recurrent layer, if the policy has memory.
    pub memory: Option<Memory>,
    pub head: Head,
    /// Observation normaliser: running mean and standard deviation (eps included), and the
    /// clamp applied after normalising.
    pub obs_mean: Floats,
    pub obs_std: Floats,
    pub obs_clip: f32,
    /// All layers' weights and biases, see the module docs.
    pub weights: Floats,
    /// Log standard deviation of the Gaussian, per action (empty for a squashed head, per
    /// feature and action for a state-dependent one).
    pub log_std: Floats,
}

impl Message for PolicySnapshot {
    const KIND: Kind = Kind::PolicySnapshot;
    const SINCE: u16 = 2;

    fn decode_body(version: u16, body: &[u8]) -> Result<(Self, usize), CodecError> {
        if version >= 5 {
            return codec::decode_serde(body);
        }
        let (s, used) = codec::decode_serde::<FeedForwardSnapshot>(body)?;
        let snapshot = PolicySnapshot {
            version: s.version,
            obs_dim: s.obs_dim,
            act_dim: s.act_dim,
            hidden: s.hidden,
            activation: s.activation,
            memory: None,
            head: s.head,
            obs_mean: s.obs_mean,
            obs_std: s.obs_std,
            obs_clip: s.obs_clip,
            weights: s.weights,
            log_std: s.log_std,
        };
        Ok((snapshot, used))
    }
}

/// The layout of policy files before protocol version 5, which had no memory: the committed
/// report's policies and every file trained before it still load.
#[derive(Deserialize)]
struct FeedForwardSnapshot {
    version: u64,
    obs_dim: u32,
    act_dim: u32,
    hidden: Vec<u32>,
    activation: Activation,
    head: Head,
    obs_mean: Floats,
    obs_std: Floats,
    obs_clip: f32,
    weights: Floats,
    log_std: Floats,
}

/// A snapshot whose parts do not fit together.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidSnapshot {
    #[error("{what} is {found}, it must be 1..={MAX_WIDTH}")]
    Width { what: &'static str, found: u32 },
    #[error("{what} holds {found} values, the architecture needs {expected}")]
    Length { what: &'static str, found: usize, expected: usize },
    #[error("{what} holds a non-finite value at index {index}")]
    NonFinite { what: &'static str, index: usize },
    #[error("obs_std must be > 0 everywhere (index {index} is {value})")]
    Std { index: usize, value: f32 },
    #[error("obs_clip must be > 0, got {0}")]
    Clip(f32),
    #[error("squashed head bounds [{0}, {1}] are not a finite range")]
    Bounds(f32, f32),
    #[error("a state-dependent head needs at least one hidden layer or a memory for its features")]
    NoFeatures,
    #[error("memory size is {0}, it must be even and 2..={max}", max = 2 * MAX_WIDTH)]
    MemorySize(u32),
}

/// A snapshot file that could not be read or written, with the file named.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotFileError {
    #[error("policy file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("policy file {}: {source}", path.display())]
    Codec {
        path: PathBuf,
        #[source]
        source: CodecError,
    },
    #[error("policy file {}: {source}", path.display())]
    Invalid {
        path: PathBuf,
        #[source]
        source: InvalidSnapshot,
    },
}

/// Buffers for the forward pass, reused across calls so that acting does not allocate.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
    head: Vec<f32>,
    /// The LSTM's gate inputs, and the batched pass's hidden and cell states feature-major.
    gates: Vec<f32>,
    h: Vec<f32>,
    c: Vec<f32>,
}

/// How many observations the batched pass computes together.
pub const BATCH: usize = 16;

impl PolicySnapshot {
    /// Values the output layer produces per observation.
    fn output_layer_width(&self) -> usize {
        match self.head {
            Head::Gaussian | Head::StateDependent { .. } => self.act_dim as usize,
            Head::Squashed { .. } => 2 * self.act_dim as usize,
        }
    }

    /// Width of the values the output layer reads: the LSTM's units, the last hidden layer, or
    /// the observation.
    fn feature_width(&self) -> usize {
        match (self.memory, self.hidden.last()) {
            (Some(m), _) => m.units(),
            (None, Some(&h)) => h as usize,
            (None, None) => self.obs_dim as usize,
        }
    }

    /// Width of gSDE's features (the values the output layer reads), 0 for other heads.
    pub fn latent_width(&self) -> usize {
        match self.head {
            Head::StateDependent { .. } => self.feature_width(),
            _ => 0,
        }
    }

    /// Floats of memory per environment, 0 for a feed-forward policy.
    pub fn memory_size(&self) -> usize {
        self.memory.map_or(0, |m| m.size as usize)
    }

    /// Values per observation in a row of [`PolicySnapshot::head_outputs`]: the output layer's,
    /// then for a state-dependent head the features its noise is made from.
    pub fn out_width(&self) -> usize {
        self.output_layer_width() + self.latent_width()
    }

    /// The hidden layers' shapes (inputs, outputs), first layer first.
    pub fn hidden_layers(&self) -> Vec<(usize, usize)> {
        let mut widths = vec![self.obs_dim as usize];
        widths.extend(self.hidden.iter().map(|&h| h as usize));
        widths.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// The output layer's shape (inputs, outputs).
    pub fn output_layer(&self) -> (usize, usize) {
        (self.feature_width(), self.output_layer_width())
    }

    /// Inputs of the LSTM: the last hidden layer's width, or the observation's.
    fn memory_inputs(&self) -> usize {
        self.hidden.last().map_or(self.obs_dim as usize, |&h| h as usize)
    }

    /// Number of weights and biases the architecture needs.
    pub fn parameter_count(&self) -> usize {
        let (i, o) = self.output_layer();
        let lstm = self.memory.map_or(0, |m| m.parameter_count(self.memory_inputs()));
        self.hidden_layers().iter().map(|(i, o)| i * o + o).sum::<usize>() + lstm + i * o + o
    }

    /// Checks that every part fits the architecture and every value is finite.
    pub fn validate(&self) -> Result<(), InvalidSnapshot> {
        let width = |what, v: u32| {
            if (1..=MAX_WIDTH).contains(&v) { Ok(()) } else { Err(InvalidSnapshot::Width { what, found: v }) }
        };
        width("obs_dim", self.obs_dim)?;
        width("act_dim", self.act_dim)?;
        for &h in &self.hidden {
            width("a hidden width", h)?;
        }
        if let Some(Memory { size }) = self.memory
            && (!size.is_multiple_of(2) || !(2..=2 * MAX_WIDTH).contains(&size))
        {
            return Err(InvalidSnapshot::MemorySize(size));
        }
        let (od, ad) = (self.obs_dim as usize, self.act_dim as usize);
        let log_stds = match self.head {
            Head::Gaussian => ad,
            Head::Squashed { .. } => 0,
            Head::StateDependent { .. } if self.hidden.is_empty() && self.memory.is_none() => {
                return Err(InvalidSnapshot::NoFeatures);
            }
            Head::StateDependent { .. } => self.latent_width() * ad,
        };
        let parts: [(&'static str, &Floats, usize); 4] = [
            ("obs_mean", &self.obs_mean, od),
            ("obs_std", &self.obs_std, od),
            ("weights", &self.weights, self.parameter_count()),
            ("log_std", &self.log_std, log_stds),
        ];
        if let Head::Squashed { log_std_min: lo, log_std_max: hi } = self.head
            && !(lo.is_finite() && hi.is_finite() && lo < hi)
        {
            return Err(InvalidSnapshot::Bounds(lo, hi));
        }
        for (what, v, expected) in parts {
            if v.len() != expected {
                return Err(InvalidSnapshot::Length { what, found: v.len(), expected });
            }
            if let Some(index) = v.first_non_finite() {
                return Err(InvalidSnapshot::NonFinite { what, index });
            }
        }
        if let Some(index) = self.obs_std.iter().position(|&s| s <= 0.0) {
            return Err(InvalidSnapshot::Std { index, value: self.obs_std[index] });
        }
        if self.obs_clip.is_nan() || self.obs_clip <= 0.0 {
            return Err(InvalidSnapshot::Clip(self.obs_clip));
        }
        Ok(())
    }

    fn normalise_into(&self, obs: &[f32], out: &mut Vec<f32>) {
        out.clear();
        let c = self.obs_clip;
        out.extend(
            obs.iter()
                .zip(self.obs_mean.iter())
                .zip(self.obs_std.iter())
                .map(|((o, m), s)| ((o - m) / s).clamp(-c, c)),
        );
    }

    /// The deterministic action for one observation (the mean, squashed for a squashed head),
    /// written into `out` (`act_dim` floats). `memory` is the environment's
    /// ([`PolicySnapshot::memory_size`] floats, empty without memory), advanced by one step.
    pub fn mean_action(&self, obs: &[f32], memory: &mut [f32], out: &mut [f32], scratch: &mut Scratch) {
        assert_eq!(out.len(), self.act_dim as usize, "action size");
        self.head_output(obs, memory, scratch);
        self.deterministic(&scratch.head, out);
    }

    /// One observation's row (see [`PolicySnapshot::out_width`]), left in `scratch.head`.
    fn head_output(&self, obs: &[f32], memory: &mut [f32], scratch: &mut Scratch) {
        assert_eq!(obs.len(), self.obs_dim as usize, "observation size");
        assert_eq!(memory.len(), self.memory_size(), "memory size");
        let Scratch { a, b, head, gates, .. } = scratch;
        self.normalise_into(obs, a);
        let mut params = Params { weights: &self.weights, offset: 0 };
        for (inputs, outputs) in self.hidden_layers() {
            let (w, bias) = params.layer(inputs, outputs);
            b.clear();
            b.extend_from_slice(bias);
            kernels::affine(a, w, b);
            kernels::activate(self.activation, b);
            std::mem::swap(a, b);
        }
        if let Some(m) = self.memory {
            let u = m.units();
            let (wx, wh, bias) = params.lstm(a.len(), u);
            let (h, c) = memory.split_at_mut(u);
            gates.clear();
            gates.extend_from_slice(bias);
            kernels::affine(a, wx, gates);
            kernels::affine(h, wh, gates);
            kernels::lstm(gates, c, h);
            a.clear();
            a.extend_from_slice(h);
        }
        let (inputs, outputs) = self.output_layer();
        let (w, bias) = params.layer(inputs, outputs);
        b.clear();
        b.extend_from_slice(bias);
        kernels::affine(a, w, b);
        head.clear();
        head.extend_from_slice(b);
        head.extend_from_slice(&a[..self.latent_width()]);
    }

    /// Whether actions are tanh of the Gaussian sample.
    pub fn squashed(&self) -> bool {
        matches!(self.head, Head::Squashed { .. } | Head::StateDependent { squashed: true, .. })
    }

    /// The deterministic action from one observation's row.
    fn deterministic(&self, raw: &[f32], out: &mut [f32]) {
        let ad = self.act_dim as usize;
        if self.squashed() {
            out.iter_mut().zip(&raw[..ad]).for_each(|(o, m)| *o = m.tanh());
        } else {
            out.copy_from_slice(&raw[..ad]);
        }
    }

    /// Deterministic actions for `n = obs.len() / obs_dim` observations, written into `out`
    /// (`n * act_dim` floats); `memory` holds the environments' memories one after the other
    /// (`n * memory_size()` floats).
    pub fn mean_actions(&self, obs: &[f32], memory: &mut [f32], out: &mut [f32], scratch: &mut Scratch) {
        let (od, ad, ow) = (self.obs_dim as usize, self.act_dim as usize, self.out_width());
        assert_eq!(out.len(), obs.len() / od * ad, "action batch size");
        let mut raw = std::mem::take(&mut scratch.head);
        raw.resize(obs.len() / od * ow, 0.0);
        self.head_outputs(obs, memory, &mut raw, scratch);
        for (r, o) in raw.chunks_exact(ow).zip(out.chunks_exact_mut(ad)) {
            self.deterministic(r, o);
        }
        scratch.head = raw;
    }

    /// Rows (see [`PolicySnapshot::out_width`]) for `n = obs.len() / obs_dim` observations,
    /// written into `out` (`n * out_width()` floats), each environment's memory in `memory`
    /// (`n * memory_size()` floats) advanced by one step; [`PolicySnapshot::sample_from`] or an
    /// [`crate::exploration::Exploration`] turns each row into an action. Observations are taken
    /// [`BATCH`] at a time with activations laid out feature-major, so each weight is read once
    /// per batch and the arithmetic runs across observations in vector registers.
    pub fn head_outputs(&self, obs: &[f32], memory: &mut [f32], out: &mut [f32], scratch: &mut Scratch) {
        let (od, ad, lw, ms) =
            (self.obs_dim as usize, self.output_layer_width(), self.latent_width(), self.memory_size());
        let rw = ad + lw;
        assert_eq!(obs.len() % od, 0, "observation batch size");
        let n = obs.len() / od;
        assert_eq!(out.len(), n * rw, "output batch size");
        assert_eq!(memory.len(), n * ms, "memory batch size");
        // Full batches through the batched kernel; the few rows left over one at a time, which
        // costs less than padding them to a whole batch (an actor with one environment would
        // otherwise compute 16 rows per step).
        let full = n / BATCH * BATCH;
        for r in full..n {
            self.head_output(&obs[r * od..(r + 1) * od], &mut memory[r * ms..(r + 1) * ms], scratch);
            out[r * rw..(r + 1) * rw].copy_from_slice(&scratch.head);
        }
        let Scratch { a, b, gates, h, c, .. } = scratch;
        let cl = self.obs_clip;
        for start in (0..full).step_by(BATCH) {
            a.clear();
            a.resize(od * BATCH, 0.0);
            for r in 0..BATCH {
                let o = &obs[(start + r) * od..(start + r + 1) * od];
                for (f, v) in o.iter().enumerate() {
                    a[f * BATCH + r] = ((v - self.obs_mean[f]) / self.obs_std[f]).clamp(-cl, cl);
                }
            }
            let mut params = Params { weights: &self.weights, offset: 0 };
            let mut width = od;
            for (inputs, outputs) in self.hidden_layers() {
                let (w, bias) = params.layer(inputs, outputs);
                b.clear();
                b.extend(bias.iter().flat_map(|&v| std::iter::repeat_n(v, BATCH)));
                kernels::affine_batch(a, w, b, inputs, outputs);
                kernels::activate(self.activation, b);
                std::mem::swap(a, b);
                width = outputs;
            }
            if let Some(m) = self.memory {
                let u = m.units();
                let (wx, wh, bias) = params.lstm(width, u);
                let rows = &mut memory[start * ms..(start + BATCH) * ms];
                h.clear();
                h.resize(u * BATCH, 0.0);
                c.clear();
                c.resize(u * BATCH, 0.0);
                for (r, state) in rows.chunks_exact(ms).enumerate() {
                    for j in 0..u {
                        h[j * BATCH + r] = state[j];
                        c[j * BATCH + r] = state[u + j];
                    }
                }
                gates.clear();
                gates.extend(bias.iter().flat_map(|&v| std::iter::repeat_n(v, BATCH)));
                kernels::affine_batch(a, wx, gates, width, 4 * u);
                kernels::affine_batch(h, wh, gates, u, 4 * u);
                kernels::lstm(gates, c, h);
                for (r, state) in rows.chunks_exact_mut(ms).enumerate() {
                    for j in 0..u {
                        state[j] = h[j * BATCH + r];
                        state[u + j] = c[j * BATCH + r];
                    }
                }
                a.clear();
                a.extend_from_slice(h);
            }
            let (inputs, outputs) = self.output_layer();
            let (w, bias) = params.layer(inputs, outputs);
            b.clear();
            b.extend(bias.iter().flat_map(|&v| std::iter::repeat_n(v, BATCH)));
            kernels::affine_batch(a, w, b, inputs, outputs);
            for r in 0..BATCH {
                for j in 0..ad {
                    out[(start + r) * rw + j] = b[j * BATCH + r];
                }
                for j in 0..lw {
                    out[(start + r) * rw + ad + j] = a[j * BATCH + r];
                }
            }
        }
    }

    /// Samples an action for one observation with the caller's RNG, advancing `memory` as
    /// [`PolicySnapshot::mean_action`]; returns the action's log-probability (summed over action
    /// dimensions).
    pub fn sample_action<R: Rng>(
        &self,
        obs: &[f32],
        memory: &mut [f32],
        out: &mut [f32],
        scratch: &mut Scratch,
        rng: &mut R,
    ) -> f32 {
        self.head_output(obs, memory, scratch);
        self.sample_from(&scratch.head, out, rng)
    }
    /// Mean and log-std per action of one observation's output-layer values.
    pub(crate) fn gaussian(&self, raw: &[f32], i: usize) -> (f32, f32) {
        let ad = self.act_dim as usize;
        match self.head {
            Head::Gaussian => (raw[i], self.log_std[i]),
            Head::Squashed { log_std_min: lo, log_std_max: hi } => {
                let s = raw[ad + i];
                (raw[i], lo + 0.5 * (hi - lo) * (s.tanh() + 1.0))
            }
            Head::StateDependent { .. } => {
                let var: f32 = raw[ad..]
                    .iter()
                    .enumerate()
                    .map(|(k, phi)| phi * phi * (2.0 * self.log_std[k * ad + i]).exp())
                    .sum();
                (raw[i], 0.5 * (var + SDE_VARIANCE_EPS).ln())
            }
        }
    }

    /// Samples an action from one observation's row (of [`PolicySnapshot::head_outputs`]) with
    /// fresh noise; returns its log-probability. For a state-dependent head that is a new noise
    /// matrix for this step alone: [`crate::exploration::Exploration`] keeps one per
    /// environment.
    pub fn sample_from<R: Rng>(&self, raw: &[f32], action: &mut [f32], rng: &mut R) -> f32 {
        let mut logp = 0.0;
        for (i, a) in action.iter_mut().enumerate() {
            let (m, ls) = self.gaussian(raw, i);
            let eps: f32 = rng.sample(rand_distr::StandardNormal);
            *a = m + ls.exp() * eps;
            logp += -0.5 * eps * eps - ls - HALF_LN_2PI;
            logp += self.squash(a);
        }
        logp
    }

    /// For a squashed head: replaces the Gaussian sample `u` by tanh(u) and returns the
    /// log-density correction -ln(1 - tanh(u)^2); 0 and `u` unchanged otherwise.
    pub(crate) fn squash(&self, u: &mut f32) -> f32 {
        if !self.squashed() {
            return 0.0;
        }
        *u = u.tanh();
        -(1.0 - *u * *u + SQUASH_EPS).ln()
    }

    /// Log-probability of `action` given one observation's output-layer values.
    pub fn log_prob(&self, raw: &[f32], action: &[f32]) -> f32 {
        action
            .iter()
            .enumerate()
            .map(|(i, &a)| {
                let (m, ls) = self.gaussian(raw, i);
                let (u, correction) = if self.squashed() {
                    let a = a.clamp(-1.0 + 1e-6, 1.0 - 1e-6);
                    (a.atanh(), (1.0 - a * a + SQUASH_EPS).ln())
                } else {
                    (a, 0.0)
                };
                let z = (u - m) / ls.exp();
                -0.5 * z * z - ls - HALF_LN_2PI - correction
            })
            .sum()
    }

    /// Writes the snapshot to a file crash-safely (see [`crate::atomic_file`]).
    pub fn save(&self, path: &Path) -> Result<(), SnapshotFileError> {
        self.validate().map_err(|source| SnapshotFileError::Invalid { path: path.to_owned(), source })?;
        let bytes = codec::encode(self)
            .map_err(|source| SnapshotFileError::Codec { path: path.to_owned(), source })?;
        crate::atomic_file::write(path, &bytes)
            .map_err(|source| SnapshotFileError::Io { path: path.to_owned(), source })
    }

    /// Reads and checks a snapshot file.
    pub fn load(path: &Path) -> Result<Self, SnapshotFileError> {
        let bytes =
            std::fs::read(path).map_err(|source| SnapshotFileError::Io { path: path.to_owned(), source })?;
        let snap: PolicySnapshot = codec::decode(&bytes)
            .map_err(|source| SnapshotFileError::Codec { path: path.to_owned(), source })?;
        snap.validate().map_err(|source| SnapshotFileError::Invalid { path: path.to_owned(), source })?;
        Ok(snap)
    }
}

/// Reads the flat weights layer after layer.
struct Params<'a> {
    weights: &'a [f32],
    offset: usize,
}

impl<'a> Params<'a> {
    fn take(&mut self, n: usize) -> &'a [f32] {
        let out = &self.weights[self.offset..self.offset + n];
        self.offset += n;
        out
    }

    /// A dense layer's weights `[inputs][outputs]` and bias.
    fn layer(&mut self, inputs: usize, outputs: usize) -> (&'a [f32], &'a [f32]) {
        (self.take(inputs * outputs), self.take(outputs))
    }

    /// The LSTM's `Wx`, `Wh` and bias (see [`Memory`]).
    fn lstm(&mut self, inputs: usize, units: usize) -> (&'a [f32], &'a [f32], &'a [f32]) {
        (self.take(inputs * 4 * units), self.take(units * 4 * units), self.take(4 * units))
    }
}

/// The arithmetic of the forward pass, written so that LLVM vectorises it, and compiled a
/// second time for AVX2 + FMA, chosen at run time where the processor has them.
mod kernels {
    use super::Activation;

    /// x * y + acc: one fused instruction where the processor has FMA (the compiler does not
    /// fuse on its own), a multiply and an add elsewhere (a software fused multiply-add would be
    /// far slower).
    #[inline(always)]
    fn madd<const FMA: bool>(x: f32, y: f32, acc: f32) -> f32 {
        if FMA { x.mul_add(y, acc) } else { acc + x * y }
    }

    /// Outputs accumulated in registers at once by the single-observation kernel.
    const LANES: usize = 64;

    /// y += x W, W `[x.len()][y.len()]` row-major. Outputs are taken `LANES` at a time and
    /// accumulated in a fixed-size array over all inputs, which the compiler keeps in vector
    /// registers; the remainder is done the plain way.
    #[inline(always)]
    fn affine_generic<const FMA: bool>(x: &[f32], w: &[f32], y: &mut [f32]) {
        let n = y.len();
        let full = n - n % LANES;
        for j0 in (0..full).step_by(LANES) {
            let mut acc = [0.0f32; LANES];
            acc.copy_from_slice(&y[j0..j0 + LANES]);
            for (i, xi) in x.iter().enumerate() {
                let row = &w[i * n + j0..i * n + j0 + LANES];
                for k in 0..LANES {
                    acc[k] = madd::<FMA>(*xi, row[k], acc[k]);
                }
            }
            y[j0..j0 + LANES].copy_from_slice(&acc);
        }
        if full < n {
            for (i, xi) in x.iter().enumerate() {
                for (yj, wj) in y[full..].iter_mut().zip(&w[i * n + full..(i + 1) * n]) {
                    *yj += xi * wj;
                }
            }
        }
    }

    /// The batched layer, activations feature-major: `y[j][r] += sum_i w[i][j] x[i][r]` for the
    /// `BATCH` observations r, four outputs at a time accumulated in four local arrays (which the
    /// compiler keeps in vector registers across the loop over inputs).
    #[inline(always)]
    fn affine_batch_generic<const FMA: bool>(
        x: &[f32],
        w: &[f32],
        y: &mut [f32],
        inputs: usize,
        outputs: usize,
    ) {
        use super::BATCH;
        let x = &x[..inputs * BATCH];
        for j0 in (0..outputs).step_by(4) {
            let width = 4.min(outputs - j0);
            let load = |jj: usize, y: &[f32]| -> [f32; BATCH] {
                let mut a = [0.0f32; BATCH];
                if jj < width {
                    a.copy_from_slice(&y[(j0 + jj) * BATCH..(j0 + jj + 1) * BATCH]);
                }
                a
            };
            let (mut a0, mut a1, mut a2, mut a3) = (load(0, y), load(1, y), load(2, y), load(3, y));
            for (xi, row) in x.chunks_exact(BATCH).zip(w.chunks_exact(outputs)) {
                let wv = |jj: usize| if jj < width { row[j0 + jj] } else { 0.0 };
                let (w0, w1, w2, w3) = (wv(0), wv(1), wv(2), wv(3));
                for r in 0..BATCH {
                    a0[r] = madd::<FMA>(w0, xi[r], a0[r]);
                    a1[r] = madd::<FMA>(w1, xi[r], a1[r]);
                    a2[r] = madd::<FMA>(w2, xi[r], a2[r]);
                    a3[r] = madd::<FMA>(w3, xi[r], a3[r]);
                }
            }
            for (jj, acc) in [a0, a1, a2, a3].iter().enumerate().take(width) {
                y[(j0 + jj) * BATCH..(j0 + jj + 1) * BATCH].copy_from_slice(acc);
            }
        }
    }

    /// exp(x) for x in [-87, 88] with a relative error near 2e-7: 2^k e^f with the argument
    /// reduced in two parts (Cody-Waite) and a polynomial for e^f, branch-free so that loops
    /// over it vectorise.
    #[inline(always)]
    fn exp(x: f32) -> f32 {
        const LN2_HI: f32 = 0.693_359_4;
        const LN2_LO: f32 = -2.121_944_4e-4;
        let x = x.clamp(-87.0, 88.0);
        // Round to nearest with the 1.5 * 2^23 trick (vectorises without SSE4.1).
        let k = (x * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
        let f = (x - k * LN2_HI) - k * LN2_LO;
        let p = 1.0
            + f * (1.0
                + f * (0.5
                    + f * (1.0 / 6.0
                        + f * (1.0 / 24.0 + f * (1.0 / 120.0 + f * (1.0 / 720.0 + f / 5040.0))))));
        // 2^k from the bits of k + 127 + 2^23, whose low mantissa bits are k + 127: no float to
        // integer conversion, which would not vectorise.
        let biased = (k + (127.0 + 8_388_608.0)).to_bits() & 0x007f_ffff;
        p * f32::from_bits(biased << 23)
    }

    /// tanh within about 1e-7: beyond +-9 it is +-1 in f32.
    #[inline(always)]
    fn tanh(v: f32) -> f32 {
        let e = exp(2.0 * v.clamp(-9.0, 9.0));
        (e - 1.0) / (e + 1.0)
    }

    #[inline(always)]
    fn sigmoid(v: f32) -> f32 {
        1.0 / (1.0 + exp(-v.clamp(-80.0, 80.0)))
    }

    #[inline(always)]
    fn activate_generic(act: Activation, y: &mut [f32]) {
        match act {
            Activation::Tanh => y.iter_mut().for_each(|v| *v = tanh(*v)),
            Activation::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
            Activation::Swish => y.iter_mut().for_each(|v| *v /= 1.0 + exp(-v.clamp(-80.0, 80.0))),
        }
    }

    /// One LSTM step elementwise (see [`super::Memory`]): `gates` holds the blocks input, forget,
    /// cell and output, each as long as `c` and `h`, which it updates. Either one environment's
    /// units, or the batched pass's units x observations feature-major: the arithmetic is the
    /// same per element.
    #[inline(always)]
    fn lstm_generic(gates: &[f32], c: &mut [f32], h: &mut [f32]) {
        let u = c.len();
        let (i, rest) = gates.split_at(u);
        let (f, rest) = rest.split_at(u);
        let (g, o) = rest.split_at(u);
        for (((((c, h), i), f), g), o) in c.iter_mut().zip(h.iter_mut()).zip(i).zip(f).zip(g).zip(o) {
            *c = sigmoid(*f) * *c + sigmoid(*i) * tanh(*g);
            *h = sigmoid(*o) * tanh(*c);
        }
    }

    #[cfg(target_arch = "x86_64")]
    mod avx2 {
        use super::Activation;

        #[target_feature(enable = "avx2,fma")]
        pub fn affine(x: &[f32], w: &[f32], y: &mut [f32]) {
            super::affine_generic::<true>(x, w, y)
        }

        #[target_feature(enable = "avx2,fma")]
        pub fn affine_batch(x: &[f32], w: &[f32], y: &mut [f32], inputs: usize, outputs: usize) {
            super::affine_batch_generic::<true>(x, w, y, inputs, outputs)
        }

        #[target_feature(enable = "avx2,fma")]
        pub fn activate(act: Activation, y: &mut [f32]) {
            super::activate_generic(act, y)
        }

        #[target_feature(enable = "avx2,fma")]
        pub fn lstm(gates: &[f32], c: &mut [f32], h: &mut [f32]) {
            super::lstm_generic(gates, c, h)
        }
    }

    #[cfg(target_arch = "x86_64")]
    fn has_avx2() -> bool {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }

    pub fn affine(x: &[f32], w: &[f32], y: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the processor was just checked to have AVX2 and FMA.
            return unsafe { avx2::affine(x, w, y) };
        }
        affine_generic::<false>(x, w, y)
    }

    pub fn affine_batch(x: &[f32], w: &[f32], y: &mut [f32], inputs: usize, outputs: usize) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the processor was just checked to have AVX2 and FMA.
            return unsafe { avx2::affine_batch(x, w, y, inputs, outputs) };
        }
        affine_batch_generic::<false>(x, w, y, inputs, outputs)
    }

    pub fn activate(act: Activation, y: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the processor was just checked to have AVX2 and FMA.
            return unsafe { avx2::activate(act, y) };
        }
        activate_generic(act, y)
    }

    pub fn lstm(gates: &[f32], c: &mut [f32], h: &mut [f32]) {
        assert!(gates.len() == 4 * c.len() && h.len() == c.len(), "LSTM gate and state sizes");
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the processor was just checked to have AVX2 and FMA.
            return unsafe { avx2::lstm(gates, c, h) };
        }
        lstm_generic(gates, c, h)
    }

    #[cfg(test)]
    mod tests {
        #[test]
        fn exp_matches_the_standard_library() {
            let mut x = -80.0f32;
            while x < 80.0 {
                let (a, b) = (super::exp(x), x.exp());
                assert!(((a - b) / b).abs() < 5e-7, "{x}: {a} vs {b}");
                x += 0.173;
            }
        }

        #[test]
        fn activations_match_their_definitions() {
            for act in [super::Activation::Tanh, super::Activation::Swish, super::Activation::Relu] {
                let xs: Vec<f32> = (-400..400).map(|i| i as f32 * 0.03).collect();
                let mut ys = xs.clone();
                super::activate(act, &mut ys);
                for (x, y) in xs.iter().zip(&ys) {
                    let want = match act {
                        super::Activation::Tanh => x.tanh(),
                        super::Activation::Swish => x / (1.0 + (-x).exp()),
                        super::Activation::Relu => x.max(0.0),
                    };
                    assert!((y - want).abs() < 1e-6, "{act:?} {x}: {y} vs {want}");
                }
            }
        }
    }
}
