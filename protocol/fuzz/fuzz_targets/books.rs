#![no_main]
//! The learner's books driven by chunks and ledgers the input chooses: nothing panics (the fuzz
//! build checks overflow), the books add up after every message, and an honest actor whose
//! chunks arrive lost, repeated and reordered as the input says, among forged chunks and
//! ledgers of other actors, ends with exactly what its last ledger says it published.
use libfuzzer_sys::fuzz_target;
use mag_protocol::books::{Accounting, Counts, Limits};
use mag_protocol::floats::Floats;
use mag_protocol::message::{Ledger, StreamTally, TrajectoryChunk};

/// The input, read a byte or a word at a time (zeros once it is used up).
struct Input<'a>(&'a [u8]);

impl Input<'_> {
    fn byte(&mut self) -> u8 {
        let (b, rest) = self.0.split_first().map_or((0, &[][..]), |(b, r)| (*b, r));
        self.0 = rest;
        b
    }

    fn word(&mut self) -> u64 {
        u64::from_le_bytes(std::array::from_fn(|_| self.byte()))
    }
}

const HONEST: u32 = 0;
const INCARNATION: u64 = 7;

fn chunk(actor: u32, incarnation: u64, env: u32, at: Counts, steps: usize, done: u8) -> TrajectoryChunk {
    let flags: Vec<u8> = (0..steps).map(|i| (done >> (i % 8)) & 1).collect();
    let dones = flags.iter().filter(|f| **f != 0).count();
    TrajectoryChunk {
        run: "r".into(),
        actor,
        incarnation,
        env,
        seq: at.chunks,
        first_step: at.steps,
        first_episode: at.episodes,
        policy_version: 0,
        obs_dim: 1,
        act_dim: 1,
        obs: Floats(vec![0.0; steps]),
        actions: Floats(vec![0.0; steps]),
        log_probs: Floats(vec![0.0; steps]),
        rewards: Floats(vec![0.0; steps]),
        flags,
        final_obs: Floats(vec![0.0; dones]),
        next_obs: Floats(vec![0.0]),
        memory: Floats::default(),
    }
}

fn ledger(actor: u32, incarnation: u64, tallies: &[Counts], last: bool) -> Ledger {
    let streams = tallies
        .iter()
        .enumerate()
        .map(|(env, t)| StreamTally { env: env as u32, chunks: t.chunks, steps: t.steps, episodes: t.episodes })
        .collect();
    Ledger { run: "r".into(), actor, incarnation, last, streams }
}

fuzz_target!(|data: &[u8]| {
    let mut input = Input(data);
    let limits = Limits { credit_window: 4, chunk_steps: 8, streams: 12 };
    let mut books = Accounting::new(input.byte() & 1 == 1, limits);
    // The honest actor's two streams: where each stands, and every chunk it sent.
    let mut tallies = [Counts::default(); 2];
    let mut sent: Vec<TrajectoryChunk> = Vec::new();
    // Its first ledger opens its streams before any forged chunk can fill the books.
    books.ledger(&ledger(HONEST, INCARNATION, &tallies, false));
    while !input.0.is_empty() {
        let flags = input.byte();
        let (problem, stale, stopped) = (flags & 8 != 0, flags & 16 != 0, flags & 32 != 0);
        let problem = problem.then_some("non_finite");
        match flags % 8 {
            0..=2 => {
                let env = (input.byte() % 2) as usize;
                let c = chunk(HONEST, INCARNATION, env as u32, tallies[env], 1 + (input.byte() % 8) as usize, input.byte());
                tallies[env].add(Counts::of(&c));
                if flags & 64 == 0 {
                    books.admit(&c, problem, stale, stopped);
                }
                sent.push(c);
            }
            3 if !sent.is_empty() => {
                let c = &sent[input.byte() as usize % sent.len()];
                books.admit(c, problem, stale, stopped);
            }
            4 => {
                let at = Counts { chunks: input.word(), steps: input.word(), episodes: input.word() };
                let c = chunk(1 + u32::from(input.byte() % 3), input.word(), u32::from(input.byte() % 4), at, (input.byte() % 12) as usize, input.byte());
                books.admit(&c, problem, stale, stopped);
            }
            5 => {
                let t = [Counts { chunks: input.word(), steps: input.word(), episodes: input.word() }];
                books.ledger(&ledger(1 + u32::from(input.byte() % 3), input.word(), &t, flags & 64 != 0));
            }
            6 => books.ledger(&ledger(HONEST, INCARNATION, &tallies, false)),
            _ => {
                books.expire(1 + u32::from(input.byte() % 3), input.word());
            }
        }
        assert!(books.adds_up(), "{books:?}");
    }
    books.ledger(&ledger(HONEST, INCARNATION, &tallies, true));
    books.close();
    assert!(books.adds_up(), "{books:?}");
    let mut total = Counts::default();
    tallies.iter().for_each(|t| total.add(*t));
    let published = books.published_by_actor.get(&HONEST).and_then(|m| m.get(&format!("{INCARNATION:016x}")));
    assert_eq!(published.copied().unwrap_or_default(), total, "{books:?}");
});
