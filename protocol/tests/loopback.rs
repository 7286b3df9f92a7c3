//! Two Zenoh sessions on loopback: publish and subscribe, query the latest policy, and watch a
//! liveliness token appear and disappear.

use std::time::Duration;

use mag_protocol::codec::{CodecError, DEFAULT_LIMIT};
use mag_protocol::floats::Floats;
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{PolicyUpdate, TrajectoryChunk};
use mag_protocol::snapshot::{Activation, Head, PolicySnapshot};
use mag_protocol::transport::{self, Members, Publisher, Server, Subscriber, TransportConfig};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn chunk(seq: u64) -> TrajectoryChunk {
    TrajectoryChunk {
        run: "loop".into(),
        actor: 1,
        incarnation: 42,
        env: 0,
        seq,
        first_step: 0,
        first_episode: 0,
        policy_version: 3,
        obs_dim: 2,
        act_dim: 1,
        obs: Floats(vec![seq as f32; 4]),
        actions: Floats(vec![0.5; 2]),
        log_probs: Floats(vec![-1.0; 2]),
        rewards: Floats(vec![-0.001; 2]),
        flags: vec![0, 0],
        final_obs: Floats(vec![]),
        next_obs: Floats(vec![0.0; 2]),
        memory: Floats::default(),
    }
}

fn snapshot() -> PolicySnapshot {
    let mut s = PolicySnapshot {
        version: 7,
        obs_dim: 2,
        act_dim: 1,
        hidden: vec![3],
        activation: Activation::Tanh,
        memory: None,
        head: Head::Gaussian,
        obs_mean: Floats(vec![0.0; 2]),
        obs_std: Floats(vec![1.0; 2]),
        obs_clip: 5.0,
        weights: Floats(vec![]),
        log_std: Floats(vec![0.0]),
    };
    s.weights = Floats(vec![0.1; s.parameter_count()]);
    s
}

async fn eventually<T>(what: &str, f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(10), f)
        .await
        .unwrap_or_else(|_| panic!("timed out waiting for {what}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_sessions_exchange_chunks_policies_and_liveliness() {
    let port = free_port();
    let a = transport::open(&TransportConfig {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..Default::default()
    })
    .await
    .unwrap();
    let b = transport::open(&TransportConfig {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        ..Default::default()
    })
    .await
    .unwrap();
    let keys = RunKeys::new("loop").unwrap();

    // Publish and subscribe, in order, none lost; garbage arrives as a decode error.
    let sub: Subscriber<TrajectoryChunk> =
        Subscriber::declare(&b, keys.trajectories(), 64, DEFAULT_LIMIT).await.unwrap();
    let publ: Publisher<TrajectoryChunk> = Publisher::declare(&a, keys.trajectory(1)).await.unwrap();
    assert!(
        publ.wait_for_subscribers(Duration::from_secs(10)).await.unwrap(),
        "the subscriber is never seen"
    );
    for seq in 0..20 {
        publ.put(&chunk(seq)).await.unwrap();
    }
    publ.put_bytes(b"not a message".to_vec()).await.unwrap();
    for seq in 0..20 {
        let got = eventually("a chunk", sub.recv()).await.unwrap();
        assert_eq!(got.key, "mag/loop/traj/1");
        assert_eq!(got.message.unwrap(), chunk(seq));
    }
    let garbage = eventually("the garbage", sub.recv()).await.unwrap();
    assert_eq!(garbage.message.unwrap_err(), CodecError::BadMagic);

    // Query the latest policy from a queryable on the other session.
    let server = Server::declare(&a, keys.policy_latest(), 8).await.unwrap();
    let serving = tokio::spawn(async move {
        let q = server.next().await.unwrap();
        transport::reply(q, &PolicyUpdate { run: "loop".into(), snapshot: snapshot() }).await.unwrap();
    });
    let seen =
        transport::wait_for_queryable(&b, &keys.policy_latest(), Duration::from_secs(10)).await.unwrap();
    assert!(seen, "the queryable is never seen");
    let got = transport::query::<PolicyUpdate, PolicyUpdate>(
        &b,
        &keys.policy_latest(),
        None,
        Duration::from_secs(5),
        DEFAULT_LIMIT,
    )
    .await
    .unwrap()
    .expect("a reply")
    .unwrap();
    assert_eq!(got.snapshot, snapshot());
    serving.await.unwrap();

    // A liveliness token appears and disappears.
    let members = Members::watch(&b, keys.members(), 16).await.unwrap();
    let token = transport::declare_token(&a, keys.member(Role::Learner, 0, 99)).await.unwrap();
    let joined = eventually("the join", members.next()).await.unwrap();
    assert!(joined.joined);
    assert_eq!(keys.parse_member(&joined.key), Some((Role::Learner, 0, 99)));
    drop(token);
    let left = eventually("the leave", members.next()).await.unwrap();
    assert!(!left.joined && left.key == joined.key);

    transport::close(a, Duration::from_secs(5)).await.unwrap();
    transport::close(b, Duration::from_secs(5)).await.unwrap();
}

#[test]
fn transport_configs_become_zenoh_configs_and_bad_files_are_named() {
    let c = TransportConfig { connect: vec!["tcp/127.0.0.1:7447".into()], ..Default::default() };
    transport::zenoh_config(&c).unwrap();
    let err = transport::zenoh_config(&TransportConfig {
        config_file: Some("/nonexistent/z.json5".into()),
        ..Default::default()
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("/nonexistent/z.json5"), "{err}");
    let bad = TransportConfig { connect: vec!["nonsense".into()], ..Default::default() };
    assert!(transport::zenoh_config(&bad).is_err());
}

#[test]
fn a_peer_that_connects_off_this_machine_listens_where_other_hosts_can_reach_it() {
    let listen = |connect: &[&str]| {
        let c = TransportConfig {
            connect: connect.iter().map(|e| e.to_string()).collect(),
            ..Default::default()
        };
        transport::zenoh_config(&c).unwrap().get_json("listen/endpoints").unwrap()
    };
    for local in [&[][..], &["tcp/127.0.0.1:7447"], &["tcp/localhost:7447", "tcp/[::1]:7447#iface=lo"]] {
        assert!(listen(local).contains("tcp/127.0.0.1:0"), "{local:?}: {}", listen(local));
    }
    for remote in
        [&["tcp/10.0.0.1:7447"][..], &["tcp/127.0.0.1:7447", "tcp/router:7447"], &["tls/[fd00::1]:7447"]]
    {
        assert!(listen(remote).contains("tcp/0.0.0.0:0"), "{remote:?}: {}", listen(remote));
    }
    let explicit = TransportConfig {
        connect: vec!["tcp/10.0.0.1:7447".into()],
        listen: vec!["tcp/10.0.0.2:7000".into()],
        ..Default::default()
    };
    let got = transport::zenoh_config(&explicit).unwrap().get_json("listen/endpoints").unwrap();
    assert!(got.contains("tcp/10.0.0.2:7000") && !got.contains("0.0.0.0"), "{got}");
}

#[test]
fn a_secure_process_must_be_a_quic_client_of_its_router_and_a_plain_one_off_this_machine_is_named() {
    use mag_protocol::secure::{Principal, SecureDir};
    use mag_protocol::transport::{Mode, Secure};

    let dir = std::env::temp_dir().join(format!("mag-secure-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["ca.pem", "actor.pem", "actor.key"] {
        std::fs::write(dir.join(f), "not read until a link opens").unwrap();
    }
    std::fs::write(dir.join("actor.password"), "p4ss\n").unwrap();
    let secure = Some(Secure { dir: SecureDir::new(&dir), principal: Principal::Actor });
    let actor = |mode, connect: &str| TransportConfig {
        mode: Some(mode),
        connect: vec![connect.into()],
        secure: secure.clone(),
        ..Default::default()
    };
    let c = transport::zenoh_config(&actor(Mode::Client, "quic/10.0.0.1:7447")).unwrap();
    assert_eq!(c.get_json("transport/link/protocols").unwrap(), r#"["quic"]"#);
    assert!(c.get_json("transport/auth/usrpwd/user").unwrap().contains("actor"));
    let err = |cfg: TransportConfig| transport::zenoh_config(&cfg).unwrap_err().to_string();
    assert!(err(actor(Mode::Peer, "quic/10.0.0.1:7447")).contains("client mode, not peer"));
    assert!(err(actor(Mode::Client, "tcp/10.0.0.1:7447")).contains("'tcp/10.0.0.1:7447' is not secure"));
    let mut alone = actor(Mode::Client, "quic/10.0.0.1:7447");
    alone.connect.clear();
    assert!(err(alone).contains("no router to connect to"));
    let router = TransportConfig {
        mode: Some(Mode::Router),
        listen: vec!["quic/0.0.0.0:7447".into()],
        secure: secure.clone().map(|s| Secure { principal: Principal::Router, ..s }),
        ..Default::default()
    };
    assert!(err(router.clone()).contains("router.pem is missing"));
    assert!(err(TransportConfig { mode: Some(Mode::Peer), ..router }).contains("router mode, not peer"));
    let _ = std::fs::remove_dir_all(&dir);

    let plain = |e: &str| TransportConfig { connect: vec![e.into()], ..Default::default() };
    assert_eq!(transport::plain_off_machine(&plain("tcp/127.0.0.1:7447")), None);
    assert_eq!(transport::plain_off_machine(&plain("tcp/10.0.0.1:7447")), Some("tcp/10.0.0.1:7447"));
    assert_eq!(transport::plain_off_machine(&actor(Mode::Client, "quic/10.0.0.1:7447")), None);
}

#[test]
fn a_zenoh_config_files_settings_stand_unless_a_field_says_otherwise() {
    use mag_protocol::transport::Mode;
    let dir = std::env::temp_dir().join(format!("mag-zenoh-file-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("client.json5");
    std::fs::write(
        &file,
        r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7999"] }, scouting: { multicast: { enabled: true } } }"#,
    )
    .unwrap();
    let from = |c: TransportConfig, key: &str| transport::zenoh_config(&c).unwrap().get_json(key).unwrap();
    let only_file = TransportConfig { config_file: Some(file.clone()), ..Default::default() };
    assert_eq!(from(only_file.clone(), "mode"), r#""client""#);
    assert_eq!(from(only_file.clone(), "scouting/multicast/enabled"), "true");
    assert!(from(only_file.clone(), "connect/endpoints").contains("tcp/127.0.0.1:7999"));
    let flags = TransportConfig {
        mode: Some(Mode::Peer),
        multicast_scouting: Some(false),
        connect: vec!["tcp/127.0.0.1:7000".into()],
        ..only_file
    };
    assert_eq!(from(flags.clone(), "mode"), r#""peer""#);
    assert_eq!(from(flags.clone(), "scouting/multicast/enabled"), "false");
    let connect = from(flags, "connect/endpoints");
    assert!(connect.contains("7000") && !connect.contains("7999"), "{connect}");
    let no_file = TransportConfig::default();
    assert_eq!(from(no_file.clone(), "mode"), r#""peer""#);
    assert_eq!(from(no_file, "scouting/multicast/enabled"), "false");
    std::fs::write(&file, r#"{ mode: "sideways" }"#).unwrap();
    let bad = TransportConfig { config_file: Some(file.clone()), ..Default::default() };
    let err = transport::zenoh_config(&bad).unwrap_err().to_string();
    assert!(err.contains("client.json5"), "{err}");
}

/// What the router sees of a session opened from a file: a client is no peer of it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_config_file_with_mode_client_yields_a_client_session() {
    use mag_protocol::transport::Mode;
    let port = free_port();
    let router = transport::open(&TransportConfig {
        mode: Some(Mode::Router),
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..Default::default()
    })
    .await
    .unwrap();
    let dir = std::env::temp_dir().join(format!("mag-zenoh-mode-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let keys = RunKeys::new("modes").unwrap();
    let sub: Subscriber<TrajectoryChunk> =
        Subscriber::declare(&router, keys.trajectories(), 64, DEFAULT_LIMIT).await.unwrap();
    for (mode, is_peer) in [("client", false), ("peer", true)] {
        let file = dir.join(format!("{mode}.json5"));
        let text = format!(r#"{{ mode: "{mode}", connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }} }}"#);
        std::fs::write(&file, text).unwrap();
        let s = transport::open(&TransportConfig { config_file: Some(file), ..Default::default() })
            .await
            .unwrap();
        let publ: Publisher<TrajectoryChunk> = Publisher::declare(&s, keys.trajectory(1)).await.unwrap();
        assert!(publ.wait_for_subscribers(Duration::from_secs(10)).await.unwrap(), "{mode}: not connected");
        publ.put(&chunk(1)).await.unwrap();
        eventually("the chunk", sub.recv()).await.unwrap().message.unwrap();
        let zid = s.info().zid().await;
        let peers: Vec<_> = router.info().peers_zid().await.collect();
        assert_eq!(peers.contains(&zid), is_peer, "{mode}: the router's peers are {peers:?}");
        drop(publ);
        transport::close(s, Duration::from_secs(5)).await.unwrap();
    }
    transport::close(router, Duration::from_secs(5)).await.unwrap();
}

#[test]
fn a_secure_process_refuses_plain_endpoints_from_its_zenoh_config_file() {
    use mag_protocol::secure::{Principal, SecureDir};
    use mag_protocol::transport::{Mode, Secure};
    let dir = std::env::temp_dir().join(format!("mag-secure-file-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["ca.pem", "actor.pem", "actor.key"] {
        std::fs::write(dir.join(f), "not read until a link opens").unwrap();
    }
    std::fs::write(dir.join("actor.password"), "p4ss\n").unwrap();
    let file = dir.join("z.json5");
    let secure = Some(Secure { dir: SecureDir::new(&dir), principal: Principal::Actor });
    let with = |connect: &str| {
        std::fs::write(&file, format!(r#"{{ connect: {{ endpoints: ["{connect}"] }} }}"#)).unwrap();
        let c = TransportConfig {
            mode: Some(Mode::Client),
            config_file: Some(file.clone()),
            secure: secure.clone(),
            ..Default::default()
        };
        transport::zenoh_config(&c).map(|_| ()).map_err(|e| e.to_string())
    };
    assert!(with("tcp/10.0.0.1:7447").unwrap_err().contains("'tcp/10.0.0.1:7447' is not secure"));
    with("quic/10.0.0.1:7447").unwrap();
}
