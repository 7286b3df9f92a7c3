//! The learner's LSTM against the policy file's: the same weights carry the same memory.

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::prelude::*;
use mag_learner::lstm::{FORGET_BIAS, Lstm};
use mag_learner::nets;
use mag_learner::tensors::{matrix, values};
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

/// The LSTM written with burn's own operations, step by step: the reference the hand-written
/// pass and its gradients are checked against.
fn reference(lstm: &Lstm, x: Tensor<2>, steps: usize, memory: Tensor<2>) -> Tensor<2> {
    use burn::tensor::activation::{sigmoid, tanh};
    let [rows, _] = x.dims();
    let (u, sequences) = (UNITS, rows / steps);
    let gx = (x.matmul(lstm.input.val()) + lstm.bias.val().unsqueeze_dim::<2>(0)).reshape([
        sequences,
        steps,
        4 * u,
    ]);
    let (mut h, mut c) = (memory.clone().narrow(1, 0, u), memory.narrow(1, u, u));
    let mut outputs = Vec::new();
    for t in 0..steps {
        let z = gx.clone().narrow(1, t, 1).reshape([sequences, 4 * u]) + h.matmul(lstm.recurrent.val());
        let gate = |k: usize| z.clone().narrow(1, k * u, u);
        c = sigmoid(gate(1)) * c + sigmoid(gate(0)) * tanh(gate(2));
        h = sigmoid(gate(3)) * tanh(c.clone());
        outputs.push(h.clone());
    }
    Tensor::stack::<3>(outputs, 1).reshape([rows, u])
}

#[test]
fn the_learners_lstm_and_the_policy_files_agree_within_1e_5_over_a_64_step_sequence() {
    let (lstm, base) = lstm(3);
    let plain = lstm.valid();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let xs = random(&mut rng, STEPS * INPUTS, 2.0);
    let start = random(&mut rng, 2 * UNITS, 1.0);
    let (hs, last) = plain.run(matrix(xs.clone(), STEPS, INPUTS, &base), STEPS, &start);
    let snap = snapshot_of(&lstm);
    let (mut memory, mut out, mut scratch) = (start.clone(), [0.0f32], Scratch::default());
    let mut worst = 0.0f32;
    for t in 0..STEPS {
        snap.mean_action(&xs[t * INPUTS..(t + 1) * INPUTS], &mut memory, &mut out, &mut scratch);
        for (a, b) in memory[..UNITS].iter().zip(&hs[t * UNITS..(t + 1) * UNITS]) {
            worst = worst.max((a - b).abs());
        }
    }
    assert!(worst < 1e-5, "largest difference of h {worst}");
    // The cell state sums over the sequence and grows past 1: compared relative to its size.
    let worst =
        memory.iter().zip(&last).map(|(a, b)| (a - b).abs() / b.abs().max(1.0)).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "largest relative difference of the last memory {worst}");
    // And the hand-written pass is the burn reference's.
    let want = values(reference(
        &plain,
        matrix(xs, STEPS, INPUTS, &base),
        STEPS,
        matrix(start, 1, 2 * UNITS, &base),
    ));
    let worst = hs.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "largest difference to burn's operations {worst}");
}

#[test]
fn sequences_run_together_as_each_alone() {
    let (lstm, base) = lstm(5);
    let plain = lstm.valid();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (sequences, steps) = (3, 9);
    let xs = random(&mut rng, sequences * steps * INPUTS, 2.0);
    let starts = random(&mut rng, sequences * 2 * UNITS, 1.0);
    let (hs, last) = plain.run(matrix(xs.clone(), sequences * steps, INPUTS, &base), steps, &starts);
    for s in 0..sequences {
        let rows = s * steps..(s + 1) * steps;
        let (h1, l1) = plain.run(
            matrix(xs[rows.start * INPUTS..rows.end * INPUTS].to_vec(), steps, INPUTS, &base),
            steps,
            &starts[s * 2 * UNITS..(s + 1) * 2 * UNITS],
        );
        assert_eq!(h1, hs[rows.start * UNITS..rows.end * UNITS], "sequence {s}");
        assert_eq!(l1, last[s * 2 * UNITS..(s + 1) * 2 * UNITS], "sequence {s}");
    }
}

#[test]
fn the_hand_written_backward_pass_gives_burns_gradients_within_1e_5() {
    let (lstm, device) = nets::seeded(7, |d| nets::materialized(Lstm::new(INPUTS, UNITS, d)));
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (sequences, steps) = (2, 64);
    let rows = sequences * steps;
    let xs = random(&mut rng, rows * INPUTS, 2.0);
    let starts = random(&mut rng, sequences * 2 * UNITS, 1.0);
    let weights = matrix(random(&mut rng, rows * UNITS, 1.0), rows, UNITS, &device);
    let of = |grads: &GradientsParams| {
        [
            values(grads.get::<2>(lstm.input.id).expect("Wx")),
            values(grads.get::<2>(lstm.recurrent.id).expect("Wh")),
            values(grads.get::<1>(lstm.bias.id).expect("bias")),
        ]
    };
    let x = || matrix(xs.clone(), rows, INPUTS, &device);
    let unrolled = lstm.unroll(x(), steps, &starts);
    let backward = (unrolled.h.clone() * weights.clone()).sum().backward();
    let ours = of(&unrolled.backward(&backward, &lstm));
    let h = reference(&lstm, x(), steps, matrix(starts.clone(), sequences, 2 * UNITS, &device));
    let theirs = of(&GradientsParams::from_grads((h * weights).sum().backward(), &lstm));
    for (name, (a, b)) in ["Wx", "Wh", "bias"].iter().zip(ours.iter().zip(&theirs)) {
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let worst = a.iter().zip(b).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(
            worst <= 1e-5 * scale.max(1.0),
            "{name}: largest difference {worst}, largest gradient {scale}"
        );
        assert!(scale > 0.0, "{name} has a gradient");
    }
}

#[test]
fn the_initialisation_is_ml_agents() {
    let (lstm, _) = nets::seeded(7, |d| nets::materialized(Lstm::new(INPUTS, UNITS, d)));
    let bias = values(lstm.bias.val());
    assert!(bias[..UNITS].iter().all(|&b| b == 0.0));
    assert!(bias[UNITS..2 * UNITS].iter().all(|&b| b == FORGET_BIAS));
    assert!(bias[2 * UNITS..].iter().all(|&b| b == 0.0));
    let bound = (6.0 / (INPUTS + UNITS) as f32).sqrt();
    let wx = values(lstm.input.val());
    assert!(wx.iter().all(|w| w.abs() <= bound) && wx.iter().any(|w| w.abs() > 0.9 * bound));
}
