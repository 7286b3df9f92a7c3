//! The actor service against a stand-in learner on loopback Zenoh: what an actor does with what
//! only a learner can tell it.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use mag_actor::service::{self, ActorError, ActorReport, ActorSettings};
use mag_protocol::codec::{DEFAULT_LIMIT, PROTOCOL_VERSION};
use mag_protocol::floats::Floats;
use mag_protocol::handshake::{self, Refused};
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::message::{Credit, Hello, PolicyUpdate, TrajectoryChunk};
use mag_protocol::snapshot::{Activation, Head, PolicySnapshot};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_OBS_DIM};
use mag_protocol::transport::{self, Publisher, Server, Subscriber, TransportConfig};
use mag_sim::scene::Scene;

fn snapshot(version: u64) -> PolicySnapshot {
    let mut s = PolicySnapshot {
        version,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        hidden: vec![8],
        activation: Activation::Tanh,
        memory: None,
        head: Head::Gaussian,
        obs_mean: Floats(vec![0.0; AUV_OBS_DIM]),
        obs_std: Floats(vec![1.0; AUV_OBS_DIM]),
        obs_clip: 5.0,
        weights: Floats(vec![]),
        log_std: Floats(vec![0.0; AUV_ACT_DIM]),
    };
    s.weights = Floats(vec![0.01; s.parameter_count()]);
    s
}

/// A stand-in learner listening on a free loopback port: it answers hellos as a learner of
/// scene 1 would. Returns its session and endpoint.
async fn stand_in(keys: &RunKeys) -> (transport::Session, String) {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let config = TransportConfig { listen: vec![endpoint.clone()], ..Default::default() };
    let learner = transport::open(&config).await.unwrap();
    let hellos = Server::declare(&learner, keys.hellos(), 8).await.unwrap();
    let ours = Hello {
        protocol_version: PROTOCOL_VERSION,
        run: keys.run().to_owned(),
        role: Role::Learner,
        id: 0,
        incarnation: 1,
        obs_dim: AUV_OBS_DIM as u32,
        act_dim: AUV_ACT_DIM as u32,
        config_hash: Scene::load("scene1").unwrap().config_hash(),
    };
    tokio::spawn(async move {
        while let Ok(q) = hellos.next().await {
            let _ = handshake::answer(q, &ours).await;
        }
    });
    (learner, endpoint)
}

/// Actor 0 of `scene`, two environments, connecting to `endpoint`.
fn settings(
    scene: &str,
    endpoint: String,
    keys: &RunKeys,
    report: Option<std::path::PathBuf>,
) -> ActorSettings {
    let scene = Scene::load(scene).unwrap();
    ActorSettings {
        scene: scene.auv().unwrap().clone(),
        config_hash: scene.config_hash(),
        seed: 1,
        id: Some(0),
        envs: 2,
        chunk_steps: 16,
        window: 4,
        report,
        transport: TransportConfig { connect: vec![endpoint], ..Default::default() },
        keys: keys.clone(),
    }
}

/// An actor of another scene than the learner's ends at its handshake, with the field and both
/// values named.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_actor_of_another_scene_is_refused_with_the_field_and_both_values_named() {
    let keys = RunKeys::new("refused").unwrap();
    let (_learner, endpoint) = stand_in(&keys).await;
    let (_stop, stop_rx) = tokio::sync::watch::channel(false);
    let run = service::run(settings("scene2", endpoint, &keys, None), stop_rx);
    let err =
        tokio::time::timeout(Duration::from_secs(30), run).await.expect("the handshake ends it").unwrap_err();
    let ActorError::Refused(Refused::Rejected(r)) = &err else { panic!("{err}") };
    let hash = |scene| format!("{:016x}", Scene::load(scene).unwrap().config_hash());
    assert_eq!((r.field.as_str(), &r.ours, &r.theirs), ("config_hash", &hash("scene2"), &hash("scene1")));
    assert!(err.to_string().contains("config_hash differs"), "{err}");
}

/// The learner's broadcast of version 7 never reaches the actor; its credits say 7. The actor
/// fetches the policy and its chunks are soon produced with version 7.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_broadcast_the_actor_missed_is_noticed_from_the_credits_and_fetched() {
    let keys = RunKeys::new("missed").unwrap();
    let (learner, endpoint) = stand_in(&keys).await;
    let current = Arc::new(Mutex::new(snapshot(1)));
    let server = Server::declare(&learner, keys.policy_latest(), 8).await.unwrap();
    let serving = current.clone();
    tokio::spawn(async move {
        while let Ok(q) = server.next().await {
            let snapshot = serving.lock().unwrap().clone();
            let _ = transport::reply(q, &PolicyUpdate { run: "missed".into(), snapshot }).await;
        }
    });
    let chunks = Subscriber::<TrajectoryChunk>::declare(&learner, keys.trajectories(), 256, DEFAULT_LIMIT)
        .await
        .unwrap();
    let credits = Publisher::<Credit>::declare(&learner, keys.credit(0)).await.unwrap();

    let dir = std::env::temp_dir().join(format!("mag-actor-missed-{}", std::process::id()));
    let report = dir.join("actor-0.json");
    let settings = settings("scene1", endpoint, &keys, Some(report.clone()));
    let (stop, stop_rx) = tokio::sync::watch::channel(false);
    let actor = tokio::spawn(service::run(settings, stop_rx));

    let mut seen = 0;
    let caught_up = tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            let c = chunks.recv().await.unwrap().message.unwrap();
            seen += 1;
            if seen == 10 {
                // A new policy the actor is never sent: only the credits tell of it.
                *current.lock().unwrap() = snapshot(7);
            }
            let version = current.lock().unwrap().version;
            if c.policy_version == 7 {
                return seen;
            }
            let credit = Credit {
                run: "missed".into(),
                actor: 0,
                incarnation: c.incarnation,
                env: c.env,
                until_seq: c.seq + 5,
                policy_version: version,
            };
            credits.put(&credit).await.unwrap();
        }
    })
    .await;
    stop.send(true).unwrap();
    actor.await.unwrap().unwrap();
    let n = caught_up.expect("the actor never acted with the version its credits announced");
    assert!(n > 10, "version 7 before it existed");
    let r: ActorReport = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(r.policy_fetches >= 1, "{r:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A broadcast policy of another observation size (valid in itself) is refused and counted:
/// the actor neither panics nor acts with it, and takes the next one that fits.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_broadcast_policy_of_another_observation_size_is_refused_and_counted_without_a_panic() {
    let keys = RunKeys::new("shape").unwrap();
    let (learner, endpoint) = stand_in(&keys).await;
    let server = Server::declare(&learner, keys.policy_latest(), 8).await.unwrap();
    tokio::spawn(async move {
        while let Ok(q) = server.next().await {
            let _ = transport::reply(q, &PolicyUpdate { run: "shape".into(), snapshot: snapshot(1) }).await;
        }
    });
    let chunks = Subscriber::<TrajectoryChunk>::declare(&learner, keys.trajectories(), 256, DEFAULT_LIMIT)
        .await
        .unwrap();
    let credits = Publisher::<Credit>::declare(&learner, keys.credit(0)).await.unwrap();
    let policies = Publisher::<PolicyUpdate>::declare(&learner, keys.policy()).await.unwrap();
    let mut other = snapshot(5);
    other.obs_dim = 5;
    other.obs_mean = Floats(vec![0.0; 5]);
    other.obs_std = Floats(vec![1.0; 5]);
    other.weights = Floats(vec![0.01; other.parameter_count()]);
    other.validate().expect("a valid policy, only of another shape");

    let dir = std::env::temp_dir().join(format!("mag-actor-shape-{}", std::process::id()));
    let report = dir.join("actor-0.json");
    let (stop, stop_rx) = tokio::sync::watch::channel(false);
    let actor =
        tokio::spawn(service::run(settings("scene1", endpoint, &keys, Some(report.clone())), stop_rx));
    let mut versions = Vec::new();
    tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            let c = chunks.recv().await.unwrap().message.unwrap();
            versions.push(c.policy_version);
            match versions.len() {
                4 => {
                    policies
                        .put(&PolicyUpdate { run: "shape".into(), snapshot: other.clone() })
                        .await
                        .unwrap();
                }
                20 => {
                    policies.put(&PolicyUpdate { run: "shape".into(), snapshot: snapshot(6) }).await.unwrap();
                }
                _ => {}
            }
            if c.policy_version == 6 {
                return;
            }
            let credit = Credit {
                run: "shape".into(),
                actor: 0,
                incarnation: c.incarnation,
                env: c.env,
                until_seq: c.seq + 5,
                policy_version: 1,
            };
            credits.put(&credit).await.unwrap();
        }
    })
    .await
    .expect("the actor took the policy that fits");
    stop.send(true).unwrap();
    actor.await.unwrap().expect("the actor ends well");
    assert!(!versions.contains(&5), "acted with the policy of 5 observations: {versions:?}");
    let r: ActorReport = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r.policies_refused, 1, "{r:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
