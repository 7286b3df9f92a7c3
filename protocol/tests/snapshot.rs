//! The policy snapshot's forward pass against a plain reference, sampling, and its file.

use mag_protocol::floats::Floats;
use mag_protocol::snapshot::{
    Activation, Head, InvalidSnapshot, Memory, PolicySnapshot, Scratch, SnapshotFileError,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_snapshot(
    rng: &mut ChaCha8Rng,
    obs: u32,
    hidden: Vec<u32>,
    act: u32,
    activation: Activation,
) -> PolicySnapshot {
    let mut s = PolicySnapshot {
        version: 1,
        obs_dim: obs,
        act_dim: act,
        hidden,
        activation,
        memory: None,
        head: Head::Gaussian,
        obs_mean: Floats((0..obs).map(|_| rng.random_range(-1.0..1.0)).collect()),
        obs_std: Floats((0..obs).map(|_| rng.random_range(0.5..2.0)).collect()),
        obs_clip: 5.0,
        weights: Floats::default(),
        log_std: Floats((0..act).map(|_| rng.random_range(-1.0..0.5)).collect()),
    };
    let n = s.parameter_count();
    s.weights = Floats((0..n).map(|_| rng.random_range(-0.3..0.3)).collect());
    s
}

/// A dense layer the obvious way: `y = x W + b` from `weights[off..]`, returning the new offset.
fn dense(s: &PolicySnapshot, off: usize, x: &[f64], outputs: usize) -> (Vec<f64>, usize) {
    let i = x.len();
    let y = (0..outputs)
        .map(|j| {
            f64::from(s.weights[off + i * outputs + j])
                + x.iter()
                    .enumerate()
                    .map(|(k, xk)| xk * f64::from(s.weights[off + k * outputs + j]))
                    .sum::<f64>()
        })
        .collect();
    (y, off + i * outputs + outputs)
}

fn sigmoid(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
}

/// The forward pass written the obvious way, in f64 with the standard library's functions:
/// the output layer's values, advancing `memory` (h then c) for a recurrent snapshot.
fn reference_step(s: &PolicySnapshot, obs: &[f32], memory: &mut [f64]) -> Vec<f64> {
    let mut x: Vec<f64> = obs
        .iter()
        .zip(s.obs_mean.iter())
        .zip(s.obs_std.iter())
        .map(|((o, m), sd)| ((f64::from(*o) - f64::from(*m)) / f64::from(*sd)).clamp(-5.0, 5.0))
        .collect();
    let mut off = 0;
    for &h in &s.hidden {
        let (y, next) = dense(s, off, &x, h as usize);
        off = next;
        x = y
            .into_iter()
            .map(|v| match s.activation {
                Activation::Tanh => v.tanh(),
                Activation::Relu => v.max(0.0),
                Activation::Swish => v * sigmoid(v),
            })
            .collect();
    }
    if let Some(m) = s.memory {
        let u = m.units();
        let (h, c) = memory.split_at_mut(u);
        let (wx, wh, b) = (off, off + x.len() * 4 * u, off + (x.len() + u) * 4 * u);
        let w = |at: usize| f64::from(s.weights[at]);
        let z: Vec<f64> = (0..4 * u)
            .map(|j| {
                w(b + j)
                    + x.iter().enumerate().map(|(k, xk)| xk * w(wx + k * 4 * u + j)).sum::<f64>()
                    + h.iter().enumerate().map(|(k, hk)| hk * w(wh + k * 4 * u + j)).sum::<f64>()
            })
            .collect();
        off = b + 4 * u;
        for j in 0..u {
            c[j] = sigmoid(z[u + j]) * c[j] + sigmoid(z[j]) * z[2 * u + j].tanh();
            h[j] = sigmoid(z[3 * u + j]) * c[j].tanh();
        }
        x = h.to_vec();
    }
    let (_, outputs) = s.output_layer();
    dense(s, off, &x, outputs).0
}

/// [`reference_step`] for a feed-forward snapshot.
fn reference(s: &PolicySnapshot, obs: &[f32]) -> Vec<f64> {
    reference_step(s, obs, &mut [])
}

#[test]
fn the_forward_pass_matches_a_plain_reference_within_1e_5() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for act in [Activation::Tanh, Activation::Relu, Activation::Swish] {
        let s = random_snapshot(&mut rng, 23, vec![128, 128], 2, act);
        let mut scratch = Scratch::default();
        let mut out = [0.0f32; 2];
        for _ in 0..200 {
            let obs: Vec<f32> = (0..23).map(|_| rng.random_range(-8.0..8.0)).collect();
            s.mean_action(&obs, &mut [], &mut out, &mut scratch);
            let want = reference(&s, &obs);
            for (a, b) in out.iter().zip(&want) {
                assert!((f64::from(*a) - b).abs() < 1e-5, "{act:?}: {a} vs {b}");
            }
        }
    }
}

#[test]
fn the_batched_pass_equals_the_single_pass() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let s = random_snapshot(&mut rng, 7, vec![33, 5], 3, Activation::Tanh);
    let n = 37; // two whole blocks and five rows left over
    let obs: Vec<f32> = (0..n * 7).map(|_| rng.random_range(-3.0..3.0)).collect();
    let mut batch = vec![0.0f32; n * 3];
    let mut scratch = Scratch::default();
    s.mean_actions(&obs, &mut [], &mut batch, &mut scratch);
    for i in 0..n {
        let mut one = [0.0f32; 3];
        s.mean_action(&obs[i * 7..(i + 1) * 7], &mut [], &mut one, &mut scratch);
        for (a, b) in one.iter().zip(&batch[i * 3..(i + 1) * 3]) {
            assert!((a - b).abs() < 1e-6, "row {i}: {a} vs {b}");
        }
    }
}

#[test]
fn sampling_reports_the_log_probability_of_what_it_sampled_and_follows_the_rng() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = random_snapshot(&mut rng, 4, vec![8], 2, Activation::Tanh);
    let obs = [0.1, -0.2, 0.3, 0.0];
    let mut scratch = Scratch::default();
    let (mut mean, mut a, mut b) = ([0.0f32; 2], [0.0f32; 2], [0.0f32; 2]);
    s.mean_action(&obs, &mut [], &mut mean, &mut scratch);
    let lp = s.sample_action(&obs, &mut [], &mut a, &mut scratch, &mut ChaCha8Rng::seed_from_u64(9));
    assert!((lp - s.log_prob(&mean, &a)).abs() < 1e-5);
    s.sample_action(&obs, &mut [], &mut b, &mut scratch, &mut ChaCha8Rng::seed_from_u64(9));
    assert_eq!(a, b, "same RNG state, same action");
    // The sample spread follows exp(log_std).
    let mut sum2 = 0.0f64;
    let mut r = ChaCha8Rng::seed_from_u64(10);
    for _ in 0..20_000 {
        s.sample_action(&obs, &mut [], &mut a, &mut scratch, &mut r);
        sum2 += f64::from(a[0] - mean[0]).powi(2);
    }
    let sd = (sum2 / 20_000.0).sqrt();
    assert!((sd - f64::from(s.log_std[0]).exp()).abs() < 0.02, "{sd}");
}

#[test]
fn a_saved_policy_loads_back_and_bad_files_name_themselves() {
    let dir = std::env::temp_dir().join(format!("mag-snapshot-{}", std::process::id()));
    let path = dir.join("policy.mag");
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let s = random_snapshot(&mut rng, 23, vec![16, 16], 2, Activation::Swish);
    s.save(&path).unwrap();
    assert_eq!(PolicySnapshot::load(&path).unwrap(), s);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&path, &bytes).unwrap();
    let err = PolicySnapshot::load(&path).unwrap_err();
    assert!(matches!(err, SnapshotFileError::Codec { .. }));
    assert!(err.to_string().contains("policy.mag") && err.to_string().contains("checksum"), "{err}");
    let missing = PolicySnapshot::load(&dir.join("none.mag")).unwrap_err().to_string();
    assert!(missing.contains("none.mag"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn snapshots_that_do_not_fit_their_architecture_are_refused() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let good = random_snapshot(&mut rng, 3, vec![4], 2, Activation::Tanh);
    assert_eq!(good.validate(), Ok(()));
    let mut s = good.clone();
    s.weights.0.pop();
    assert!(matches!(s.validate(), Err(InvalidSnapshot::Length { what: "weights", .. })));
    let mut s = good.clone();
    s.weights.0[3] = f32::INFINITY;
    assert!(matches!(s.validate(), Err(InvalidSnapshot::NonFinite { what: "weights", index: 3 })));
    let mut s = good.clone();
    s.obs_std.0[1] = 0.0;
    assert!(matches!(s.validate(), Err(InvalidSnapshot::Std { index: 1, .. })));
    let mut s = good;
    s.hidden = vec![0];
    assert!(matches!(s.validate(), Err(InvalidSnapshot::Width { .. })));
    let dir = std::env::temp_dir().join(format!("mag-snapshot-bad-{}", std::process::id()));
    assert!(matches!(s.save(&dir.join("x.mag")), Err(SnapshotFileError::Invalid { .. })));
}

/// A gSDE snapshot: `[latent][act]` log standard deviations.
fn gsde_snapshot(rng: &mut ChaCha8Rng, hidden: Vec<u32>) -> PolicySnapshot {
    let mut s = random_snapshot(rng, 7, hidden, 3, Activation::Swish);
    s.head = Head::StateDependent { resample_every: 4, squashed: false };
    s.log_std = Floats((0..s.latent_width() * 3).map(|_| rng.random_range(-2.0..-0.5)).collect());
    s.validate().unwrap();
    s
}

#[test]
fn a_gsde_row_holds_the_mean_then_the_last_hidden_layer_in_both_passes() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let s = gsde_snapshot(&mut rng, vec![33, 5]);
    assert_eq!(s.out_width(), 3 + 5);
    let n = 37;
    let obs: Vec<f32> = (0..n * 7).map(|_| rng.random_range(-3.0..3.0)).collect();
    let mut rows = vec![0.0f32; n * 8];
    s.head_outputs(&obs, &mut [], &mut rows, &mut Scratch::default());
    // The features are the hidden layer the output layer reads: the mean is their affine map.
    let last = &s.weights[s.parameter_count() - (5 * 3 + 3)..];
    for (i, row) in rows.chunks(8).enumerate() {
        let want = reference(&s, &obs[i * 7..(i + 1) * 7]);
        for j in 0..3 {
            assert!((f64::from(row[j]) - want[j]).abs() < 1e-5, "row {i} mean {j}");
            let from_features: f32 = last[15 + j] + (0..5).map(|k| row[3 + k] * last[k * 3 + j]).sum::<f32>();
            assert!((from_features - row[j]).abs() < 1e-5, "row {i}: {from_features} vs {}", row[j]);
        }
    }
    // The single-observation pass (rows left over from a batch) writes the same row.
    let mut one = vec![0.0f32; 8];
    s.head_outputs(&obs[..7], &mut [], &mut one, &mut Scratch::default());
    for (a, b) in one.iter().zip(&rows[..8]) {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    }
}

#[test]
fn a_gsde_head_needs_a_hidden_layer_and_a_matrix_of_log_stds() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let good = gsde_snapshot(&mut rng, vec![6]);
    let mut s = good.clone();
    s.log_std.0.truncate(3);
    assert!(matches!(s.validate(), Err(InvalidSnapshot::Length { what: "log_std", found: 3, expected: 18 })));
    let mut s = good;
    s.hidden.clear();
    s.weights = Floats(vec![0.0; s.parameter_count()]);
    assert_eq!(s.validate(), Err(InvalidSnapshot::NoFeatures));
}

fn recurrent_snapshot(rng: &mut ChaCha8Rng, hidden: Vec<u32>, size: u32) -> PolicySnapshot {
    let mut s = random_snapshot(rng, 7, hidden, 3, Activation::Swish);
    s.memory = Some(Memory { size });
    s.weights = Floats((0..s.parameter_count()).map(|_| rng.random_range(-0.3..0.3)).collect());
    s.validate().unwrap();
    s
}

#[test]
fn a_recurrent_pass_matches_the_reference_over_a_64_step_sequence() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let s = recurrent_snapshot(&mut rng, vec![32, 32], 256);
    assert_eq!(s.memory_size(), 256);
    let mut memory: Vec<f32> = (0..256).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut want_memory: Vec<f64> = memory.iter().map(|&m| f64::from(m)).collect();
    let (mut out, mut scratch) = ([0.0f32; 3], Scratch::default());
    for t in 0..64 {
        let obs: Vec<f32> = (0..7).map(|_| rng.random_range(-3.0..3.0)).collect();
        s.mean_action(&obs, &mut memory, &mut out, &mut scratch);
        let want = reference_step(&s, &obs, &mut want_memory);
        for (a, b) in out.iter().zip(&want) {
            assert!((f64::from(*a) - b).abs() < 1e-5, "step {t}: {a} vs {b}");
        }
        for (a, b) in memory.iter().zip(&want_memory) {
            assert!((f64::from(*a) - b).abs() < 1e-5, "step {t} memory: {a} vs {b}");
        }
    }
}

#[test]
fn the_batched_pass_carries_each_environments_memory_as_the_single_pass() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for hidden in [vec![33, 5], vec![]] {
        let mut s = recurrent_snapshot(&mut rng, hidden, 10);
        s.head = Head::StateDependent { resample_every: 4, squashed: false };
        s.log_std = Floats(vec![-1.0; 5 * 3]);
        s.validate().unwrap();
        assert_eq!(s.out_width(), 3 + 5, "gSDE's features are the LSTM's output");
        let n = 37;
        let mut batched: Vec<f32> = (0..n * 10).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut single = batched.clone();
        let (mut rows, mut one, mut scratch) = (vec![0.0f32; n * 8], vec![0.0f32; 8], Scratch::default());
        for t in 0..5 {
            let obs: Vec<f32> = (0..n * 7).map(|_| rng.random_range(-3.0..3.0)).collect();
            s.head_outputs(&obs, &mut batched, &mut rows, &mut scratch);
            for i in 0..n {
                let mem = &mut single[i * 10..(i + 1) * 10];
                s.head_outputs(&obs[i * 7..(i + 1) * 7], mem, &mut one, &mut scratch);
                for (a, b) in one.iter().zip(&rows[i * 8..(i + 1) * 8]) {
                    assert!((a - b).abs() < 1e-6, "step {t} row {i}: {a} vs {b}");
                }
                assert_eq!(&one[3..], &mem[..5], "step {t} row {i}: the features are h");
            }
            for (a, b) in single.iter().zip(&batched) {
                assert!((a - b).abs() < 1e-6, "step {t} memory: {a} vs {b}");
            }
        }
    }
}

#[test]
fn a_memory_must_be_an_even_size_and_its_weights_counted() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let good = recurrent_snapshot(&mut rng, vec![4], 6);
    // Wx [4][12], Wh [3][12], b [12] between the hidden layer and the output layer [3][3] + 3.
    assert_eq!(good.parameter_count(), (7 * 4 + 4) + (4 + 3 + 1) * 12 + (3 * 3 + 3));
    for size in [0, 5, 2 * 4096 + 2] {
        let mut s = good.clone();
        s.memory = Some(Memory { size });
        assert_eq!(s.validate(), Err(InvalidSnapshot::MemorySize(size)), "{size}");
    }
    let mut s = good;
    s.weights.0.pop();
    assert!(matches!(s.validate(), Err(InvalidSnapshot::Length { what: "weights", .. })));
}

#[test]
fn a_policy_file_from_before_memories_loads_as_a_feed_forward_policy() {
    /// The body of a version 4 policy file: the snapshot without its memory.
    #[derive(serde::Serialize)]
    struct Version4<'a> {
        version: u64,
        obs_dim: u32,
        act_dim: u32,
        hidden: &'a [u32],
        activation: Activation,
        head: Head,
        obs_mean: &'a Floats,
        obs_std: &'a Floats,
        obs_clip: f32,
        weights: &'a Floats,
        log_std: &'a Floats,
    }
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let s = random_snapshot(&mut rng, 5, vec![6], 2, Activation::Tanh);
    let old = Version4 {
        version: s.version,
        obs_dim: s.obs_dim,
        act_dim: s.act_dim,
        hidden: &s.hidden,
        activation: s.activation,
        head: s.head,
        obs_mean: &s.obs_mean,
        obs_std: &s.obs_std,
        obs_clip: s.obs_clip,
        weights: &s.weights,
        log_std: &s.log_std,
    };
    let body = bincode::serde::encode_to_vec(&old, bincode::config::standard()).unwrap();
    let mut bytes = b"MAGZ".to_vec();
    bytes.extend_from_slice(&4u16.to_le_bytes());
    bytes.extend_from_slice(&[8, 0]);
    bytes.extend_from_slice(&(body.len() as u32).to_le_bytes());
    bytes.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
    bytes.extend_from_slice(&body);
    let dir = std::env::temp_dir().join(format!("mag-snapshot-v4-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("old.magpol");
    std::fs::write(&path, &bytes).unwrap();
    assert_eq!(PolicySnapshot::load(&path).unwrap(), s);
    std::fs::remove_dir_all(&dir).unwrap();
}
