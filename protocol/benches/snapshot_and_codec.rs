//! Micro-benchmarks of what every process runs: the policy snapshot's forward pass (2 x 128
//! tanh, the AUV task's sizes; and with the paper's memory, an LSTM of 128 units) and the codec on a 2048-step trajectory chunk. Divan reports the
//! median of its samples: `cargo bench -p mag-protocol --bench snapshot_and_codec`.

use divan::counter::{BytesCount, ItemsCount};
use mag_protocol::codec;
use mag_protocol::floats::Floats;
use mag_protocol::message::TrajectoryChunk;
use mag_protocol::snapshot::{Activation, Head, Memory, PolicySnapshot, Scratch};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};

fn main() {
    divan::main();
}

/// Deterministic values in [-1, 1), so every run measures the same numbers.
fn wave(n: usize, phase: f32) -> Vec<f32> {
    (0..n).map(|i| (i as f32 * 0.37 + phase).sin()).collect()
}

fn policy() -> PolicySnapshot {
    policy_with(None)
}

fn policy_with(memory: Option<Memory>) -> PolicySnapshot {
    let mut s = PolicySnapshot {
        version: 1,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        hidden: vec![128, 128],
        activation: Activation::Tanh,
        memory,
        head: Head::Gaussian,
        obs_mean: Floats(vec![0.0; AUV_OBS_DIM]),
        obs_std: Floats(vec![1.0; AUV_OBS_DIM]),
        obs_clip: 5.0,
        weights: Floats::default(),
        log_std: Floats(vec![0.0; AUV_ACT_DIM]),
    };
    s.weights = Floats(wave(s.parameter_count(), 0.5).into_iter().map(|w| w * 0.1).collect());
    s
}

#[divan::bench]
fn forward_one_observation(b: divan::Bencher) {
    let (p, obs) = (policy(), wave(AUV_OBS_DIM, 0.0));
    let (mut out, mut scratch) = (vec![0.0; AUV_ACT_DIM], Scratch::default());
    b.bench_local(|| p.mean_action(divan::black_box(&obs), &mut [], &mut out, &mut scratch));
}

/// The paper's memory: 256 floats (an LSTM of 128 units) after the 2 x 128 layers.
#[divan::bench]
fn forward_one_observation_with_memory_256(b: divan::Bencher) {
    let (p, obs) = (policy_with(Some(Memory { size: 256 })), wave(AUV_OBS_DIM, 0.0));
    let (mut out, mut scratch, mut memory) = (vec![0.0; AUV_ACT_DIM], Scratch::default(), wave(256, 1.0));
    b.bench_local(|| p.mean_action(divan::black_box(&obs), &mut memory, &mut out, &mut scratch));
}

#[divan::bench]
fn forward_batch_of_4096_with_memory_256(b: divan::Bencher) {
    let (p, obs) = (policy_with(Some(Memory { size: 256 })), wave(4096 * AUV_OBS_DIM, 0.0));
    let (mut out, mut scratch, mut memory) =
        (vec![0.0; 4096 * AUV_ACT_DIM], Scratch::default(), wave(4096 * 256, 1.0));
    b.counter(ItemsCount::new(4096usize))
        .bench_local(|| p.mean_actions(divan::black_box(&obs), &mut memory, &mut out, &mut scratch));
}

#[divan::bench]
fn forward_batch_of_4096(b: divan::Bencher) {
    let (p, obs) = (policy(), wave(4096 * AUV_OBS_DIM, 0.0));
    let (mut out, mut scratch) = (vec![0.0; 4096 * AUV_ACT_DIM], Scratch::default());
    b.counter(ItemsCount::new(4096usize))
        .bench_local(|| p.mean_actions(divan::black_box(&obs), &mut [], &mut out, &mut scratch));
}

#[divan::bench]
fn codec_chunk_of_2048_steps(b: divan::Bencher) {
    let steps = 2048;
    let c = TrajectoryChunk {
        run: "bench".into(),
        actor: 0,
        incarnation: 1,
        env: 0,
        seq: 0,
        first_step: 0,
        first_episode: 0,
        policy_version: 1,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        obs: Floats(wave(steps * AUV_OBS_DIM, 0.0)),
        actions: Floats(wave(steps * AUV_ACT_DIM, 1.0)),
        log_probs: Floats(wave(steps, 2.0)),
        rewards: Floats(wave(steps, 3.0)),
        flags: vec![0; steps],
        final_obs: Floats::default(),
        next_obs: Floats(wave(AUV_OBS_DIM, 4.0)),
        memory: Floats::default(),
    };
    let size = codec::encode(&c).expect("encodes").len();
    b.counter(BytesCount::new(size)).bench_local(|| {
        let bytes = codec::encode(divan::black_box(&c)).expect("encodes");
        let back: TrajectoryChunk = codec::decode(&bytes).expect("decodes");
        back
    });
}
