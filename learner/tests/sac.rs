//! SAC learner: the squashed snapshot matches burn, updates run and checkpoints round-trip.

use mag_learner::config::{ExplorationNoise, NetConfig, SacConfig};
use mag_learner::sac::Sac;
use mag_protocol::exploration::Exploration;
use mag_protocol::snapshot::{Activation, Head, PolicySnapshot, Scratch};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OD: usize = 4;
const AD: usize = 2;

fn cfg() -> SacConfig {
    let net = NetConfig { hidden: vec![32, 32], activation: Activation::Relu, ..NetConfig::default() };
    SacConfig {
        batch_size: 32,
        buffer_size: 500,
        warmup_steps: 50,
        actor: net.clone(),
        critic: net,
        ..SacConfig::default()
    }
}

fn fill(sac: &mut Sac, rng: &mut ChaCha8Rng, n: usize) {
    for _ in 0..n {
        let obs: Vec<f32> = (0..OD).map(|_| rng.random_range(-3.0..3.0)).collect();
        let a = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let next: Vec<f32> = obs.iter().map(|o| o * 0.9).collect();
        sac.observe(&obs, &a, -(a[0] - 0.3).powi(2), false, &next).unwrap();
    }
}

/// A learner after 20 updates on 100 random transitions, its policy file, and 64 observations on
/// which the policy file's deterministic actions are checked to be burn's within 1e-5.
fn trained_and_exported(config: SacConfig, rng: &mut ChaCha8Rng) -> (PolicySnapshot, Vec<f32>) {
    let mut sac = Sac::new(config, OD, AD, 3).unwrap();
    fill(&mut sac, rng, 100);
    for _ in 0..20 {
        let st = sac.update().unwrap();
        assert!(st.q_loss.is_finite() && st.entropy.is_finite(), "{st:?}");
    }
    let snap = sac.snapshot().unwrap();
    snap.validate().unwrap();
    let obs: Vec<f32> = (0..64 * OD).map(|_| rng.random_range(-5.0..5.0)).collect();
    let burn = sac.mean_actions(&obs);
    let mut ours = vec![0.0; 64 * AD];
    snap.mean_actions(&obs, &mut [], &mut ours, &mut Scratch::default());
    let worst = burn.iter().zip(&ours).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "largest difference {worst}");
    (snap, obs)
}

#[test]
fn squashed_snapshot_computes_the_burn_forward_pass_within_1e_5() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (snap, obs) = trained_and_exported(cfg(), &mut rng);
    // Sampled actions stay in (-1, 1) and their log-probability is the density's.
    let mut a = [0.0; AD];
    let mut scratch = Scratch::default();
    let lp = snap.sample_action(&obs[..OD], &mut [], &mut a, &mut scratch, &mut rng);
    assert!(a.iter().all(|v| v.abs() < 1.0));
    let mut raw = vec![0.0; snap.out_width()];
    snap.head_outputs(&obs[..OD], &mut [], &mut raw, &mut scratch);
    assert!((snap.log_prob(&raw, &a) - lp).abs() < 1e-3, "{} vs {lp}", snap.log_prob(&raw, &a));
}

#[test]
fn warm_up_comes_first_and_updates_follow() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut sac = Sac::new(cfg(), OD, AD, 3).unwrap();
    fill(&mut sac, &mut rng, 49);
    assert!(sac.warming_up());
    assert_eq!(sac.updates_due(), 0);
    fill(&mut sac, &mut rng, 1);
    assert_eq!(sac.updates_due(), 1);
    let st = sac.update().unwrap();
    assert!(st.q_loss.is_finite() && st.alpha > 0.0 && st.entropy.is_finite(), "{st:?}");
}

#[test]
fn update_every_spaces_the_rounds_of_updates() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut sac = Sac::new(SacConfig { update_every: 4, updates_per_step: 2, ..cfg() }, OD, AD, 3).unwrap();
    fill(&mut sac, &mut rng, 50);
    let mut due = Vec::new();
    for _ in 0..8 {
        fill(&mut sac, &mut rng, 1);
        due.push(sac.updates_due());
    }
    // env steps 51..=58: rounds at 52 and 56.
    assert_eq!(due, [0, 2, 0, 0, 0, 2, 0, 0]);
}

#[test]
fn a_checkpoint_restores_every_network_and_the_replay() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut sac = Sac::new(cfg(), OD, AD, 3).unwrap();
    fill(&mut sac, &mut rng, 80);
    for _ in 0..5 {
        sac.update().unwrap();
    }
    let ck = sac.checkpoint().unwrap();
    let mut back = Sac::resume(cfg(), OD, AD, &ck).unwrap();
    assert_eq!(back.counters(), sac.counters());
    for _ in 0..3 {
        sac.update().unwrap();
        back.update().unwrap();
    }
    assert_eq!(back.snapshot().unwrap().weights, sac.snapshot().unwrap().weights);
    let mut other = cfg();
    other.critic.hidden = vec![64, 64];
    let e = Sac::resume(other, OD, AD, &ck).err().unwrap().to_string();
    assert!(e.contains("critic network"), "{e}");
}

fn gsde() -> SacConfig {
    SacConfig { exploration: ExplorationNoise::Gsde, gsde_resample_every: 3, ..cfg() }
}

#[test]
fn a_gsde_actor_exports_the_burn_forward_pass_and_samples_within_bounds() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (snap, obs) = trained_and_exported(gsde(), &mut rng);
    assert_eq!(snap.head, Head::StateDependent { resample_every: 3, squashed: true });
    assert_eq!(snap.log_std.len(), 32 * AD);
    let mut raw = vec![0.0; snap.out_width()];
    let mut exploration = Exploration::new();
    for o in obs.chunks(OD) {
        snap.head_outputs(o, &mut [], &mut raw, &mut Scratch::default());
        let mut a = [0.0; AD];
        let lp = exploration.sample(&snap, 0, &raw, &mut a, &mut rng);
        assert!(a.iter().all(|v| v.abs() < 1.0));
        assert!((snap.log_prob(&raw, &a) - lp).abs() < 1e-3, "{} vs {lp}", snap.log_prob(&raw, &a));
    }
}

#[test]
fn both_explorations_learn_the_best_action_of_a_bandit() {
    // Reward -(a_0 - 0.3)^2 on random actions: the actor's deterministic first action moves to
    // 0.3.
    for c in [cfg(), gsde()] {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut sac =
            Sac::new(SacConfig { learning_rate: 1e-3, q_learning_rate: 1e-3, ..c.clone() }, OD, AD, 3)
                .unwrap();
        fill(&mut sac, &mut rng, 500);
        let obs: Vec<f32> = (0..32 * OD).map(|_| rng.random_range(-3.0..3.0)).collect();
        let miss = |sac: &Sac| {
            let a = sac.mean_actions(&obs);
            a.chunks(AD).map(|a| (a[0] - 0.3).abs()).sum::<f32>() / 32.0
        };
        let before = miss(&sac);
        for _ in 0..400 {
            sac.update().unwrap();
        }
        let after = miss(&sac);
        assert!(after < 0.1 && after < before, "{:?}: |a_0 - 0.3| from {before} to {after}", c.exploration);
    }
}
