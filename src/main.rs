//! `mag`: the command-line edge of the project. Each subcommand's arguments and their handling
//! live in the `mag` library; here they are parsed and dispatched, and an error becomes one clear
//! message and a non-zero exit.

use clap::{Parser, Subcommand};
use mag::{
    bench, certs, config_doc, demo, eval, experiment, inspect, learn, onnx, progress, runtime, scene_sweep,
};

/// Multi-agent GAIL for AUV target tracking.
#[derive(Parser, Debug)]
#[command(name = "mag", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Record expert demonstrations to a file.
    Demo(demo::DemoArgs),
    /// Run the paper's Monte Carlo tracking test on a policy.
    Eval(eval::EvalArgs),
    /// The expert's tracking test over current speeds and target noise levels: how strong a
    /// scene's disturbance may be for a controller to hold the target.
    SceneSweep(scene_sweep::SweepArgs),
    /// Check a demonstration file and summarise it.
    Inspect(inspect::InspectArgs),
    /// Train in one process, synchronously (no Zenoh): reproducible, resumable.
    Learn(learn::LearnArgs),
    /// Reproduce the paper's experiments: every algorithm in every scene, Tables 1-4 and figures.
    Experiment(experiment::ExperimentArgs),
    /// Train with actor, learner and discriminator processes on one machine (embedded Zenoh).
    Train(runtime::train::TrainArgs),
    /// An actor process: environments acting with the current policy.
    Actor(runtime::actor::ActorArgs),
    /// The learner process: PPO or SAC updates, policy broadcast, checkpoints.
    Learner(runtime::learner::LearnerArgs),
    /// The discriminator process: GAIL scoring and training.
    Discriminator(runtime::discriminator::DiscriminatorArgs),
    /// A trained policy as the controller of vehicles over Zenoh (`mag/<run>/vehicle/<id>/...`).
    Drive(runtime::drive::DriveArgs),
    /// A Zenoh router for runs across hosts.
    Router(runtime::router::RouterArgs),
    /// Make a secure run's authority, certificates, passwords and Zenoh configs (`--secure DIR`).
    Certs(certs::CertsArgs),
    /// Live table of a run's metrics.
    Monitor(runtime::monitor::MonitorArgs),
    /// Measure throughput.
    Bench(bench::BenchArgs),
    /// Write a policy file as an ONNX model: `mag export --onnx POLICY.magpol OUT.onnx`.
    Export(onnx::ExportArgs),
    /// Run configs: `mag config show --config C [--set KEY=VALUE ...]`.
    #[command(subcommand)]
    Config(ConfigCommand),
    /// Print a scene's resolved config, every field explicit.
    Scene {
        /// Built-in scene name or path to a scene TOML file.
        scene: String,
    },
}

#[derive(Subcommand, Debug)]
enum ConfigCommand {
    /// Print a run config resolved: every default filled in, each field with its documentation.
    Show(config_doc::ShowArgs),
}

/// Runs an async subcommand on a multi-thread runtime (Zenoh needs one).
fn block_on(f: impl std::future::Future<Output = anyhow::Result<()>>) -> anyhow::Result<()> {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?.block_on(f)
}

fn main() -> std::process::ExitCode {
    // mag's own INFO lines; zenoh's from WARN up (its INFO lines are for zenoh's developers).
    // RUST_LOG replaces this.
    // Denials of a secure router's access rules are said at WARN too (see runtime::denials).
    use tracing_subscriber::Layer;
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    tracing_subscriber::registry()
        .with(tracing_subscriber::fmt::layer().with_writer(|| progress::LogWriter).with_filter(filter))
        .with(runtime::denials::Denials::default().with_filter(runtime::denials::Denials::filter()))
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Eval(a) => eval::run(a),
        Command::SceneSweep(a) => scene_sweep::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Learn(a) => learn::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Train(a) => block_on(runtime::train::run(a)),
        Command::Actor(a) => block_on(runtime::actor::run(a)),
        Command::Learner(a) => block_on(runtime::learner::run(a)),
        Command::Discriminator(a) => block_on(runtime::discriminator::run(a)),
        Command::Router(a) => block_on(runtime::router::run(a)),
        Command::Drive(a) => block_on(runtime::drive::run(a)),
        Command::Certs(a) => certs::run(a),
        Command::Monitor(a) => block_on(runtime::monitor::run(a)),
        Command::Bench(a) => bench::run(a),
        Command::Config(ConfigCommand::Show(a)) => config_doc::show(a),
        Command::Export(a) => onnx::run(a),
        Command::Scene { scene } => {
            mag_sim::scene::Scene::load(&scene).map(|s| print!("{}", s.to_toml())).map_err(Into::into)
        }
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
