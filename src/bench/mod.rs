//! `mag bench`: measurements of whole subsystems, reported as medians over repeats: the Zenoh
//! transport, the learners' updates, the distributed runtime. The micro-benchmarks (simulator
//! steps, the policy forward pass, the codec) are divan benches: `cargo bench`.

mod drive;
mod learner;
mod protocol;
mod runtime;
mod secure;

use clap::{Args, Subcommand};

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Subcommand, Debug)]
enum BenchWhat {
    /// Zenoh on loopback: chunk throughput and policy-update latency to 8 subscribers.
    Protocol {
        /// Repeats; the median is reported.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// `mag drive` on loopback: latency from a vehicle's observation to its command.
    Drive {
        /// Observations timed (after 200 not timed).
        #[arg(long, default_value_t = 5000)]
        samples: usize,
    },
    /// PPO and SAC updates and GAIL scoring and training on burn (one thread), and the
    /// process's peak memory.
    Learner {
        /// Repeats; the median is reported.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// The distributed runtime: sampling throughput with 1, 2, 4 and 8 actor processes with
    /// and without training, and the wall time of 100 000-step PPO, GAIL and MAG runs.
    Runtime {
        /// Env steps per run.
        #[arg(long, default_value_t = 100_000)]
        steps: u64,
        /// Scratch folder for the runs.
        #[arg(long, default_value = "runs/bench-runtime")]
        out: std::path::PathBuf,
    },
    /// A secure run against a plain one: policy-update latency to 8 subscribers through a
    /// router, and the shipped MAG config's training wall time, measured in the same run.
    Secure {
        /// Env steps per MAG run.
        #[arg(long, default_value_t = 100_000)]
        steps: u64,
        /// Runs of each kind, interleaved; the medians are compared.
        #[arg(long, default_value_t = 2)]
        repeats: usize,
        /// Scratch folder for the certificates and runs (replaced).
        #[arg(long, default_value = "runs/bench-secure")]
        out: std::path::PathBuf,
    },
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    match a.what {
        BenchWhat::Protocol { repeats } => protocol::run(repeats),
        BenchWhat::Learner { repeats } => learner::run(repeats),
        BenchWhat::Drive { samples } => drive::run(samples),
        BenchWhat::Runtime { steps, out } => runtime::run(steps, &out),
        BenchWhat::Secure { steps, repeats, out } => secure::run(steps, repeats, &out),
    }
}
