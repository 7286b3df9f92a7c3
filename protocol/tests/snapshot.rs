//! The policy snapshot's forward pass against a plain reference, sampling, and its file.

use mag_protocol::floats::Floats;
use mag_protocol::snapshot::{Activation, Head, InvalidSnapshot, PolicySnapshot, Scratch, SnapshotFileError};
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

/// The forward pass written the obvious way, in f64 with the standard library's functions.
fn reference(s: &PolicySnapshot, obs: &[f32]) -> Vec<f64> {
    let mut x: Vec<f64> = obs
        .iter()
        .zip(s.obs_mean.iter())
        .zip(s.obs_std.iter())
        .map(|((o, m), sd)| ((f64::from(*o) - f64::from(*m)) / f64::from(*sd)).clamp(-5.0, 5.0))
        .collect();
    let layers = s.layers();
    let mut off = 0;
    for (l, &(i, o)) in layers.iter().enumerate() {
        let mut y = vec![0.0f64; o];
        for (j, yj) in y.iter_mut().enumerate() {
            *yj = f64::from(s.weights[off + i * o + j]);
            for (k, xk) in x.iter().enumerate() {
                *yj += xk * f64::from(s.weights[off + k * o + j]);
            }
        }
        off += i * o + o;
        if l + 1 < layers.len() {
            for v in y.iter_mut() {
                *v = match s.activation {
                    Activation::Tanh => v.tanh(),
                    Activation::Relu => v.max(0.0),
                    Activation::Swish => *v / (1.0 + (-*v).exp()),
                };
            }
        }
        x = y;
    }
    x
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
            s.mean_action(&obs, &mut out, &mut scratch);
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
    s.mean_actions(&obs, &mut batch, &mut scratch);
    for i in 0..n {
        let mut one = [0.0f32; 3];
        s.mean_action(&obs[i * 7..(i + 1) * 7], &mut one, &mut scratch);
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
    s.mean_action(&obs, &mut mean, &mut scratch);
    let lp = s.sample_action(&obs, &mut a, &mut scratch, &mut ChaCha8Rng::seed_from_u64(9));
    assert!((lp - s.log_prob(&mean, &a)).abs() < 1e-5);
    s.sample_action(&obs, &mut b, &mut scratch, &mut ChaCha8Rng::seed_from_u64(9));
    assert_eq!(a, b, "same RNG state, same action");
    // The sample spread follows exp(log_std).
    let mut sum2 = 0.0f64;
    let mut r = ChaCha8Rng::seed_from_u64(10);
    for _ in 0..20_000 {
        s.sample_action(&obs, &mut a, &mut scratch, &mut r);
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
    s.head_outputs(&obs, &mut rows, &mut Scratch::default());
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
    s.head_outputs(&obs[..7], &mut one, &mut Scratch::default());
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
