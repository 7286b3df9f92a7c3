//! The learner's LSTM against the policy file's: the same weights carry the same memory.

use burn::module::Module;
use burn::prelude::*;
use mag_learner::lstm::{FORGET_BIAS, Lstm};
use mag_learner::nets::{self, matrix, values};
use mag_protocol::floats::Floats;
use mag_protocol::snapshot::{Activation, Head, Memory, PolicySnapshot, Scratch};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const INPUTS: usize = 23;
const UNITS: usize = 128;
const STEPS: usize = 64;

fn lstm(seed: u64) -> (Lstm, Device) {
    let (lstm, device) = nets::seeded(seed, |d| nets::materialized(Lstm::new(INPUTS, UNITS, d)));
    (lstm, device.inner())
}

/// A policy file whose only layer before the output is `lstm`, on an identity normaliser: its
/// memory after each step is the LSTM's.
fn snapshot_of(lstm: &Lstm) -> PolicySnapshot {
    let mut weights = Vec::new();
    lstm.weight_values(&mut weights);
    weights.extend(std::iter::repeat_n(0.0, UNITS + 1));
    let s = PolicySnapshot {
        version: 0,
        obs_dim: INPUTS as u32,
        act_dim: 1,
        hidden: vec![],
        activation: Activation::Tanh,
        memory: Some(Memory { size: 2 * UNITS as u32 }),
        head: Head::Gaussian,
        obs_mean: Floats(vec![0.0; INPUTS]),
        obs_std: Floats(vec![1.0; INPUTS]),
        obs_clip: 100.0,
        weights: Floats(weights),
        log_std: Floats(vec![0.0]),
    };
    s.validate().unwrap();
    s
}

fn random(rng: &mut ChaCha8Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

#[test]
fn the_burn_lstm_and_the_policy_files_agree_within_1e_5_over_a_64_step_sequence() {
    let (lstm, base) = lstm(3);
    let plain = lstm.valid();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let xs = random(&mut rng, STEPS * INPUTS, 2.0);
    let start = random(&mut rng, 2 * UNITS, 1.0);
    let (hs, last) = plain.forward(
        matrix(xs.clone(), STEPS, INPUTS, &base),
        STEPS,
        matrix(start.clone(), 1, 2 * UNITS, &base),
    );
    let (hs, last) = (values(hs), values(last));
    let snap = snapshot_of(&lstm);
    let (mut memory, mut out, mut scratch) = (start, [0.0f32], Scratch::default());
    let mut worst = 0.0f32;
    for t in 0..STEPS {
        snap.mean_action(&xs[t * INPUTS..(t + 1) * INPUTS], &mut memory, &mut out, &mut scratch);
        for (a, b) in memory[..UNITS].iter().zip(&hs[t * UNITS..(t + 1) * UNITS]) {
            worst = worst.max((a - b).abs());
        }
    }
    for (a, b) in memory.iter().zip(&last) {
        worst = worst.max((a - b).abs());
    }
    assert!(worst < 1e-5, "largest difference {worst}");
}

#[test]
fn sequences_run_together_as_each_alone() {
    let (lstm, base) = lstm(5);
    let plain = lstm.valid();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (sequences, steps) = (3, 9);
    let xs = random(&mut rng, sequences * steps * INPUTS, 2.0);
    let starts = random(&mut rng, sequences * 2 * UNITS, 1.0);
    let (hs, last) = plain.forward(
        matrix(xs.clone(), sequences * steps, INPUTS, &base),
        steps,
        matrix(starts.clone(), sequences, 2 * UNITS, &base),
    );
    let (hs, last) = (values(hs), values(last));
    for s in 0..sequences {
        let rows = s * steps..(s + 1) * steps;
        let (h1, l1) = plain.forward(
            matrix(xs[rows.start * INPUTS..rows.end * INPUTS].to_vec(), steps, INPUTS, &base),
            steps,
            matrix(starts[s * 2 * UNITS..(s + 1) * 2 * UNITS].to_vec(), 1, 2 * UNITS, &base),
        );
        assert_eq!(values(h1), hs[rows.start * UNITS..rows.end * UNITS], "sequence {s}");
        assert_eq!(values(l1), last[s * 2 * UNITS..(s + 1) * 2 * UNITS], "sequence {s}");
    }
}

#[test]
fn the_initialisation_is_ml_agents_and_every_parameter_learns() {
    let (lstm, _) = nets::seeded(7, |d| nets::materialized(Lstm::new(INPUTS, UNITS, d)));
    let bias = values(lstm.bias.val());
    assert!(bias[..UNITS].iter().all(|&b| b == 0.0));
    assert!(bias[UNITS..2 * UNITS].iter().all(|&b| b == FORGET_BIAS));
    assert!(bias[2 * UNITS..].iter().all(|&b| b == 0.0));
    let bound = (6.0 / (INPUTS + UNITS) as f32).sqrt();
    let wx = values(lstm.input.val());
    assert!(wx.iter().all(|w| w.abs() <= bound) && wx.iter().any(|w| w.abs() > 0.9 * bound));
    // A loss on the last step reaches Wx, Wh, the bias and the starting memory.
    let device = lstm.input.val().device();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let x = matrix(random(&mut rng, 5 * INPUTS, 1.0), 5, INPUTS, &device);
    let start = matrix(random(&mut rng, 2 * UNITS, 1.0), 1, 2 * UNITS, &device).require_grad();
    let (hs, _) = lstm.forward(x, 5, start.clone());
    let grads = hs.narrow(0, 4, 1).sum().backward();
    let nonzero = |g: Option<Vec<f32>>| g.is_some_and(|g| g.iter().any(|v| *v != 0.0));
    assert!(nonzero(lstm.input.val().grad(&grads).map(values)));
    assert!(nonzero(lstm.recurrent.val().grad(&grads).map(values)));
    assert!(nonzero(lstm.bias.val().grad(&grads).map(values)));
    assert!(nonzero(start.grad(&grads).map(values)));
}
