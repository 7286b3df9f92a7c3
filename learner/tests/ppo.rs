//! PPO learner: export agrees with the protocol's forward pass, updates move the policy the
//! right way, non-finite inputs are skipped and counted, checkpoints round-trip and refuse
//! what does not fit.

use mag_learner::config::{ExplorationNoise, NetConfig, PpoConfig, RatioClip, Schedule};
use mag_learner::error::LearnerError;
use mag_learner::ppo::{Ppo, Signal};
use mag_learner::segment::Segment;
use mag_protocol::exploration::Exploration;
use mag_protocol::message::{TERMINATED, TRUNCATED};
use mag_protocol::snapshot::{Activation, Head, Scratch};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OD: usize = 5;
const AD: usize = 2;

fn cfg() -> PpoConfig {
    PpoConfig {
        buffer_size: 256,
        batch_size: 64,
        max_steps: 10_000,
        policy: NetConfig { hidden: vec![32, 16], activation: Activation::Swish, ..NetConfig::default() },
        critic: NetConfig { hidden: vec![32], activation: Activation::Tanh, ..NetConfig::default() },
        ..PpoConfig::default()
    }
}

fn extrinsic() -> Vec<Signal> {
    vec![Signal { name: "extrinsic".into(), gamma: 0.9, bootstrap_terminals: false }]
}

/// A segment whose reward is high when the first action is near the first observation.
fn segment(
    rng: &mut ChaCha8Rng,
    steps: usize,
    mut act: impl FnMut(&[f32], &mut ChaCha8Rng) -> [f32; AD],
) -> Segment {
    let mut s = Segment::default();
    for t in 0..steps {
        let obs: Vec<f32> = (0..OD).map(|i| rng.random_range(-2.0..2.0) * (i + 1) as f32 + 3.0).collect();
        let a = act(&obs, rng);
        s.rewards.push(-(a[0] - (obs[0] - 3.0) * 0.25).powi(2));
        s.obs.extend_from_slice(&obs);
        s.actions.extend_from_slice(&a);
        let flags = if t % 50 == 49 {
            TRUNCATED
        } else if t % 37 == 36 {
            TERMINATED
        } else {
            0
        };
        if flags != 0 {
            s.final_obs.extend_from_slice(&obs);
        }
        s.flags.push(flags);
    }
    s.next_obs = vec![0.5; OD];
    s
}

fn random_segment(rng: &mut ChaCha8Rng, steps: usize) -> Segment {
    segment(rng, steps, |_, r| [r.random_range(-1.5..1.5), r.random_range(-1.5..1.5)])
}

#[test]
fn exported_snapshot_computes_the_burn_forward_pass_within_1e_5() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut ppo = Ppo::new(cfg(), OD, AD, extrinsic(), 7).unwrap();
    ppo.update(&[random_segment(&mut rng, 256)]).unwrap();
    let snap = ppo.snapshot().unwrap();
    snap.validate().unwrap();
    assert_eq!(snap.version, 1);
    let obs: Vec<f32> = (0..100 * OD).map(|_| rng.random_range(-10.0..10.0)).collect();
    let burn = ppo.mean_actions(&obs);
    let mut ours = vec![0.0; 100 * AD];
    snap.mean_actions(&obs, &mut [], &mut ours, &mut Scratch::default());
    let worst = burn.iter().zip(&ours).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "largest difference {worst}");
}

#[test]
fn updates_raise_the_reward_of_a_one_step_bandit() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut c = cfg();
    c.learning_rate = 3e-3;
    c.schedule = mag_learner::config::Schedule::Constant;
    c.kl_delta = 0.0;
    let mut ppo = Ppo::new(c, OD, AD, extrinsic(), 3).unwrap();
    let mut noise = ChaCha8Rng::seed_from_u64(5);
    let mut mean_reward = Vec::new();
    for _ in 0..30 {
        let snap = ppo.snapshot().unwrap();
        let mut scratch = Scratch::default();
        // Every step its own episode, so the return is the reward.
        let mut s = segment(&mut rng, 256, |obs, _| {
            let mut a = [0.0; AD];
            snap.sample_action(obs, &mut [], &mut a, &mut scratch, &mut noise);
            a
        });
        s.flags.iter_mut().for_each(|f| *f = TERMINATED);
        s.final_obs = s.obs.clone();
        mean_reward.push(s.rewards.iter().sum::<f32>() / 256.0);
        let st = ppo.update(&[s]).unwrap();
        assert!(st.approx_kl.is_finite() && st.clipfrac >= 0.0 && st.entropy.is_finite());
    }
    let first: f32 = mean_reward[..5].iter().sum::<f32>() / 5.0;
    let last: f32 = mean_reward[25..].iter().sum::<f32>() / 5.0;
    assert!(last > first * 0.5, "reward went from {first} to {last}");
}

#[test]
fn the_kl_bound_stops_an_update_early() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut c = cfg();
    c.learning_rate = 5e-2;
    c.epochs = 10;
    c.kl_delta = 1e-4;
    c.ratio_clip = RatioClip::Joint;
    let mut ppo = Ppo::new(c, OD, AD, extrinsic(), 3).unwrap();
    let st = ppo.update(&[random_segment(&mut rng, 256)]).unwrap();
    assert!(st.kl_stopped, "{st:?}");
    assert!(st.minibatches < 40, "{}", st.minibatches);
}

#[test]
fn non_finite_rewards_skip_steps_and_stop_after_k_in_a_row() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut c = cfg();
    c.max_nonfinite = 5;
    let mut ppo = Ppo::new(c, OD, AD, extrinsic(), 3).unwrap();
    let before = ppo.snapshot().unwrap();
    let mut s = random_segment(&mut rng, 256);
    s.rewards[10] = f32::NAN;
    match ppo.update(&[s]) {
        Err(LearnerError::NonFinite(5)) => {}
        other => panic!("expected NonFinite(5), got {other:?}"),
    }
    assert_eq!(ppo.counters().nonfinite.skipped, 5);
    // Nothing was applied: the weights are the ones before the bad batch, and still export.
    assert_eq!(ppo.snapshot().unwrap().weights, before.weights);
}

#[test]
fn misshapen_segments_are_refused_by_field() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut ppo = Ppo::new(cfg(), OD, AD, extrinsic(), 3).unwrap();
    let mut s = random_segment(&mut rng, 128);
    s.actions.pop();
    let e = ppo.update(&[s]).unwrap_err().to_string();
    assert!(e.contains("segment actions"), "{e}");
}

#[test]
fn checkpoints_restore_the_learner_and_refuse_other_shapes() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut ppo = Ppo::new(cfg(), OD, AD, extrinsic(), 3).unwrap();
    ppo.update(&[random_segment(&mut rng, 256)]).unwrap();
    let ck = ppo.checkpoint().unwrap();
    let mut back = Ppo::resume(cfg(), OD, AD, extrinsic(), &ck).unwrap();
    assert_eq!(back.snapshot().unwrap(), ppo.snapshot().unwrap());
    assert_eq!(back.counters(), ppo.counters());
    // The optimiser state came back too: the next update is the same.
    let seg = random_segment(&mut rng, 256);
    ppo.update(std::slice::from_ref(&seg)).unwrap();
    back.update(&[seg]).unwrap();
    assert_eq!(back.snapshot().unwrap().weights, ppo.snapshot().unwrap().weights);

    let mut wide = cfg();
    wide.policy.hidden = vec![64, 16];
    let e = Ppo::resume(wide, OD, AD, extrinsic(), &ck).err().unwrap().to_string();
    assert!(e.contains("policy network"), "{e}");
    let e = Ppo::resume(cfg(), OD + 1, AD, extrinsic(), &ck).err().unwrap().to_string();
    assert!(e.contains("observation size is 5 in the checkpoint and 6"), "{e}");
    let two =
        vec![extrinsic()[0].clone(), Signal { name: "gail".into(), gamma: 0.99, bootstrap_terminals: true }];
    let e = Ppo::resume(cfg(), OD, AD, two, &ck).err().unwrap().to_string();
    assert!(e.contains("reward signals"), "{e}");
}

#[test]
fn two_signals_train_two_value_heads() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let two =
        vec![extrinsic()[0].clone(), Signal { name: "gail".into(), gamma: 0.99, bootstrap_terminals: true }];
    let mut ppo = Ppo::new(cfg(), OD, AD, two, 3).unwrap();
    let mut s = random_segment(&mut rng, 256);
    let gail: Vec<f32> = (0..256).map(|t| (t % 7) as f32 * 0.1).collect();
    s.add_signal(&gail);
    let st = ppo.update(&[s]).unwrap();
    let names: Vec<&str> = st.returns.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["extrinsic", "gail"]);
    assert_eq!(st.explained_variance.len(), 2);
}

#[test]
fn the_same_seed_gives_the_same_weights_even_with_other_threads_initialising() {
    let make = |seed| Ppo::new(cfg(), OD, AD, extrinsic(), seed).unwrap().snapshot().unwrap().weights;
    let threads: Vec<_> = (0..4).map(|i| std::thread::spawn(move || (make(11), make(100 + i)))).collect();
    let results: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    for (same, other) in &results {
        assert_eq!(same, &results[0].0);
        assert_ne!(same, other);
    }
}

#[test]
fn behavioural_cloning_pulls_the_policy_mean_to_the_expert_actions() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    // The expert's action is a fixed function of the observation.
    let expert = |o: &[f32]| [((o[0] - 3.0) * 0.3).tanh(), -((o[1] - 3.0) * 0.2).tanh()];
    let demo_obs: Vec<f32> =
        (0..512 * OD).map(|i| rng.random_range(-2.0..2.0) * (i % OD + 1) as f32 + 3.0).collect();
    let demo_act: Vec<f32> = demo_obs.chunks(OD).flat_map(expert).collect();
    let error = |ppo: &Ppo| {
        let m = ppo.mean_actions(&demo_obs);
        m.iter().zip(&demo_act).map(|(a, b)| f64::from((a - b).powi(2))).sum::<f64>() / m.len() as f64
    };
    let run = |bc_strength: f64, rng: &mut ChaCha8Rng| {
        let c = PpoConfig { bc_strength, learning_rate: 1e-3, schedule: Schedule::Constant, ..cfg() };
        let mut ppo = Ppo::new(c, OD, AD, extrinsic(), 1).unwrap();
        ppo.set_demonstrations(demo_obs.clone(), demo_act.clone()).unwrap();
        let mut bc_loss = Vec::new();
        for _ in 0..15 {
            let s = random_segment(rng, 256);
            bc_loss.push(ppo.update(&[s]).unwrap().bc_loss);
        }
        (error(&ppo), bc_loss)
    };
    let (with_bc, losses) = run(5.0, &mut rng.clone());
    let (without, off) = run(0.0, &mut rng);
    assert!(with_bc < 0.3 * without, "BC error {with_bc} vs {without} without BC");
    assert!(losses.last().unwrap() < &losses[0], "{losses:?}");
    assert!(off.iter().all(|l| *l == 0.0), "no BC loss is reported when it is off: {off:?}");
}

#[test]
fn behavioural_cloning_without_demonstrations_is_an_error() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut ppo = Ppo::new(PpoConfig { bc_strength: 1.0, ..cfg() }, OD, AD, extrinsic(), 1).unwrap();
    let e = ppo.update(&[random_segment(&mut rng, 256)]).unwrap_err();
    assert!(matches!(e, LearnerError::NoDemonstrations(_)), "{e}");
    let e = ppo.set_demonstrations(vec![0.0; 3 * OD], vec![0.0; 2 * AD]).unwrap_err();
    assert!(e.to_string().contains("demonstration actions"), "{e}");
}

/// What the reference update gave on a fixed buffer (before the activations had a kernel of
/// their own, when swish was burn's `silu`, whose sigmoid the backward pass recomputes, and the
/// behavioural-cloning pairs had a policy pass of their own): policy means at eight observations,
/// then the policy and value losses (and the behavioural-cloning loss).
const REFERENCE_UPDATE: [f32; 18] = [
    -0.372334,
    -0.064429015,
    0.1022068,
    -0.046348356,
    -0.2045226,
    -0.043765675,
    -0.3318314,
    -0.0670986,
    0.14562747,
    -0.051016804,
    -0.021337435,
    -0.023472197,
    -0.289909,
    -0.068589896,
    0.18837081,
    -0.08906254,
    -0.006689743,
    16.285234,
];
const REFERENCE_UPDATE_BC: [f32; 19] = [
    -0.7346777,
    -0.33401087,
    0.36794406,
    0.17144464,
    -0.19159262,
    -0.1932188,
    -0.65733624,
    -0.3201497,
    0.46496397,
    0.18413164,
    0.10008536,
    0.1286311,
    -0.5751957,
    -0.30486855,
    0.56802756,
    0.18445033,
    -0.007814226,
    16.284454,
    0.09155854,
];

/// Ten passes over a fixed 512-step buffer with two value heads (and behavioural cloning with
/// `bc`): the policy means at eight observations and the update's losses.
fn ten_pass_update(bc: bool) -> Vec<f32> {
    let net = NetConfig { hidden: vec![64, 64], activation: Activation::Swish, ..NetConfig::default() };
    let cfg = PpoConfig {
        buffer_size: 512,
        batch_size: 64,
        epochs: 10,
        kl_delta: 0.0,
        max_steps: 10_000,
        bc_strength: if bc { 2.0 } else { 0.0 },
        policy: net.clone(),
        critic: net,
        ..PpoConfig::default()
    };
    let two =
        vec![extrinsic()[0].clone(), Signal { name: "gail".into(), gamma: 0.99, bootstrap_terminals: true }];
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut ppo = Ppo::new(cfg, OD, AD, two, 5).unwrap();
    let mut s = random_segment(&mut rng, 512);
    let gail: Vec<f32> = (0..512).map(|t| (t % 11) as f32 * 0.07).collect();
    s.add_signal(&gail);
    if bc {
        let demo_obs: Vec<f32> = (0..300 * OD).map(|i| ((i * 13 % 29) as f32 - 14.0) * 0.3 + 3.0).collect();
        let demo_act: Vec<f32> =
            demo_obs.chunks(OD).flat_map(|o| [(o[0] - 3.0) * 0.2, -(o[1] - 3.0) * 0.1]).collect();
        ppo.set_demonstrations(demo_obs, demo_act).unwrap();
    }
    let st = ppo.update(&[s]).unwrap();
    assert_eq!(st.minibatches, 80);
    let obs: Vec<f32> = (0..8 * OD).map(|i| ((i * 7 % 13) as f32 - 6.0) * 0.8 + 3.0).collect();
    let mut got = ppo.mean_actions(&obs);
    got.extend([st.policy_loss as f32, st.value_loss as f32]);
    if bc {
        got.push(st.bc_loss as f32);
    }
    got
}

#[test]
fn a_ten_pass_update_matches_the_reference_update_within_1e_5() {
    for (bc, reference) in [(false, &REFERENCE_UPDATE[..]), (true, &REFERENCE_UPDATE_BC[..])] {
        let got = ten_pass_update(bc);
        assert_eq!(got.len(), reference.len());
        for (i, (g, r)) in got.iter().zip(reference).enumerate() {
            assert!(
                (g - r).abs() <= 1e-5 * r.abs().max(1.0),
                "bc {bc}, value {i}: {g} against the reference {r}"
            );
        }
    }
}

/// gSDE with SB3's gradient-norm clip, which it needs (see `PpoConfig::exploration`).
fn gsde_cfg() -> PpoConfig {
    PpoConfig {
        exploration: ExplorationNoise::Gsde,
        gsde_resample_every: 8,
        init_log_std: -1.0,
        max_grad_norm: 0.5,
        ..cfg()
    }
}

#[test]
fn a_gsde_snapshot_scores_actions_as_the_learner_does() {
    // The actors' log-density of the marginal (snapshot) and the learner's (burn) agree, so the
    // ratio's old policy is the one that acted.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut ppo = Ppo::new(gsde_cfg(), OD, AD, extrinsic(), 7).unwrap();
    ppo.update(&[random_segment(&mut rng, 256)]).unwrap();
    let snap = ppo.snapshot().unwrap();
    snap.validate().unwrap();
    assert_eq!(snap.head, Head::StateDependent { resample_every: 8, squashed: false });
    assert_eq!(snap.log_std.len(), 16 * AD);
    let n = 64;
    let obs: Vec<f32> = (0..n * OD).map(|_| rng.random_range(-6.0..6.0)).collect();
    let mut raw = vec![0.0; n * snap.out_width()];
    snap.head_outputs(&obs, &mut [], &mut raw, &mut Scratch::default());
    let mut exploration = Exploration::new();
    let mut actions = vec![0.0; n * AD];
    let mut ours = Vec::new();
    for (i, (r, a)) in raw.chunks(snap.out_width()).zip(actions.chunks_mut(AD)).enumerate() {
        ours.push(exploration.sample(&snap, i, r, a, &mut rng));
    }
    let burn = ppo.log_probs(&obs, &actions);
    let worst = burn.iter().zip(&ours).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "largest difference {worst}");
    // The standard deviation depends on the state: two observations give two spreads.
    let (s0, s1) = (snap.log_prob(&raw[..snap.out_width()], &raw[..AD]), {
        let r = &raw[snap.out_width()..2 * snap.out_width()];
        snap.log_prob(r, &r[..AD])
    });
    assert!((s0 - s1).abs() > 1e-3, "{s0} vs {s1}");
}

#[test]
fn gsde_updates_bring_the_mean_action_of_a_one_step_bandit_to_its_target() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut c = gsde_cfg();
    c.learning_rate = 3e-3;
    c.schedule = Schedule::Constant;
    c.kl_delta = 0.0;
    c.gsde_resample_every = 1;
    let mut ppo = Ppo::new(c, OD, AD, extrinsic(), 3).unwrap();
    let mut noise = ChaCha8Rng::seed_from_u64(5);
    // Squared error of the deterministic first action on fixed observations.
    let probe = segment(&mut ChaCha8Rng::seed_from_u64(9), 200, |_, _| [0.0; AD]);
    let error = |ppo: &Ppo| {
        let means = ppo.mean_actions(&probe.obs);
        let rows = probe.obs.chunks(OD).zip(means.chunks(AD));
        rows.map(|(o, m)| (m[0] - (o[0] - 3.0) * 0.25).powi(2)).sum::<f32>() / 200.0
    };
    let before = error(&ppo);
    for _ in 0..30 {
        let snap = ppo.snapshot().unwrap();
        let (mut scratch, mut exploration) = (Scratch::default(), Exploration::new());
        let mut raw = vec![0.0; snap.out_width()];
        let mut s = segment(&mut rng, 256, |obs, _| {
            let mut a = [0.0; AD];
            snap.head_outputs(obs, &mut [], &mut raw, &mut scratch);
            exploration.sample(&snap, 0, &raw, &mut a, &mut noise);
            a
        });
        s.flags.iter_mut().for_each(|f| *f = TERMINATED);
        s.final_obs = s.obs.clone();
        let st = ppo.update(&[s]).unwrap();
        assert!(st.approx_kl.is_finite() && st.entropy.is_finite(), "{st:?}");
    }
    let after = error(&ppo);
    assert!(after < 0.5 * before, "squared error of the mean went from {before} to {after}");
}

#[test]
fn a_checkpoint_resumes_only_with_its_own_exploration() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut ppo = Ppo::new(gsde_cfg(), OD, AD, extrinsic(), 3).unwrap();
    ppo.update(&[random_segment(&mut rng, 256)]).unwrap();
    let ck = ppo.checkpoint().unwrap();
    let back = Ppo::resume(gsde_cfg(), OD, AD, extrinsic(), &ck).unwrap();
    assert_eq!(back.snapshot().unwrap(), ppo.snapshot().unwrap());
    let e = Ppo::resume(cfg(), OD, AD, extrinsic(), &ck).err().unwrap().to_string();
    assert!(e.contains("exploration"), "{e}");
}
