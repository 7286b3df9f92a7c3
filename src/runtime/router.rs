//! `mag router`: a Zenoh router (zenoh's own router mode) for runs across hosts; `zenohd`
//! works as well. Every other process connects to it with `--connect tcp/HOST:PORT`.

use clap::Args;
use mag_protocol::transport::{self, Mode, TransportConfig};

use super::net;

#[derive(Args, Debug)]
pub struct RouterArgs {
    /// Endpoints to listen on (repeatable).
    #[arg(long, default_value = "tcp/0.0.0.0:7447")]
    pub listen: Vec<String>,
    /// Other routers to connect to (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// A Zenoh JSON5 config file applied before the flags above.
    #[arg(long)]
    pub zenoh_config: Option<std::path::PathBuf>,
}

pub async fn run(a: RouterArgs) -> anyhow::Result<()> {
    let cfg = TransportConfig {
        mode: Mode::Router,
        listen: a.listen.clone(),
        connect: a.connect,
        multicast_scouting: false,
        config_file: a.zenoh_config,
    };
    let mut shutdown = net::shutdown_signal();
    let session = transport::open(&cfg).await?;
    tracing::info!("router {} listening on {}", session.zid(), a.listen.join(", "));
    let _ = shutdown.changed().await;
    transport::close(session, transport::CLOSE_TIMEOUT).await?;
    Ok(())
}
