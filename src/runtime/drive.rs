//! `mag drive`: a trained policy as the controller of one or many vehicles over Zenoh. Each
//! vehicle puts its observations on `mag/<run>/vehicle/<id>/observation` and reads the
//! controller's commands on `.../command`; the wire format is `mag_protocol::vehicle`'s. The
//! controller keeps each vehicle's memory (a recurrent policy), forgets it on `.../reset`, and
//! answers nothing it cannot trust: a message of the wrong size, with a value that is not
//! finite, out of order, from a bad id, or from one vehicle more than it may drive is refused,
//! counted by reason and logged once per reason. Its counts go to `mag/<run>/metrics/controller/<id>`
//! every second and to standard output at the end.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use mag_protocol::keys::{Role, RunKeys};
use mag_protocol::secure::Principal;
use mag_protocol::snapshot::{PolicySnapshot, Scratch};
use mag_protocol::transport::{self, BytesPublisher, BytesSubscriber, JsonPublisher, Session};
use mag_protocol::vehicle::{self, Refusal};
use serde::Serialize;
use tokio::sync::watch;

use super::net::{self, NetArgs};

#[derive(Args, Debug)]
pub struct DriveArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// The policy file to steer with (`policy.magpol`).
    #[arg(long)]
    pub policy: PathBuf,
    /// This controller's id, in its metrics key.
    #[arg(long, default_value_t = 0)]
    pub id: u32,
    /// Vehicles driven at once; an observation from one more is refused (`too_many_vehicles`).
    #[arg(long, default_value_t = 256)]
    pub max_vehicles: usize,
    /// Leave after this many seconds (0: at Ctrl-C or SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    pub duration: f64,
}

/// What one controller did.
#[derive(Debug, Default, Clone, Serialize, PartialEq)]
pub struct DriveStats {
    pub commands: u64,
    pub resets: u64,
    /// Messages not answered, by [`Refusal::name`].
    pub refused: BTreeMap<&'static str, u64>,
    pub vehicles: usize,
}

/// One vehicle's state: its memory and the last sequence number answered.
struct Vehicle {
    memory: Vec<f32>,
    last_seq: Option<u64>,
}

/// The controller's state, apart from the network: the policy and every vehicle's memory.
pub struct Controller {
    policy: PolicySnapshot,
    scratch: Scratch,
    vehicles: HashMap<String, Vehicle>,
    max_vehicles: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    pub stats: DriveStats,
}

impl Controller {
    pub fn new(policy: PolicySnapshot, max_vehicles: usize) -> Self {
        let action = vec![0.0; policy.act_dim as usize];
        Self {
            policy,
            scratch: Scratch::default(),
            vehicles: HashMap::new(),
            max_vehicles,
            obs: Vec::new(),
            action,
            stats: DriveStats::default(),
        }
    }

    /// The bytes of the largest observation the policy takes.
    pub fn observation_bytes(&self) -> usize {
        vehicle::HEADER + 4 * self.policy.obs_dim as usize
    }

    /// The command that answers vehicle `id`'s observation, or why there is none.
    pub fn on_observation(&mut self, id: &str, bytes: &[u8]) -> Result<Vec<u8>, Refusal> {
        let answer = self.answer(id, bytes);
        match answer {
            Ok(_) => self.stats.commands += 1,
            Err(r) => self.refuse(id, r),
        }
        answer
    }

    fn answer(&mut self, id: &str, bytes: &[u8]) -> Result<Vec<u8>, Refusal> {
        let seq = vehicle::decode(bytes, self.policy.obs_dim as usize, &mut self.obs)?;
        let v = self.vehicle(id)?;
        if v.last_seq.is_some_and(|last| seq <= last) {
            return Err(Refusal::OutOfOrder);
        }
        v.last_seq = Some(seq);
        let memory = &mut self.vehicles.get_mut(id).expect("made above").memory;
        self.policy.mean_action(&self.obs, memory, &mut self.action, &mut self.scratch);
        Ok(vehicle::encode(seq, &self.action))
    }

    /// Vehicle `id`'s episode starts again: its memory is zeroed and its sequence forgotten.
    pub fn on_reset(&mut self, id: &str) -> Result<(), Refusal> {
        match self.vehicle(id) {
            Ok(v) => {
                v.memory.iter_mut().for_each(|m| *m = 0.0);
                v.last_seq = None;
                self.stats.resets += 1;
                Ok(())
            }
            Err(r) => {
                self.refuse(id, r);
                Err(r)
            }
        }
    }

    /// Vehicle `id`'s state, made at its first message while there is room.
    fn vehicle(&mut self, id: &str) -> Result<&mut Vehicle, Refusal> {
        if !vehicle::valid_id(id) {
            return Err(Refusal::BadId);
        }
        if !self.vehicles.contains_key(id) {
            if self.vehicles.len() >= self.max_vehicles {
                return Err(Refusal::TooManyVehicles);
            }
            let memory = vec![0.0; self.policy.memory_size()];
            self.vehicles.insert(id.to_owned(), Vehicle { memory, last_seq: None });
            self.stats.vehicles = self.vehicles.len();
        }
        Ok(self.vehicles.get_mut(id).expect("present"))
    }

    fn refuse(&mut self, id: &str, r: Refusal) {
        let n = self.stats.refused.entry(r.name()).or_default();
        *n += 1;
        if *n == 1 {
            let shown: String = id.chars().take(40).collect();
            tracing::warn!(
                "refused a message of vehicle '{shown}': {r} (counted as {}; said once)",
                r.name()
            );
        }
    }
}

pub async fn run(a: DriveArgs) -> anyhow::Result<()> {
    let policy =
        PolicySnapshot::load(&a.policy).with_context(|| format!("--policy {}", a.policy.display()))?;
    anyhow::ensure!(a.max_vehicles >= 1, "--max-vehicles must be at least 1");
    anyhow::ensure!(a.duration.is_finite() && a.duration >= 0.0, "--duration must be a number of seconds");
    let session = transport::open(&a.net.transport(Principal::Controller)?).await?;
    let keys = a.net.keys()?;
    let mut stop = net::shutdown_signal();
    if a.duration > 0.0 {
        let (tx, rx) = watch::channel(false);
        let secs = a.duration;
        let mut signal = stop.clone();
        tokio::spawn(async move {
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_secs_f64(secs)) => {}
                _ = signal.changed() => {}
            }
            let _ = tx.send(true);
        });
        stop = rx;
    }
    eprintln!(
        "mag drive: policy {} (v{}) answers {} as {}",
        a.policy.display(),
        policy.version,
        keys.vehicle("*", "observation"),
        keys.vehicle("*", "command")
    );
    let mut controller = Controller::new(policy, a.max_vehicles);
    let served = serve(&session, &keys, a.id, &mut controller, stop).await;
    transport::leave(session, "mag drive").await;
    served?;
    println!("mag drive: {}", serde_json::to_string(&controller.stats)?);
    Ok(())
}

/// How long the first command to a vehicle waits for its subscriber to be known.
const FIRST_COMMAND_WAIT: Duration = Duration::from_secs(2);

/// Answers observations and resets until `stop` turns true.
pub async fn serve(
    session: &Session,
    keys: &RunKeys,
    id: u32,
    controller: &mut Controller,
    mut stop: watch::Receiver<bool>,
) -> anyhow::Result<()> {
    let limit = controller.observation_bytes();
    let observations =
        BytesSubscriber::declare(session, keys.vehicle("*", "observation"), 1024, limit).await?;
    let resets = BytesSubscriber::declare(session, keys.vehicle("*", "reset"), 64, 64).await?;
    let metrics = JsonPublisher::declare(session, keys.metrics(Role::Controller, id)).await?;
    let mut commands: HashMap<String, BytesPublisher> = HashMap::new();
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    while !*stop.borrow() {
        tokio::select! {
            got = observations.recv() => {
                let (key, bytes) = got?;
                let Some(vehicle) = keys.parse_vehicle(&key, "observation") else { continue };
                if let Ok(command) = controller.on_observation(vehicle, &bytes) {
                    if !commands.contains_key(vehicle) {
                        let p = BytesPublisher::declare(session, keys.vehicle(vehicle, "command")).await?;
                        // Through a router, a new publisher hears of the vehicle's subscriber a
                        // moment later, and a put before that reaches nobody.
                        p.wait_for_subscribers(FIRST_COMMAND_WAIT).await?;
                        commands.insert(vehicle.to_owned(), p);
                    }
                    commands[vehicle].put(command).await?;
                }
            }
            got = resets.recv() => {
                let (key, _) = got?;
                if let Some(vehicle) = keys.parse_vehicle(&key, "reset") {
                    let _ = controller.on_reset(vehicle);
                }
            }
            _ = tick.tick() => metrics.put(&controller.stats).await?,
            _ = stop.changed() => {}
        }
    }
    metrics.put(&controller.stats).await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use mag_protocol::floats::Floats;
    use mag_protocol::snapshot::{Activation, Head, Memory};

    use super::*;

    fn recurrent() -> PolicySnapshot {
        let mut s = PolicySnapshot {
            version: 1,
            obs_dim: 3,
            act_dim: 2,
            hidden: vec![4],
            activation: Activation::Tanh,
            memory: Some(Memory { size: 4 }),
            head: Head::Gaussian,
            obs_mean: Floats(vec![0.0; 3]),
            obs_std: Floats(vec![1.0; 3]),
            obs_clip: 5.0,
            weights: Floats(vec![]),
            log_std: Floats(vec![0.0; 2]),
        };
        s.weights = Floats((0..s.parameter_count()).map(|i| ((i * 37 % 17) as f32 - 8.0) / 20.0).collect());
        s
    }

    #[test]
    fn each_vehicle_keeps_its_memory_and_bad_messages_are_refused_by_reason() {
        let policy = recurrent();
        let mut c = Controller::new(policy.clone(), 2);
        let obs = [0.5, -1.0, 2.0];
        // The same observations as the policy file gives, memory threaded per vehicle.
        let (mut memory, mut scratch, mut action) = (vec![0.0; 4], Scratch::default(), vec![0.0; 2]);
        for seq in 1..=3 {
            let cmd = c.on_observation("a", &vehicle::encode(seq, &obs)).unwrap();
            let mut got = Vec::new();
            assert_eq!(vehicle::decode(&cmd, 2, &mut got), Ok(seq));
            policy.mean_action(&obs, &mut memory, &mut action, &mut scratch);
            assert_eq!(got, action, "step {seq}");
        }
        let first = c.on_observation("b", &vehicle::encode(1, &obs)).unwrap();
        let mut fresh = Vec::new();
        vehicle::decode(&first, 2, &mut fresh).unwrap();
        assert_ne!(fresh, action, "vehicle b starts from its own zero memory");
        assert_eq!(c.on_observation("a", &vehicle::encode(3, &obs)), Err(Refusal::OutOfOrder));
        assert_eq!(c.on_observation("a", &vehicle::encode(9, &obs[..2])), Err(Refusal::Size));
        assert_eq!(
            c.on_observation("a", &vehicle::encode(9, &[f32::INFINITY, 0.0, 0.0])),
            Err(Refusal::NonFinite)
        );
        assert_eq!(c.on_observation("c", &vehicle::encode(1, &obs)), Err(Refusal::TooManyVehicles));
        assert_eq!(c.on_observation("a*", &vehicle::encode(1, &obs)), Err(Refusal::BadId));
        c.on_reset("a").unwrap();
        let again = c.on_observation("a", &vehicle::encode(1, &obs)).unwrap();
        assert_eq!(again, first, "after a reset vehicle a starts as a fresh one");
        let refused: Vec<_> = c.stats.refused.iter().map(|(k, v)| (*k, *v)).collect();
        assert_eq!(
            refused,
            [("bad_id", 1), ("non_finite", 1), ("out_of_order", 1), ("size", 1), ("too_many_vehicles", 1)]
        );
        assert_eq!((c.stats.commands, c.stats.resets, c.stats.vehicles), (5, 1, 2));
    }
}
