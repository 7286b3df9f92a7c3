//! The Zenoh transport: opening a session from config, typed publishers and subscribers with
//! explicitly bounded queues, queries, liveliness, and a close bounded by a timeout.
//!
//! Data is published with `CongestionControl::Block`: Zenoh's default, Drop, loses messages
//! silently under load. Block can stall a slow link, so applications bound what is in flight
//! themselves (credits, windows). Subscriber queues are FIFOs of a size the caller chooses;
//! when one is full, Zenoh's receive path waits, which is the back-pressure. Zenoh's receive
//! threads are shared by every key, so a key that anyone may flood gets a shedding queue
//! instead ([`Subscriber::declare_shedding`]): what does not fit is dropped and counted, and a
//! flood there cannot hold up a reply that another task waits for.
//!
//! Error policy: every failure is a [`TransportError`] naming the operation and the key; a
//! message that arrives but does not decode is not an error of the transport: it is handed to
//! the receiver as a [`CodecError`] to drop and count.

use std::marker::PhantomData;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

pub use zenoh::Session;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
pub use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;
pub use zenoh::query::Query;
use zenoh::query::Queryable;
use zenoh::sample::{Sample, SampleKind};

use crate::codec::{self, CodecError, Message};
use crate::secure::{Principal, SecureDir, SecureError};

/// How this process joins the Zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Talks to peers directly (and through routers if connected to one).
    Peer,
    /// Talks only through the routers it connects to.
    Client,
    /// Routes for others: `mag router`.
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// Session settings; the defaults keep a process on loopback with no multicast.
///
/// Precedence, highest first: the fields below that are set (`Some`, or a non-empty list), the
/// security settings of `secure` (which nothing overrides), the settings of `config_file`, and
/// last mag's defaults (peer, no multicast scouting, a free port on loopback).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransportConfig {
    /// Default none: the config file's `mode`, else peer.
    pub mode: Option<Mode>,
    /// Endpoints to listen on, such as `tcp/127.0.0.1:7447`. Default none: the config file's
    /// `listen/endpoints`; without a file a peer listens on a free port, on loopback if every
    /// endpoint in `connect` is on loopback (a run on one machine) and on every IPv4 interface
    /// otherwise (why: `default_peer_listen`).
    pub listen: Vec<String>,
    /// Endpoints to connect to. Default none: the config file's `connect/endpoints`.
    pub connect: Vec<String>,
    /// Multicast scouting. Default none: the config file's `scouting/multicast/enabled`, else
    /// off (docker networks do not pass multicast, and explicit endpoints make runs reproducible).
    pub multicast_scouting: Option<bool>,
    /// A Zenoh JSON5 config file (`--zenoh-config`, else the `ZENOH_CONFIG` variable) that
    /// stands wherever the fields above are unset.
    pub config_file: Option<PathBuf>,
    /// A secure run's folder and who this process is in it: TLS with client certificates, a
    /// password, and on the router the access rules (see [`crate::secure`]). Default none: plain
    /// TCP, which `open` warns about when an endpoint leaves this machine.
    pub secure: Option<Secure>,
}

/// The security settings of one process.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Secure {
    pub dir: SecureDir,
    pub principal: Principal,
}

/// Why a transport operation failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("zenoh config: {0}")]
    Config(String),
    #[error(transparent)]
    Secure(#[from] SecureError),
    #[error("--secure: {0}")]
    NotSecure(String),
    #[error("opening the zenoh session: {0}")]
    Open(String),
    #[error("declaring {what} on '{key}': {message}")]
    Declare { what: &'static str, key: String, message: String },
    #[error("sending on '{key}': {message}")]
    Send { key: String, message: String },
    #[error("encoding a message for '{key}': {source}")]
    Encode { key: String, source: CodecError },
    #[error("'{key}' is closed")]
    Closed { key: String },
    #[error("closing the zenoh session did not finish within {0:?}")]
    CloseTimeout(Duration),
    #[error("closing the zenoh session: {0}")]
    Close(String),
}

/// Builds the Zenoh config of a [`TransportConfig`].
pub fn zenoh_config(cfg: &TransportConfig) -> Result<zenoh::Config, TransportError> {
    let err = |e: zenoh::Error| TransportError::Config(e.to_string());
    let mut c = match &cfg.config_file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| TransportError::Config(format!("{}: {e}", path.display())))?,
        None => zenoh::Config::default(),
    };
    let mode = cfg.effective_mode(&c)?;
    if let Some(sec) = &cfg.secure {
        check_secure(cfg, mode, &c, sec)?;
        for (key, value) in sec.dir.settings(sec.principal)? {
            c.insert_json5(key, &value.to_string()).map_err(err)?;
        }
    }
    let json = |v: &[String]| serde_json_list(v);
    c.insert_json5("mode", &format!("\"{}\"", mode.as_str())).map_err(err)?;
    let multicast = match (cfg.multicast_scouting, &cfg.config_file) {
        (Some(on), _) => Some(on),
        (None, Some(_)) => None,
        (None, None) => Some(false),
    };
    if let Some(on) = multicast {
        c.insert_json5("scouting/multicast/enabled", if on { "true" } else { "false" }).map_err(err)?;
    }
    let listen = if cfg.listen.is_empty() && mode == Mode::Peer && cfg.config_file.is_none() {
        vec![default_peer_listen(&cfg.connect).to_owned()]
    } else {
        cfg.listen.clone()
    };
    if !listen.is_empty() {
        c.insert_json5("listen/endpoints", &json(&listen)).map_err(err)?;
    }
    if !cfg.connect.is_empty() {
        c.insert_json5("connect/endpoints", &json(&cfg.connect)).map_err(err)?;
    }
    if mode == Mode::Client && cfg.config_file.is_none() {
        // A client whose router is not up yet keeps trying instead of exiting (compose starts
        // services in any order).
        c.insert_json5("connect/timeout_ms", "-1").map_err(err)?;
    }
    Ok(c)
}

impl TransportConfig {
    /// The mode the session opens in: the field's, else the config file's, else peer.
    fn effective_mode(&self, file: &zenoh::Config) -> Result<Mode, TransportError> {
        if let Some(m) = self.mode {
            return Ok(m);
        }
        let Some(path) = &self.config_file else { return Ok(Mode::Peer) };
        let raw = file.get_json("mode").unwrap_or_default();
        match raw.trim().trim_matches('"') {
            "" | "null" | "peer" => Ok(Mode::Peer),
            "client" => Ok(Mode::Client),
            "router" => Ok(Mode::Router),
            other => Err(TransportError::Config(format!(
                "{}: mode '{other}' is not peer, client or router",
                path.display()
            ))),
        }
    }
}

/// A secure process is the router or one of its clients, and every endpoint is QUIC (TLS 1.3): a peer
/// would link to other peers directly, where the router's access rules do not reach.
fn check_secure(
    cfg: &TransportConfig,
    mode: Mode,
    file: &zenoh::Config,
    sec: &Secure,
) -> Result<(), TransportError> {
    let router = sec.principal == Principal::Router;
    let mode_fits = if router { mode == Mode::Router } else { mode == Mode::Client };
    if !mode_fits {
        let want = if router { "router" } else { "client" };
        return Err(TransportError::NotSecure(format!(
            "the {} runs in {want} mode, not {} (a secure run goes through its router)",
            sec.principal,
            mode.as_str()
        )));
    }
    let prefix = format!("{}/", crate::secure::PROTOCOL);
    let or_file = |flags: &[String], key: &str| {
        if flags.is_empty() && cfg.config_file.is_some() {
            endpoints_in(file, key, mode)
        } else {
            flags.to_vec()
        }
    };
    let listen = or_file(&cfg.listen, "listen/endpoints");
    let connect = or_file(&cfg.connect, "connect/endpoints");
    if let Some(e) = listen.iter().chain(&connect).find(|e| !e.starts_with(&prefix)) {
        return Err(TransportError::NotSecure(format!(
            "endpoint '{e}' is not secure: use {prefix}HOST:PORT"
        )));
    }
    if !router && connect.is_empty() {
        return Err(TransportError::NotSecure(format!(
            "no router to connect to: give --connect {prefix}HOST:PORT"
        )));
    }
    Ok(())
}

/// The endpoints a Zenoh config lists under `key` for `mode` (a list, or a list per mode).
fn endpoints_in(c: &zenoh::Config, key: &str, mode: Mode) -> Vec<String> {
    let Some(v) = c.get_json(key).ok().and_then(|j| serde_json::from_str::<serde_json::Value>(&j).ok())
    else {
        return Vec::new();
    };
    let list = match &v {
        serde_json::Value::Object(per_mode) => per_mode.get(mode.as_str()).cloned().unwrap_or_default(),
        _ => v,
    };
    let strings = list.as_array().map(|a| a.iter().filter_map(|e| e.as_str().map(str::to_owned)).collect());
    strings.unwrap_or_default()
}

/// Whether a plain (not `--secure`) session has an endpoint off this machine: what it sends can
/// be read, and its keys written, by anyone who reaches it.
pub fn plain_off_machine(cfg: &TransportConfig) -> Option<&str> {
    if cfg.secure.is_some() {
        return None;
    }
    cfg.listen.iter().chain(&cfg.connect).find(|e| !is_loopback_endpoint(e)).map(String::as_str)
}

/// Where a peer listens when told nothing. Peers learn each other's listening addresses by
/// gossip and then link directly; a peer on another host that learns only a loopback address
/// cannot, and the router (zenoh 1.10, `peer_to_peer` routing) then does not relay between the
/// two either: across network namespaces, actors connected this way waited for a policy forever.
/// So a peer that connects to anything off this machine listens on every IPv4 interface.
fn default_peer_listen(connect: &[String]) -> &'static str {
    if connect.iter().all(|e| is_loopback_endpoint(e)) { "tcp/127.0.0.1:0" } else { "tcp/0.0.0.0:0" }
}

/// Whether a Zenoh endpoint (`proto/host:port`, optionally followed by `?metadata` or
/// `#config`) names this machine's loopback; a name other than `localhost` counts as remote.
fn is_loopback_endpoint(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
    let address = address.split(['?', '#']).next().unwrap_or(address);
    let host = address.rsplit_once(':').map_or(address, |(h, _)| h);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host.eq_ignore_ascii_case("localhost")
        || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

fn serde_json_list(v: &[String]) -> String {
    let quoted: Vec<String> =
        v.iter().map(|s| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))).collect();
    format!("[{}]", quoted.join(","))
}

/// Opens a session.
pub async fn open(cfg: &TransportConfig) -> Result<Session, TransportError> {
    if let Some(e) = plain_off_machine(cfg) {
        tracing::warn!(
            "endpoint {e} leaves this machine in plain text: anyone who reaches it can read the run and \
             put on its keys (stop it, send policies); see `mag certs` and --secure"
        );
    }
    zenoh::open(zenoh_config(cfg)?).await.map_err(|e| TransportError::Open(e.to_string()))
}

/// How long a session close may take before a process gives up on it.
pub const CLOSE_TIMEOUT: Duration = Duration::from_secs(3);

/// Closes a session, giving up after `timeout` (Zenoh's close can hang).
pub async fn close(session: Session, timeout: Duration) -> Result<(), TransportError> {
    match tokio::time::timeout(timeout, session.close()).await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(TransportError::Close(e.to_string())),
        Err(_) => Err(TransportError::CloseTimeout(timeout)),
    }
}

/// Closes the session of a process that is done, within [`CLOSE_TIMEOUT`]. Every service sends
/// its last messages and lets them leave before it gets here, so a close that fails or hangs
/// loses nothing: it is a warning, not the process's failure. Zenoh's close hangs on a link that
/// is reconnecting or lossy (eclipse-zenoh/zenoh#2012, #2675), as an actor's was that still
/// dialled a peer it could not reach after a partition.
pub async fn leave(session: Session, who: &str) {
    if let Err(e) = close(session, CLOSE_TIMEOUT).await {
        tracing::warn!("{who}: {e}; leaving without it");
    }
}

async fn declare_publisher(
    session: &Session,
    key: &str,
    congestion: CongestionControl,
) -> Result<zenoh::pubsub::Publisher<'static>, TransportError> {
    session.declare_publisher(key.to_owned()).congestion_control(congestion).await.map_err(|e| {
        TransportError::Declare { what: "publisher", key: key.to_owned(), message: e.to_string() }
    })
}

async fn declare_fifo_subscriber(
    session: &Session,
    key: &str,
    capacity: usize,
) -> Result<zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>, TransportError> {
    session.declare_subscriber(key.to_owned()).with(FifoChannel::new(capacity.max(1))).await.map_err(|e| {
        TransportError::Declare { what: "subscriber", key: key.to_owned(), message: e.to_string() }
    })
}

/// Publishes messages of one type on one key, with Block congestion control.
pub struct Publisher<M> {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
    _message: PhantomData<fn(&M)>,
}

impl<M: Message> Publisher<M> {
    pub async fn declare(session: &Session, key: String) -> Result<Self, TransportError> {
        let inner = declare_publisher(session, &key, CongestionControl::Block).await?;
        Ok(Self { inner, key, _message: PhantomData })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    /// Encodes and sends; returns the number of bytes sent.
    pub async fn put(&self, msg: &M) -> Result<usize, TransportError> {
        let bytes =
            codec::encode(msg).map_err(|source| TransportError::Encode { key: self.key.clone(), source })?;
        self.put_bytes(bytes).await
    }

    /// Waits until a subscriber matches this publisher's key (zenoh's matching status), or
    /// `timeout` passes; true when one does. Discovery is asynchronous: a put before any
    /// subscriber is known reaches nobody.
    pub async fn wait_for_subscribers(&self, timeout: Duration) -> Result<bool, TransportError> {
        wait_for_subscribers(&self.inner, &self.key, timeout).await
    }

    /// Sends already-encoded bytes (or anything else: tests use it to send garbage).
    pub async fn put_bytes(&self, bytes: Vec<u8>) -> Result<usize, TransportError> {
        let n = bytes.len();
        self.inner
            .put(bytes)
            .await
            .map_err(|e| TransportError::Send { key: self.key.clone(), message: e.to_string() })?;
        Ok(n)
    }
}

/// Waits until a subscriber matches `publisher`'s key, or `timeout` passes; true when one does.
async fn wait_for_subscribers(
    publisher: &zenoh::pubsub::Publisher<'static>,
    key: &str,
    timeout: Duration,
) -> Result<bool, TransportError> {
    wait_matching(timeout, || async {
        publisher
            .matching_status()
            .await
            .map(|m| m.matching())
            .map_err(|e| TransportError::Send { key: key.to_owned(), message: e.to_string() })
    })
    .await
}

/// Polls `matching` every 10 ms until it is true or `timeout` has passed.
async fn wait_matching<F, Fut>(timeout: Duration, matching: F) -> Result<bool, TransportError>
where
    F: Fn() -> Fut,
    Fut: std::future::Future<Output = Result<bool, TransportError>>,
{
    let start = std::time::Instant::now();
    loop {
        if matching().await? {
            return Ok(true);
        }
        if start.elapsed() >= timeout {
            return Ok(false);
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Waits until a queryable on `key` is known to `session` (zenoh's matching status of a
/// querier), or `timeout` passes; true when one is.
pub async fn wait_for_queryable(
    session: &Session,
    key: &str,
    timeout: Duration,
) -> Result<bool, TransportError> {
    let declare = |e: zenoh::Error| TransportError::Declare {
        what: "querier",
        key: key.to_owned(),
        message: e.to_string(),
    };
    let querier = session.declare_querier(key.to_owned()).await.map_err(declare)?;
    wait_matching(timeout, || async {
        querier
            .matching_status()
            .await
            .map(|m| m.matching())
            .map_err(|e| TransportError::Send { key: key.to_owned(), message: e.to_string() })
    })
    .await
}

/// Publishes JSON documents (metrics) without the envelope, so that any Zenoh client in any
/// language can read them. Drop congestion control: a metrics sample that cannot be sent now
/// is superseded by the next one and must never stall the process.
pub struct JsonPublisher {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
}

impl JsonPublisher {
    pub async fn declare(session: &Session, key: String) -> Result<Self, TransportError> {
        let inner = declare_publisher(session, &key, CongestionControl::Drop).await?;
        Ok(Self { inner, key })
    }

    pub async fn put<T: serde::Serialize>(&self, value: &T) -> Result<(), TransportError> {
        let bytes = serde_json::to_vec(value)
            .map_err(|e| TransportError::Send { key: self.key.clone(), message: e.to_string() })?;
        self.inner
            .put(bytes)
            .await
            .map_err(|e| TransportError::Send { key: self.key.clone(), message: e.to_string() })
    }
}

/// Receives JSON documents from a key expression through a FIFO of fixed capacity.
pub struct JsonSubscriber {
    inner: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    key: String,
}

impl JsonSubscriber {
    pub async fn declare(session: &Session, key: String, capacity: usize) -> Result<Self, TransportError> {
        let inner = declare_fifo_subscriber(session, &key, capacity).await?;
        Ok(Self { inner, key })
    }

    /// The next document and its key; a document that is not JSON is an `Err` with the reason.
    pub async fn recv(&self) -> Result<(String, Result<serde_json::Value, String>), TransportError> {
        let sample =
            self.inner.recv_async().await.map_err(|_| TransportError::Closed { key: self.key.clone() })?;
        let value = serde_json::from_slice(&sample.payload().to_bytes()).map_err(|e| e.to_string());
        Ok((sample.key_expr().as_str().to_owned(), value))
    }
}

/// Publishes raw bytes for clients that do not speak mag's codec (vehicles, see
/// [`crate::vehicle`]): Drop congestion control and express delivery, as a control loop
/// wants, since a command that cannot go out now is superseded by the next one.
pub struct BytesPublisher {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
}

impl BytesPublisher {
    pub async fn declare(session: &Session, key: String) -> Result<Self, TransportError> {
        let inner = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .await
            .map_err(|e| TransportError::Declare {
                what: "publisher",
                key: key.clone(),
                message: e.to_string(),
            })?;
        Ok(Self { inner, key })
    }

    pub async fn put(&self, bytes: Vec<u8>) -> Result<(), TransportError> {
        self.inner
            .put(bytes)
            .await
            .map_err(|e| TransportError::Send { key: self.key.clone(), message: e.to_string() })
    }

    /// As [`Publisher::wait_for_subscribers`].
    pub async fn wait_for_subscribers(&self, timeout: Duration) -> Result<bool, TransportError> {
        wait_for_subscribers(&self.inner, &self.key, timeout).await
    }
}

/// Receives raw bytes and their keys from a key expression through a FIFO of fixed capacity;
/// a payload longer than `limit` bytes is cut to `limit + 1` (it is refused by size anyway).
pub struct BytesSubscriber {
    inner: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    key: String,
    limit: usize,
}

impl BytesSubscriber {
    pub async fn declare(
        session: &Session,
        key: String,
        capacity: usize,
        limit: usize,
    ) -> Result<Self, TransportError> {
        let inner = declare_fifo_subscriber(session, &key, capacity).await?;
        Ok(Self { inner, key, limit })
    }

    pub async fn recv(&self) -> Result<(String, Vec<u8>), TransportError> {
        let sample =
            self.inner.recv_async().await.map_err(|_| TransportError::Closed { key: self.key.clone() })?;
        let payload = sample.payload();
        let bytes: Vec<u8> = if payload.len() > self.limit {
            payload.to_bytes()[..self.limit + 1].to_vec()
        } else {
            payload.to_bytes().into_owned()
        };
        Ok((sample.key_expr().as_str().to_owned(), bytes))
    }
}

/// A message as received: where it came from and whether it decoded.
#[derive(Debug)]
pub struct Received<M> {
    pub key: String,
    pub bytes: usize,
    pub message: Result<M, CodecError>,
}

/// Where a subscriber's samples wait.
enum Queue {
    /// Zenoh's FIFO: when it is full, Zenoh's receive path waits.
    Wait(zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>),
    /// A queue that drops what does not fit, counting it in `shed`.
    Shed {
        _subscriber: zenoh::pubsub::Subscriber<()>,
        samples: tokio::sync::Mutex<tokio::sync::mpsc::Receiver<Sample>>,
        shed: Arc<AtomicU64>,
    },
}

/// Receives messages of one type from a key expression through a queue of fixed capacity.
pub struct Subscriber<M> {
    queue: Queue,
    key: String,
    limit: usize,
    _message: PhantomData<fn() -> M>,
}

impl<M: Message> Subscriber<M> {
    /// `capacity` messages wait at most (Zenoh waits while they do); `limit` bounds one
    /// message's body (bytes).
    pub async fn declare(
        session: &Session,
        key: String,
        capacity: usize,
        limit: usize,
    ) -> Result<Self, TransportError> {
        let queue = Queue::Wait(declare_fifo_subscriber(session, &key, capacity).await?);
        Ok(Self { queue, key, limit, _message: PhantomData })
    }

    /// As [`Subscriber::declare`], but a message that arrives while `capacity` wait is dropped
    /// and counted ([`Subscriber::shed`]) rather than waited for: for keys any member may put
    /// on, whose sender a full queue must not let hold up Zenoh's receive threads.
    pub async fn declare_shedding(
        session: &Session,
        key: String,
        capacity: usize,
        limit: usize,
    ) -> Result<Self, TransportError> {
        let (tx, rx) = tokio::sync::mpsc::channel(capacity.max(1));
        let shed = Arc::new(AtomicU64::new(0));
        let counter = shed.clone();
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                if tx.try_send(sample).is_err() {
                    counter.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(|e| TransportError::Declare {
                what: "subscriber",
                key: key.clone(),
                message: e.to_string(),
            })?;
        let queue = Queue::Shed { _subscriber: subscriber, samples: tokio::sync::Mutex::new(rx), shed };
        Ok(Self { queue, key, limit, _message: PhantomData })
    }

    /// Messages dropped because the queue was full (always 0 for [`Subscriber::declare`]).
    pub fn shed(&self) -> u64 {
        match &self.queue {
            Queue::Wait(_) => 0,
            Queue::Shed { shed, .. } => shed.load(Ordering::Relaxed),
        }
    }

    /// The next message; an error only when the subscription is closed.
    pub async fn recv(&self) -> Result<Received<M>, TransportError> {
        let closed = || TransportError::Closed { key: self.key.clone() };
        let sample = match &self.queue {
            Queue::Wait(s) => s.recv_async().await.map_err(|_| closed())?,
            Queue::Shed { samples, .. } => samples.lock().await.recv().await.ok_or_else(closed)?,
        };
        Ok(self.decode(&sample))
    }

    /// A message that is already waiting, if any.
    pub fn try_recv(&self) -> Option<Received<M>> {
        let sample = match &self.queue {
            Queue::Wait(s) => s.try_recv().ok().flatten(),
            Queue::Shed { samples, .. } => samples.try_lock().ok()?.try_recv().ok(),
        };
        sample.map(|sample| self.decode(&sample))
    }

    fn decode(&self, sample: &Sample) -> Received<M> {
        let bytes = sample.payload().to_bytes();
        Received {
            key: sample.key_expr().as_str().to_owned(),
            bytes: bytes.len(),
            message: codec::decode_with_limit(&bytes, self.limit),
        }
    }
}

/// Answers queries on a key, one at a time, from a FIFO of fixed capacity.
pub struct Server {
    inner: Queryable<FifoChannelHandler<Query>>,
    key: String,
}

impl Server {
    pub async fn declare(session: &Session, key: String, capacity: usize) -> Result<Self, TransportError> {
        let inner =
            session.declare_queryable(key.clone()).with(FifoChannel::new(capacity.max(1))).await.map_err(
                |e| TransportError::Declare { what: "queryable", key: key.clone(), message: e.to_string() },
            )?;
        Ok(Self { inner, key })
    }

    /// The next query.
    pub async fn next(&self) -> Result<Query, TransportError> {
        self.inner.recv_async().await.map_err(|_| TransportError::Closed { key: self.key.clone() })
    }
}

/// A query's payload decoded as `M` (no payload is a truncation).
pub fn query_payload<M: Message>(query: &Query, limit: usize) -> Result<M, CodecError> {
    match query.payload() {
        Some(p) => codec::decode_with_limit(&p.to_bytes(), limit),
        None => Err(CodecError::Truncated { needed: codec::HEADER_LEN, found: 0 }),
    }
}

/// Replies to a query with a message; the query completes when it is dropped.
pub async fn reply<M: Message>(query: Query, msg: &M) -> Result<(), TransportError> {
    let key = query.key_expr().as_str().to_owned();
    let bytes = codec::encode(msg).map_err(|source| TransportError::Encode { key: key.clone(), source })?;
    query.reply(key.clone(), bytes).await.map_err(|e| TransportError::Send { key, message: e.to_string() })
}

/// Sends a query on `key` with an optional message as payload; its replies arrive on the
/// returned channel until `timeout`.
async fn send_query<Q: Message>(
    session: &Session,
    key: &str,
    payload: Option<&Q>,
    timeout: Duration,
    consolidation: zenoh::query::ConsolidationMode,
) -> Result<FifoChannelHandler<zenoh::query::Reply>, TransportError> {
    let mut get = session.get(key).timeout(timeout).consolidation(consolidation);
    if let Some(msg) = payload {
        let bytes =
            codec::encode(msg).map_err(|source| TransportError::Encode { key: key.to_owned(), source })?;
        get = get.payload(bytes);
    }
    get.await.map_err(|e| TransportError::Send { key: key.to_owned(), message: e.to_string() })
}

/// Sends a query (with an optional message as payload) and returns the first reply that
/// decodes as `R`, or `None` when none came within `timeout`.
pub async fn query<Q: Message, R: Message>(
    session: &Session,
    key: &str,
    payload: Option<&Q>,
    timeout: Duration,
    limit: usize,
) -> Result<Option<Result<R, CodecError>>, TransportError> {
    let replies = send_query(session, key, payload, timeout, zenoh::query::ConsolidationMode::Auto).await?;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            return Ok(Some(codec::decode_with_limit(&sample.payload().to_bytes(), limit)));
        }
    }
    Ok(None)
}

/// What [`query_fitting`] got: the first reply that fitted, and why each other one did not.
#[derive(Debug)]
pub struct Fitting<R> {
    pub reply: Option<R>,
    pub refused: Vec<String>,
}

/// Sends a query and returns the first reply that decodes as `R` and that `fits` accepts,
/// waiting for the others within `timeout`; every reply is kept apart (no consolidation), so
/// that a bad answer from anyone cannot hide a good one.
pub async fn query_fitting<Q: Message, R: Message>(
    session: &Session,
    key: &str,
    payload: Option<&Q>,
    timeout: Duration,
    limit: usize,
    mut fits: impl FnMut(&R) -> Result<(), String>,
) -> Result<Fitting<R>, TransportError> {
    let replies = send_query(session, key, payload, timeout, zenoh::query::ConsolidationMode::None).await?;
    let mut refused = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        match codec::decode_with_limit::<R>(&sample.payload().to_bytes(), limit) {
            Ok(r) => match fits(&r) {
                Ok(()) => return Ok(Fitting { reply: Some(r), refused }),
                Err(why) => refused.push(why),
            },
            Err(e) => refused.push(format!("undecodable: {e}")),
        }
    }
    Ok(Fitting { reply: None, refused })
}

/// Declares this process's liveliness token; dropping it (or the process dying) removes it.
pub async fn declare_token(session: &Session, key: String) -> Result<LivelinessToken, TransportError> {
    session.liveliness().declare_token(key.clone()).await.map_err(|e| TransportError::Declare {
        what: "liveliness token",
        key,
        message: e.to_string(),
    })
}

/// How long a process told to stop waits for the learner to leave before it leaves anyway: the
/// learner drains for up to its lease (10 s by default), then writes its final checkpoint.
pub const LEAVE_AFTER_LEARNER: Duration = Duration::from_secs(30);

/// Waits until no liveliness token matches `key`, asking again every 200 ms, for at most
/// `limit`; returns whether none is left. A query that fails or gets no answer counts as none:
/// a network that cannot be reached has nobody left to wait for.
pub async fn until_gone(session: &Session, key: &str, limit: Duration) -> bool {
    let started = std::time::Instant::now();
    loop {
        let present = match session.liveliness().get(key).timeout(Duration::from_secs(1)).await {
            Ok(replies) => {
                let mut any = false;
                while let Ok(reply) = replies.recv_async().await {
                    any |= reply.result().is_ok();
                }
                any
            }
            Err(_) => false,
        };
        if !present {
            return true;
        }
        if started.elapsed() >= limit {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// A member joined or left.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MemberEvent {
    pub key: String,
    pub joined: bool,
}

/// Watches liveliness tokens under a key expression, including those already present.
pub struct Members {
    inner: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    key: String,
}

impl Members {
    pub async fn watch(session: &Session, key: String, capacity: usize) -> Result<Self, TransportError> {
        let inner = session
            .liveliness()
            .declare_subscriber(key.clone())
            .history(true)
            .with(FifoChannel::new(capacity.max(1)))
            .await
            .map_err(|e| TransportError::Declare {
                what: "liveliness subscriber",
                key: key.clone(),
                message: e.to_string(),
            })?;
        Ok(Self { inner, key })
    }

    pub async fn next(&self) -> Result<MemberEvent, TransportError> {
        let s =
            self.inner.recv_async().await.map_err(|_| TransportError::Closed { key: self.key.clone() })?;
        Ok(MemberEvent { key: s.key_expr().as_str().to_owned(), joined: s.kind() == SampleKind::Put })
    }
}
