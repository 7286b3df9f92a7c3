//! `mag router`: a Zenoh router (zenoh's own router mode) for runs across hosts; `zenohd`
//! works as well. Every other process connects to it with `--connect tcp/HOST:PORT`, or in a
//! secure run (`--secure DIR`) `--connect quic/HOST:PORT`.

use clap::Args;
use mag_protocol::secure::{Principal, SecureDir};
use mag_protocol::transport::{self, Mode, Secure, TransportConfig};

use super::net;

#[derive(Args, Debug)]
pub struct RouterArgs {
    /// Endpoints to listen on (repeatable). Default: the Zenoh config file's, else
    /// `tcp/0.0.0.0:7447`, with `--secure` `quic/0.0.0.0:7447`.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Other routers to connect to (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// A Zenoh JSON5 config file (or the `ZENOH_CONFIG` variable); its settings stand where
    /// no flag above is given.
    #[arg(long, env = "ZENOH_CONFIG")]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// The router's own folder of a secure run (`mag certs --out D` writes `D/router`): QUIC (TLS
    /// 1.3) only, client certificates of the run's authority and passwords required, and the
    /// access rules of every principal its dictionary names enforced here.
    #[arg(long, value_name = "DIR")]
    pub secure: Option<std::path::PathBuf>,
}

pub async fn run(a: RouterArgs) -> anyhow::Result<()> {
    let listen = if !a.listen.is_empty() || a.zenoh_config.is_some() {
        a.listen.clone()
    } else if a.secure.is_some() {
        vec!["quic/0.0.0.0:7447".to_owned()]
    } else {
        vec!["tcp/0.0.0.0:7447".to_owned()]
    };
    let cfg = TransportConfig {
        mode: Some(Mode::Router),
        listen: listen.clone(),
        connect: a.connect,
        multicast_scouting: None,
        config_file: a.zenoh_config,
        secure: a.secure.map(|d| Secure { dir: SecureDir::new(d), principal: Principal::Router }),
    };
    let mut shutdown = net::shutdown_signal();
    let session = transport::open(&cfg).await?;
    tracing::info!(
        "router {} listening on {}{}",
        session.zid(),
        if listen.is_empty() { "the config file's endpoints".to_owned() } else { listen.join(", ") },
        if cfg.secure.is_some() { " (secure: QUIC/TLS 1.3, client certificates, access rules)" } else { "" }
    );
    let _ = shutdown.changed().await;
    transport::leave(session, "router").await;
    Ok(())
}
