//! `mag bench learner`: the cost of the learners' updates and of the discriminator's scoring
//! and training at the sizes of the shipped configs, and peak memory.

use std::time::Instant;

use mag_discriminator::config::GailConfig;
use mag_discriminator::gail::Discriminator;
use mag_learner::activations;
use mag_learner::config::{MemoryConfig, NetConfig, PpoConfig, SacConfig};
use mag_learner::ppo::{Ppo, Signal};
use mag_learner::sac::Sac;
use mag_learner::segment::Segment;
use mag_protocol::expert::ExpertSet;
use mag_protocol::message::TRUNCATED;
use mag_protocol::snapshot::Activation;
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use mag_protocol::stats::median;

/// Random AUV-sized experience: `steps` in episodes of 1000.
fn segment(rng: &mut ChaCha8Rng, steps: usize) -> Segment {
    let mut s = Segment::default();
    for t in 0..steps {
        s.obs.extend((0..AUV_OBS_DIM).map(|_| rng.random_range(-3.0f32..3.0)));
        s.actions.extend((0..AUV_ACT_DIM).map(|_| rng.random_range(-1.5f32..1.5)));
        s.rewards.push(-0.001);
        let truncated = t % 1000 == 999;
        s.flags.push(if truncated { TRUNCATED } else { 0 });
        if truncated {
            s.final_obs.extend((0..AUV_OBS_DIM).map(|_| rng.random_range(-3.0f32..3.0)));
        }
    }
    s.next_obs = vec![0.0; AUV_OBS_DIM];
    s
}

/// Peak resident memory of this process (MB), from /proc.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

pub fn run(repeats: usize) -> anyhow::Result<()> {
    anyhow::ensure!(repeats > 0, "--repeats must be at least 1");
    // The swish kernel against burn's silu, alternated in one process so that the ratio is
    // measured under the same load.
    let (mut ours, mut burns) = (Vec::new(), Vec::new());
    for _ in 0..repeats {
        burns.push(activations::pass_seconds(activations::Kernel::Burn, 500));
        ours.push(activations::pass_seconds(activations::Kernel::Mag, 500));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let net = NetConfig { hidden: vec![128, 128], activation: Activation::Swish, ..NetConfig::default() };
    // The KL bound is off so that every update does all its epochs x 32 minibatches.
    let ppo_cfg = PpoConfig {
        buffer_size: 2048,
        batch_size: 64,
        epochs: 3,
        max_steps: 1_000_000,
        kl_delta: 0.0,
        policy: net.clone(),
        critic: net,
        ..PpoConfig::default()
    };
    // 3 passes: the paper's setting; 20: the shipped MAG config's (`configs/runs/mag-scene1.toml`);
    // and 3 with the paper's memory (256, sequences of 64 steps). Taken in turn in every repeat,
    // so that the memory's ratio to the feed-forward update is measured under the same load.
    let memory = MemoryConfig { size: 256, sequence_length: 64 };
    let variants = [(3u32, None), (20, None), (3, Some(memory))];
    let signals = vec![
        Signal { name: "extrinsic".into(), gamma: 0.9, bootstrap_terminals: false },
        Signal { name: "gail".into(), gamma: 0.99, bootstrap_terminals: true },
    ];
    let mut ppo_times = vec![Vec::new(); variants.len()];
    for r in 0..repeats {
        for (times, &(epochs, memory)) in ppo_times.iter_mut().zip(&variants) {
            let cfg = PpoConfig { epochs, memory, ..ppo_cfg.clone() };
            let mut ppo = Ppo::new(cfg, AUV_OBS_DIM, AUV_ACT_DIM, signals.clone(), r as u64)?;
            let mut seg = segment(&mut rng, 2048);
            let gail: Vec<f32> = (0..2048).map(|t| (t % 13) as f32 * 0.05).collect();
            seg.add_signal(&gail);
            seg.memory = vec![0.0; memory.map_or(0, |m| m.size as usize)];
            let t0 = Instant::now();
            let st = ppo.update(std::slice::from_ref(&seg))?;
            times.push(t0.elapsed().as_secs_f64());
            // With memory the episodes of 1000 steps are cut into 16 sequences each (15 of 64
            // steps and one of 40), and the last 48 steps make one more: 33 per pass.
            let want = if memory.is_some() { 33 * epochs } else { 32 * epochs };
            anyhow::ensure!(st.minibatches == want, "expected {want} minibatches, did {}", st.minibatches);
        }
    }

    let sac_cfg = SacConfig { warmup_steps: 0, ..SacConfig::default() };
    let updates = 200;
    let mut sac_rates = Vec::new();
    for r in 0..repeats {
        let mut sac = Sac::new(sac_cfg.clone(), AUV_OBS_DIM, AUV_ACT_DIM, r as u64)?;
        let seg = segment(&mut rng, 2048);
        for t in 0..2048 {
            let o = &seg.obs[t * AUV_OBS_DIM..(t + 1) * AUV_OBS_DIM];
            let a = &seg.actions[t * AUV_ACT_DIM..(t + 1) * AUV_ACT_DIM];
            sac.observe(o, a, -0.001, false, o)?;
        }
        sac.update()?; // first-use allocations out of the timing
        let t0 = Instant::now();
        for _ in 0..updates {
            sac.update()?;
        }
        sac_rates.push(f64::from(updates) / t0.elapsed().as_secs_f64());
    }
    // Discriminator: 2 x 128 swish on observation and action, ML-Agents schedule.
    let expert_seg = segment(&mut rng, 4096);
    let expert = ExpertSet {
        obs_dim: AUV_OBS_DIM,
        act_dim: AUV_ACT_DIM,
        obs: expert_seg.obs.clone(),
        actions: expert_seg.actions.clone(),
    };
    let (mut score_times, mut train_times) = (Vec::new(), Vec::new());
    for r in 0..repeats {
        let gail = GailConfig { use_actions: true, ..GailConfig::default() };
        let mut d = Discriminator::new(gail, expert.clone(), r as u64)?;
        let seg = segment(&mut rng, 2048);
        d.score(&seg.obs, &seg.actions)?;
        let t0 = Instant::now();
        for _ in 0..20 {
            d.score(&seg.obs, &seg.actions)?;
        }
        score_times.push(t0.elapsed().as_secs_f64() / 20.0);
        let t0 = Instant::now();
        let st = d.train(&seg.obs, &seg.actions)?;
        train_times.push(t0.elapsed().as_secs_f64());
        anyhow::ensure!(st.steps == 96, "expected 96 discriminator steps, did {}", st.steps);
    }
    println!("bench learner: burn 0.22.1 Flex, one thread, {repeats} repeats, medians");
    let mut t = crate::table::new(&["measure", "median", "unit", "target"]);
    let (ours, burns) = (median(ours), median(burns));
    for (what, v) in [("burn's silu", burns), ("mag's swish kernel", ours)] {
        t.add_row(vec![
            format!("swish forward + backward, [64, 128] inner node, {what}"),
            format!("{:.1}", v * 1e6),
            "us".into(),
            String::new(),
        ]);
    }
    t.add_row(vec![
        "swish kernel / burn's silu, same run".to_string(),
        format!("{:.2}", ours / burns),
        "x".into(),
        "< 1".into(),
    ]);
    // Targets of the learner-speed issue: 0.40 s for 20 passes, the 3-pass update in proportion,
    // and 300 SAC updates per second.
    let (feed_forward_3, with_memory) = (median(ppo_times[0].clone()), median(ppo_times[2].clone()));
    for ((times, (epochs, memory)), target) in
        ppo_times.into_iter().zip(variants).zip(["<= 0.06", "<= 0.40", ""])
    {
        let memory = match memory {
            Some(m) => format!(", memory {} in sequences of {}", m.size, m.sequence_length),
            None => String::new(),
        };
        t.add_row(vec![
            format!(
                "PPO update, buffer 2048, minibatch 64, {epochs} epochs, 2 x 128{memory}, two value heads"
            ),
            format!("{:.3}", median(times)),
            "s".into(),
            target.into(),
        ]);
    }
    t.add_row(vec![
        "PPO update with memory / without, 3 epochs, same run".to_string(),
        format!("{:.2}", with_memory / feed_forward_3),
        "x".into(),
        "<= 3".into(),
    ]);
    t.add_row(vec![
        "SAC, batch 128, 2 x 256, twin Q + targets + actor + temperature".to_string(),
        format!("{:.0}", median(sac_rates)),
        "updates/s".into(),
        ">= 300".into(),
    ]);
    t.add_row(vec![
        "GAIL scoring of 2048 steps, 2 x 128 on observation + action".to_string(),
        format!("{:.2}", median(score_times) * 1e3),
        "ms".into(),
        "<= 5".into(),
    ]);
    t.add_row(vec![
        "GAIL training pass, 96 steps of 64 policy + 64 expert, gradient penalty".to_string(),
        format!("{:.3}", median(train_times)),
        "s".into(),
        "<= 0.2".into(),
    ]);
    if let Some(mb) = peak_rss_mb() {
        t.add_row(vec![
            "peak resident memory of this process".to_string(),
            format!("{mb:.0}"),
            "MB".into(),
            "< 200".into(),
        ]);
    }
    println!("{t}");
    Ok(())
}
