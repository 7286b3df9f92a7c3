//! What every runtime process shares: Zenoh endpoint arguments, the run's keys, and the
//! shutdown signal (Ctrl-C, SIGTERM, or a Control::Stop on the run's control key).

use std::path::PathBuf;

use clap::Args;
use mag_protocol::keys::RunKeys;
use mag_protocol::secure::{Principal, SecureDir};
use mag_protocol::transport::{Mode, Secure, TransportConfig};
use tokio::sync::watch;

/// Zenoh session flags of every process.
#[derive(Args, Debug, Clone)]
pub struct NetArgs {
    /// Run id: every key of the run lives under `mag/<run>/`.
    #[arg(long, default_value = "default")]
    pub run: String,
    /// Endpoint to connect to, e.g. `tcp/10.0.0.1:7447` (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. `tcp/0.0.0.0:7447` (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// `peer` or `client` (through a router only). Default: the Zenoh config file's mode, else
    /// peer; client with `--secure`.
    #[arg(long)]
    pub mode: Option<String>,
    /// A Zenoh JSON5 config file. Its settings stand where no flag above is given (the flags
    /// win); `--secure`'s TLS and password settings win over both.
    #[arg(long, env = "ZENOH_CONFIG")]
    pub zenoh_config: Option<PathBuf>,
    /// This process's own folder of a secure run (`mag certs --out D` writes `D/learner`,
    /// `D/actor-0`, ...): it joins as a client of the run's router over QUIC, TLS 1.3 (`--connect
    /// quic/HOST:PORT`) with its certificate and password. A folder that holds the authority's
    /// key or another principal's secret is refused.
    #[arg(long, value_name = "DIR")]
    pub secure: Option<PathBuf>,
}

impl NetArgs {
    /// The session settings of a process of role `principal`.
    pub fn transport(&self, principal: Principal) -> anyhow::Result<TransportConfig> {
        let mode = match (self.mode.as_deref(), &self.secure) {
            (None, Some(_)) | (Some("client"), _) => Some(Mode::Client),
            (None, None) => None,
            (Some("peer"), _) => Some(Mode::Peer),
            (Some(other), _) => {
                anyhow::bail!("--mode '{other}': use peer or client (`mag router` runs a router)")
            }
        };
        Ok(TransportConfig {
            mode,
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            multicast_scouting: None,
            config_file: self.zenoh_config.clone(),
            secure: self.secure.as_ref().map(|d| Secure { dir: SecureDir::new(d), principal }),
        })
    }

    pub fn keys(&self) -> anyhow::Result<RunKeys> {
        RunKeys::new(&self.run).map_err(|e| anyhow::anyhow!("--run: {e}"))
    }
}

/// A shutdown signal every task can wait on; set by Ctrl-C or SIGTERM.
pub fn shutdown_signal() -> watch::Receiver<bool> {
    let (tx, rx) = watch::channel(false);
    tokio::spawn(async move {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {}
        }
        let _ = tx.send(true);
    });
    rx
}
