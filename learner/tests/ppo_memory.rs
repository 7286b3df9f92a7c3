//! PPO with memory: the policy file acts as the learner does, updates start every sequence from
//! the memory the actor had, a task that needs memory is learned, and checkpoints keep it.

use mag_learner::config::{MemoryConfig, NetConfig, PpoConfig, Schedule};
use mag_learner::error::LearnerError;
use mag_learner::ppo::{Ppo, Signal};
use mag_learner::segment::Segment;
use mag_protocol::message::TRUNCATED;
use mag_protocol::snapshot::{Activation, PolicySnapshot, Scratch};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OD: usize = 3;
const AD: usize = 2;

fn cfg(size: u32, sequence_length: u32, hidden: Vec<u32>) -> PpoConfig {
    PpoConfig {
        buffer_size: 256,
        batch_size: 64,
        max_steps: 100_000,
        policy: NetConfig { hidden, activation: Activation::Swish, ..NetConfig::default() },
        critic: NetConfig { hidden: vec![32], activation: Activation::Tanh, ..NetConfig::default() },
        memory: Some(MemoryConfig { size, sequence_length }),
        ..PpoConfig::default()
    }
}

fn extrinsic() -> Vec<Signal> {
    vec![Signal { name: "extrinsic".into(), gamma: 0.9, bootstrap_terminals: false }]
}

#[test]
fn the_policy_file_acts_as_the_learner_over_a_64_step_sequence_within_1e_5() {
    let ppo = Ppo::new(cfg(256, 64, vec![128, 128]), OD, AD, extrinsic(), 3).unwrap();
    let snap = ppo.snapshot().unwrap();
    assert_eq!(snap.memory_size(), 256);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let obs: Vec<f32> = (0..64 * OD).map(|_| rng.random_range(-3.0..3.0)).collect();
    let start: Vec<f32> = (0..256).map(|_| rng.random_range(-1.0..1.0)).collect();
    let (burn, burn_memory) = ppo.mean_actions_from(&obs, &start);
    let (mut memory, mut scratch, mut worst) = (start, Scratch::default(), 0.0f32);
    for t in 0..64 {
        let mut a = [0.0f32; AD];
        snap.mean_action(&obs[t * OD..(t + 1) * OD], &mut memory, &mut a, &mut scratch);
        for (x, y) in a.iter().zip(&burn[t * AD..(t + 1) * AD]) {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(worst < 1e-5, "largest difference of the means {worst}");
    // The cell state sums over the sequence and grows past 1 (about 6 here): its rounding is
    // compared relative to its size.
    let worst_memory =
        memory.iter().zip(&burn_memory).map(|(x, y)| (x - y).abs() / y.abs().max(1.0)).fold(0.0f32, f32::max);
    assert!(worst_memory < 1e-5, "largest relative difference of the memories {worst_memory}");
}

/// The cue task: an episode of `LEN` steps shows a cue of +-1 in its first observation only,
/// and every step pays -(a_0 - cue)^2. Without memory the best is the cue at the first step and
/// 0 after it, a mean reward of -(LEN - 1) / LEN per step.
const LEN: usize = 7;

/// One environment of the cue task acted by the policy file, as an actor does.
struct CueEnv {
    t: usize,
    cue: f32,
    memory: Vec<f32>,
}

impl CueEnv {
    fn new(size: usize) -> Self {
        Self { t: 0, cue: 1.0, memory: vec![0.0; size] }
    }

    /// `steps` steps as one segment (it may begin and end inside episodes); returns it with the
    /// log-probability the acting policy gave each action.
    fn segment(&mut self, snap: &PolicySnapshot, steps: usize, rng: &mut ChaCha8Rng) -> (Segment, Vec<f32>) {
        let mut s = Segment { memory: self.memory.clone(), ..Segment::default() };
        let mut log_probs = Vec::new();
        let mut scratch = Scratch::default();
        for _ in 0..steps {
            if self.t == 0 {
                self.cue = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            }
            let obs = [if self.t == 0 { self.cue } else { 0.0 }, 1.0, self.t as f32 / LEN as f32];
            let mut a = [0.0f32; AD];
            log_probs.push(snap.sample_action(&obs, &mut self.memory, &mut a, &mut scratch, rng));
            s.obs.extend_from_slice(&obs);
            s.actions.extend_from_slice(&a);
            s.rewards.push(-(a[0].clamp(-2.0, 2.0) - self.cue).powi(2));
            self.t += 1;
            let flags = if self.t == LEN { TRUNCATED } else { 0 };
            s.flags.push(flags);
            if flags != 0 {
                s.final_obs.extend_from_slice(&[0.0, 1.0, 1.0]);
                self.t = 0;
                self.memory.fill(0.0);
            }
        }
        s.next_obs = vec![if self.t == 0 { self.cue } else { 0.0 }, 1.0, self.t as f32 / LEN as f32];
        (s, log_probs)
    }
}

#[test]
fn every_sequence_starts_from_the_memory_the_actor_had() {
    // Sequences of 4 steps in episodes of 7: each episode is cut once by length and once by its
    // end, and segments of 60 steps begin and end inside episodes.
    let ppo = Ppo::new(cfg(16, 4, vec![8]), OD, AD, extrinsic(), 5).unwrap();
    let snap = ppo.snapshot().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut envs = [CueEnv::new(16), CueEnv::new(16)];
    for e in &mut envs {
        e.segment(&snap, 11, &mut rng);
    }
    let mut segments = Vec::new();
    let mut actor = Vec::new();
    for e in &mut envs {
        for _ in 0..2 {
            let (s, lp) = e.segment(&snap, 60, &mut rng);
            assert!(s.memory.iter().any(|m| *m != 0.0), "the segment starts mid-episode");
            segments.push(s);
            actor.extend(lp);
        }
    }
    let learner = ppo.buffer_log_probs(&segments).unwrap();
    let worst = learner.iter().zip(&actor).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "largest log-probability difference {worst}");
    // A segment without the memory it started from is refused, naming the field.
    segments[1].memory.clear();
    let err = ppo.buffer_log_probs(&segments).unwrap_err();
    assert!(matches!(err, LearnerError::Shape { what: "segment memory", found: 0, expected: 16 }), "{err}");
}

#[test]
fn a_policy_with_memory_learns_the_cue_task_beyond_what_a_feed_forward_one_can() {
    let mut c = cfg(32, 8, vec![32]);
    c.learning_rate = 3e-3;
    c.schedule = Schedule::Constant;
    c.epochs = 8;
    c.beta = 0.0;
    c.kl_delta = 0.0;
    c.init_log_std = -1.0;
    let mut ppo = Ppo::new(c, OD, AD, extrinsic(), 7).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut envs = [CueEnv::new(32), CueEnv::new(32)];
    let mut rewards = Vec::new();
    for _ in 0..60 {
        let snap = ppo.snapshot().unwrap();
        let segments: Vec<Segment> = envs.iter_mut().map(|e| e.segment(&snap, 128, &mut rng).0).collect();
        let mean = segments.iter().flat_map(|s| &s.rewards).sum::<f32>() / 256.0;
        rewards.push(mean);
        let st = ppo.update(&segments).unwrap();
        assert!(st.approx_kl.is_finite() && st.policy_loss.is_finite(), "{st:?}");
    }
    let last = rewards[50..].iter().sum::<f32>() / 10.0;
    let bound = -((LEN - 1) as f32) / LEN as f32;
    assert!(last > bound + 0.2, "mean reward {last}, feed-forward bound {bound}: {rewards:?}");
}

#[test]
fn a_checkpoint_keeps_the_memory_and_refuses_another_one() {
    let c = cfg(16, 4, vec![8]);
    let mut ppo = Ppo::new(c.clone(), OD, AD, extrinsic(), 9).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let mut env = CueEnv::new(16);
    let snap = ppo.snapshot().unwrap();
    let (s, _) = env.segment(&snap, 256, &mut rng);
    ppo.update(std::slice::from_ref(&s)).unwrap();
    let ck = ppo.checkpoint().unwrap();
    let resumed = Ppo::resume(c.clone(), OD, AD, extrinsic(), &ck).unwrap();
    assert_eq!(resumed.snapshot().unwrap(), ppo.snapshot().unwrap());
    let (s2, _) = env.segment(&ppo.snapshot().unwrap(), 256, &mut rng);
    let (mut a, mut b) = (ppo, resumed);
    assert_eq!(a.update(std::slice::from_ref(&s2)).unwrap(), b.update(std::slice::from_ref(&s2)).unwrap());
    assert_eq!(a.snapshot().unwrap(), b.snapshot().unwrap());
    let mut other = c.clone();
    other.memory = Some(MemoryConfig { size: 32, sequence_length: 4 });
    let err = Ppo::resume(other, OD, AD, extrinsic(), &ck).err().expect("another memory is refused");
    assert!(err.to_string().contains("memory"), "{err}");
    let mut none = c;
    none.memory = None;
    assert!(Ppo::resume(none, OD, AD, extrinsic(), &ck).is_err());
}

#[test]
fn a_minibatch_must_be_whole_sequences() {
    let err =
        Ppo::new(cfg(16, 48, vec![8]), OD, AD, extrinsic(), 1).err().expect("64 is not a multiple of 48");
    assert!(err.to_string().contains("sequence_length"), "{err}");
    let err = Ppo::new(cfg(15, 8, vec![8]), OD, AD, extrinsic(), 1).err().expect("an odd memory");
    assert!(err.to_string().contains("memory.size"), "{err}");
}
