//! The discriminator on the simulator: it learns to tell the expert from a random policy, and
//! refuses demonstrations that do not fit the run.

use mag_discriminator::config::{GailConfig, VailConfig};
use mag_discriminator::gail::Discriminator;
use mag_protocol::expert::ExpertSet;
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_sim::auv_env::{AuvEnv, AuvModel, Mode};
use mag_sim::env::Env;
use mag_sim::expert::Expert;
use mag_sim::rollout::{Recording, record};
use mag_sim::scene::Scene;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_policy_samples(scene: &Scene, steps: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut env = AuvEnv::new(AuvModel::new(scene.auv().unwrap()), Mode::Training);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut obs = vec![0.0; AUV_OBS_DIM];
    env.reset(seed, &mut obs).unwrap();
    let (mut all_obs, mut all_act) = (Vec::new(), Vec::new());
    for t in 0..steps {
        let a = [rng.random_range(-1.0f32..1.0), rng.random_range(-1.0f32..1.0)];
        all_obs.extend_from_slice(&obs);
        all_act.extend_from_slice(&a);
        if env.step(&a, &mut obs).unwrap().done() {
            env.reset(seed + t as u64 + 1, &mut obs).unwrap();
        }
    }
    (all_obs, all_act)
}

#[test]
fn expert_against_random_policy_is_told_apart_above_90_percent_within_500_steps() {
    let scene = Scene::load("scene1").unwrap();
    let cfg = scene.auv().unwrap();
    let mut expert = Expert::new(cfg);
    let demos = record(
        cfg,
        scene.config_hash(),
        &mut expert,
        Recording { episodes: 10, seed: 1, mode: Mode::Training, noise: 0.0, start: None },
    )
    .unwrap();
    let mut set =
        ExpertSet { obs_dim: AUV_OBS_DIM, act_dim: AUV_ACT_DIM, obs: Vec::new(), actions: Vec::new() };
    set.add(std::path::Path::new("memory"), &demos, scene.config_hash()).unwrap();
    // Observations only, as every run config uses it: with the actions as well, the planning
    // expert was told apart from random actions less well (0.93 / 0.83 held out).
    let gail = GailConfig { use_actions: false, steps_per_batch: 100, ..GailConfig::default() };
    let mut d = Discriminator::new(gail, set, 1).unwrap();
    // A random split of one pool of random-policy steps: trained on one part, judged on the
    // other (its state distribution is too broad for two separate runs to cover alike).
    let (pool_obs, pool_act) = random_policy_samples(&scene, 8192, 5);
    let mut idx: Vec<usize> = (0..8192).collect();
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(7));
    let take = |rows: &[usize]| -> (Vec<f32>, Vec<f32>) {
        let mut o = Vec::new();
        let mut a = Vec::new();
        for &i in rows {
            o.extend_from_slice(&pool_obs[i * AUV_OBS_DIM..(i + 1) * AUV_OBS_DIM]);
            a.extend_from_slice(&pool_act[i * AUV_ACT_DIM..(i + 1) * AUV_ACT_DIM]);
        }
        (o, a)
    };
    let (obs, act) = take(&idx[..6144]);
    let (obs2, act2) = take(&idx[6144..]);
    let before = d.score(&obs, &act).unwrap();
    let mut last = None;
    for _ in 0..5 {
        last = Some(d.train(&obs, &act).unwrap());
    }
    let stats = last.unwrap();
    assert_eq!(d.counters().updates, 500);
    assert!(stats.disc_loss.is_finite() && stats.gradient_penalty.is_finite(), "{stats:?}");
    let (acc_e, acc_p) = d.accuracy(&obs2, &act2).unwrap();
    eprintln!("held-out accuracy: expert {acc_e:.3}, policy {acc_p:.3}");
    assert!((acc_e + acc_p) / 2.0 > 0.9, "accuracy expert {acc_e}, policy {acc_p}");
    let after = d.score(&obs2, &act2).unwrap();
    assert_eq!((before.version, after.version), (0, 5));
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    assert!(mean(&after.rewards) < mean(&before.rewards), "the random policy earns less imitation reward");
}

#[test]
fn demonstrations_of_another_scene_or_shape_are_refused_with_the_file_named() {
    let dir = std::env::temp_dir().join(format!("mag-gail-demos-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene2 = Scene::load("scene2").unwrap();
    let cfg2 = scene2.auv().unwrap();
    let mut expert = Expert::new(cfg2);
    let demos = record(
        cfg2,
        scene2.config_hash(),
        &mut expert,
        Recording { episodes: 1, seed: 1, mode: Mode::Training, noise: 0.0, start: None },
    )
    .unwrap();
    let path = dir.join("scene2.magdemo");
    demos.write(&path).unwrap();
    let scene1 = Scene::load("scene1").unwrap();
    let e = ExpertSet::load(std::slice::from_ref(&path), AUV_OBS_DIM, AUV_ACT_DIM, scene1.config_hash())
        .unwrap_err()
        .to_string();
    assert!(e.contains("scene2.magdemo") && e.contains("scene"), "{e}");
    let e = ExpertSet::load(std::slice::from_ref(&path), AUV_OBS_DIM + 1, AUV_ACT_DIM, scene2.config_hash())
        .unwrap_err()
        .to_string();
    assert!(e.contains("scene2.magdemo") && e.contains("observation"), "{e}");
    let ok = ExpertSet::load(&[path], AUV_OBS_DIM, AUV_ACT_DIM, scene2.config_hash()).unwrap();
    assert_eq!(ok.len(), demos.len());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_checkpoint_restores_the_discriminator_exactly() {
    let scene = Scene::load("scene1").unwrap();
    let (eobs, eact) = random_policy_samples(&scene, 512, 1);
    let set = ExpertSet { obs_dim: AUV_OBS_DIM, act_dim: AUV_ACT_DIM, obs: eobs, actions: eact };
    let (obs, act) = random_policy_samples(&scene, 256, 2);
    let vail = GailConfig {
        vail: Some(VailConfig { initial_beta: 0.3, ..VailConfig::default() }),
        ..GailConfig::default()
    };
    for cfg in [GailConfig::default(), vail] {
        let mut d = Discriminator::new(cfg.clone(), set.clone(), 4).unwrap();
        d.train(&obs, &act).unwrap();
        let ck = d.checkpoint().unwrap();
        let mut back = Discriminator::resume(cfg.clone(), set.clone(), &ck).unwrap();
        assert_eq!(back.counters(), d.counters());
        let (a, b) = (d.train(&obs, &act).unwrap(), back.train(&obs, &act).unwrap());
        assert_eq!(a, b, "{:?}", cfg.vail);
        assert_eq!(back.score(&obs, &act).unwrap(), d.score(&obs, &act).unwrap());
        // A bottleneck cannot be added to, or dropped from, a discriminator trained without it.
        let other =
            GailConfig { vail: if cfg.vail.is_some() { None } else { Some(VailConfig::default()) }, ..cfg };
        let e = Discriminator::resume(other, set.clone(), &ck).err().expect("refused").to_string();
        assert!(e.contains("bottleneck"), "{e}");
    }
}

/// Observations and actions of a run of steps.
type Steps = (Vec<f32>, Vec<f32>);

/// One pool of scene-1 expert steps and random-policy steps split for training and judging.
fn expert_and_random_pools() -> (ExpertSet, Steps, Steps) {
    let scene = Scene::load("scene1").unwrap();
    let cfg = scene.auv().unwrap();
    let demos = record(
        cfg,
        scene.config_hash(),
        &mut Expert::new(cfg),
        Recording { episodes: 10, seed: 1, mode: Mode::Training, noise: 0.0, start: None },
    )
    .unwrap();
    let mut set =
        ExpertSet { obs_dim: AUV_OBS_DIM, act_dim: AUV_ACT_DIM, obs: Vec::new(), actions: Vec::new() };
    set.add(std::path::Path::new("memory"), &demos, scene.config_hash()).unwrap();
    let (obs, act) = random_policy_samples(&scene, 8192, 5);
    let split = 6144;
    let train = (obs[..split * AUV_OBS_DIM].to_vec(), act[..split * AUV_ACT_DIM].to_vec());
    let judge = (obs[split * AUV_OBS_DIM..].to_vec(), act[split * AUV_ACT_DIM..].to_vec());
    (set, train, judge)
}

#[test]
fn the_variational_bottleneck_holds_its_kl_down_and_still_tells_expert_from_random() {
    let (set, (obs, act), (obs2, act2)) = expert_and_random_pools();
    // Without pressure (beta fixed at 0) the code spreads as far as the classifier likes; the
    // dual step (here larger than ML-Agents' 5e-4, to act within 500 Adam steps) reins it in.
    let run = |beta_step: f64| {
        let vail = VailConfig { beta_step, ..VailConfig::default() };
        let gail = GailConfig { steps_per_batch: 100, vail: Some(vail), ..GailConfig::default() };
        let mut d = Discriminator::new(gail, set.clone(), 1).unwrap();
        let mut last = None;
        for _ in 0..5 {
            last = Some(d.train(&obs, &act).unwrap());
        }
        (last.unwrap(), d.accuracy(&obs2, &act2).unwrap())
    };
    let (free, _) = run(0.0);
    let (held, (acc_e, acc_p)) = run(0.02);
    let (kl_free, kl_held) = (free.vail_kl.unwrap(), held.vail_kl.unwrap());
    eprintln!(
        "KL free {kl_free:.3}, held {kl_held:.3} (beta {:?}); accuracy {acc_e:.3} / {acc_p:.3}",
        held.vail_beta
    );
    assert_eq!(free.vail_beta, Some(0.0));
    assert!(held.vail_beta.unwrap() > 0.0, "{held:?}");
    assert!(kl_held < kl_free, "KL held {kl_held} vs free {kl_free}");
    assert!((acc_e + acc_p) / 2.0 > 0.85, "accuracy expert {acc_e}, policy {acc_p}");
    let names: Vec<String> = held.metrics().into_iter().map(|(n, _)| n).collect();
    assert!(names.contains(&"vail_kl".to_string()) && names.contains(&"vail_beta".to_string()));
}
