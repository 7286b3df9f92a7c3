//! The paper's Monte Carlo tracking test (section 4): episodes in which reaching the target does
//! not end the episode, and the statistics of eqs. (12)-(14) and Tables 1-4.

use std::sync::Arc;

use mag_protocol::spaces::AUV_OBS_DIM;
use mag_protocol::stats::{Moments, Spread};
use serde::{Deserialize, Serialize};

use crate::auv_env::{AuvEnv, AuvModel, Mode};
use crate::config::{SceneConfig, Start};
use crate::env::{Env, EnvError, episode_seed};
use crate::policy::Policy;

/// What to run.
#[derive(Debug, Clone, Copy)]
pub struct EvalSettings {
    /// Number of tracking episodes.
    pub episodes: u32,
    /// Steps per episode (N of eq. 13 per episode).
    pub steps: u32,
    /// Run seed; episode i starts from `episode_seed(seed, 0, i)`.
    pub seed: u64,
}

/// Running moments of the distance and of both positions.
#[derive(Debug, Clone, Copy, Default)]
struct Tracking {
    distance: Moments,
    auv: [Moments; 2],
    target: [Moments; 2],
}

impl Tracking {
    fn push(&mut self, distance: f64, auv: [f64; 2], target: [f64; 2]) {
        self.distance.push(distance);
        for k in 0..2 {
            self.auv[k].push(auv[k]);
            self.target[k].push(target[k]);
        }
    }

    fn mean_auv(&self) -> [f64; 2] {
        [self.auv[0].mean, self.auv[1].mean]
    }

    fn mean_target(&self) -> [f64; 2] {
        [self.target[0].mean, self.target[1].mean]
    }
}

/// The tracking statistics of a set of steps (one episode, or all of them).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrackingSummary {
    /// Mean distance between vehicle and target centres, eq. (13) (m).
    pub mean_distance: f64,
    /// Sample variance of the distance, eq. (14) (m^2).
    pub var_distance: f64,
    /// Mean vehicle coordinates (m), as in Tables 3 and 4.
    pub mean_auv: [f64; 2],
    /// Mean target coordinates (m).
    pub mean_target: [f64; 2],
    /// Obstacle contacts begun (collision violations, Table 2).
    pub collisions: u32,
    /// Fraction of steps within the capture distance epsilon.
    pub within_epsilon: f64,
}

impl Tracking {
    fn summary(&self, collisions: u32, within: u64) -> TrackingSummary {
        TrackingSummary {
            mean_distance: self.distance.mean,
            var_distance: self.distance.var(),
            mean_auv: self.mean_auv(),
            mean_target: self.mean_target(),
            collisions,
            within_epsilon: within as f64 / self.distance.n.max(1) as f64,
        }
    }
}

/// Statistics of one tracking episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Seed the episode started from.
    pub seed: u64,
    #[serde(flatten)]
    pub tracking: TrackingSummary,
    /// Step of the first capture, if any.
    pub first_capture_step: Option<u32>,
    /// The statistics of the steps from the first capture on (`None` without a capture): the
    /// tracking itself, without the approach from the start.
    #[serde(default)]
    pub after_capture: Option<TrackingSummary>,
    /// Return of eq. (11) over the episode as training would have run it: up to the first
    /// capture or collision, or the training step limit.
    pub training_return: f64,
}

/// All steps of all episodes together.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Pooled {
    /// Total steps.
    pub steps: u64,
    /// Over every step of every episode.
    #[serde(flatten)]
    pub tracking: TrackingSummary,
    /// Fraction of episodes with a capture.
    pub capture_rate: f64,
    /// Over every step from each episode's first capture on (`None` when no episode captured).
    #[serde(default)]
    pub after_capture: Option<TrackingSummary>,
    /// Spread over the episodes with a capture of the step of their first capture.
    #[serde(default)]
    pub steps_to_capture: Option<Spread>,
    /// Spread of `training_return` over episodes.
    pub training_return: Spread,
}

impl Pooled {
    /// Collision violations per simulation of 2000 steps, the N of the paper's eq. (13).
    pub fn collisions_per_2000_steps(&self) -> f64 {
        f64::from(self.tracking.collisions) * 2000.0 / self.steps.max(1) as f64
    }
}

/// The report of `mag eval`; this is also its JSON form.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    pub scene: String,
    pub scene_hash: String,
    /// The start distribution of the test's episodes (reports written before it existed: far).
    #[serde(default)]
    pub start: Start,
    pub policy: String,
    pub episodes: u32,
    pub steps_per_episode: u32,
    pub seed: u64,
    pub pooled: Pooled,
    pub per_episode: Vec<EpisodeStats>,
}

/// One episode, step by step: the positions (m) and distances (m) that the figures draw, and
/// what the vehicle did, for reading a failure (`mag eval --trace`). A trace read back from a
/// run's `trace.csv` holds the positions and distances only.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    pub auv: Vec<[f32; 2]>,
    pub target: Vec<[f32; 2]>,
    pub distance: Vec<f32>,
    /// Heading (rad, counter-clockwise from +x) and surge through the water (m/s).
    pub heading: Vec<f32>,
    pub surge: Vec<f32>,
    /// The action the policy took (throttle, steering), before clipping.
    pub actions: Vec<[f32; 2]>,
    /// Whether the hull touched a wall, and whether an obstacle contact began (a collision
    /// violation), in the step.
    pub wall: Vec<bool>,
    pub collision: Vec<bool>,
    /// What a shadow policy (the expert, as a rule) would have done in the same state
    /// (throttle, steering), when `evaluate` was given one; empty otherwise.
    pub shadow: Vec<[f32; 2]>,
}

/// Runs the tracking test. Returns the report and the trace of every episode.
///
/// A `shadow` policy is asked for its action in every state the tested policy meets and told
/// the action that was run instead, so that it follows the episode as if it were driving; its
/// answers go into the traces. With the expert as shadow, the traces show where a policy
/// departs from the expert on the policy's own states rather than on the expert's.
pub fn evaluate(
    scene: &SceneConfig,
    scene_hash: u64,
    policy: &mut dyn Policy,
    mut shadow: Option<&mut dyn Policy>,
    settings: EvalSettings,
) -> Result<(EvalReport, Vec<Trace>), EnvError> {
    let mut tested = scene.clone();
    tested.episode.start = scene.episode.test_start;
    let model: Arc<AuvModel> = AuvModel::new(&tested);
    let mut env = AuvEnv::new(model, Mode::Tracking { steps: settings.steps });
    let mut obs = vec![0.0f32; AUV_OBS_DIM];
    let mut action = [0.0f32; 2];
    let mut per_episode = Vec::with_capacity(settings.episodes as usize);
    let mut traces = Vec::with_capacity(settings.episodes as usize);
    let mut all = Tracking::default();
    let mut within_total = 0u64;
    // From each episode's first capture on: moments, collisions, steps within epsilon.
    let (mut all_after, mut collisions_after, mut within_after) = (Tracking::default(), 0u32, 0u64);
    for i in 0..settings.episodes {
        let seed = episode_seed(settings.seed, 0, u64::from(i));
        env.reset(seed, &mut obs)?;
        policy.reset();
        if let Some(sh) = shadow.as_deref_mut() {
            sh.reset();
        }
        let mut ep = Tracking::default();
        let (mut ep_after, mut ep_collisions_after, mut ep_within_after) = (Tracking::default(), 0u32, 0u64);
        let mut trace = Trace::default();
        let (mut collisions, mut within) = (0u32, 0u64);
        let mut first_capture = None;
        let mut ret = 0.0;
        let mut training_over = false;
        for step in 1..=settings.steps {
            policy.act(&obs, &mut action);
            if let Some(sh) = shadow.as_deref_mut() {
                let mut asked = [0.0f32; 2];
                sh.act(&obs, &mut asked);
                sh.executed(&action.map(|a| a.clamp(-1.0, 1.0)));
                trace.shadow.push(asked);
            }
            let out = env.step(&action, &mut obs)?;
            let info = out.info;
            let (v, t) = (env.vehicle(), env.target());
            let (va, ta) = ([v.x, v.y], [t.x, t.y]);
            ep.push(info.distance, va, ta);
            all.push(info.distance, va, ta);
            trace.auv.push([v.x as f32, v.y as f32]);
            trace.target.push([t.x as f32, t.y as f32]);
            trace.distance.push(info.distance as f32);
            trace.heading.push(v.s.atan2(v.c) as f32);
            trace.surge.push(v.u as f32);
            trace.actions.push(action);
            trace.wall.push(info.wall);
            trace.collision.push(info.collision);
            collisions += u32::from(info.collision);
            within += u64::from(info.captured);
            if info.captured && first_capture.is_none() {
                first_capture = Some(step);
            }
            if first_capture.is_some() {
                ep_after.push(info.distance, va, ta);
                all_after.push(info.distance, va, ta);
                ep_collisions_after += u32::from(info.collision);
                ep_within_after += u64::from(info.captured);
            }
            if !training_over {
                ret += f64::from(out.reward);
                training_over = info.captured || info.collision || step >= scene.episode.max_steps;
            }
        }
        within_total += within;
        collisions_after += ep_collisions_after;
        within_after += ep_within_after;
        per_episode.push(EpisodeStats {
            seed,
            tracking: ep.summary(collisions, within),
            first_capture_step: first_capture,
            after_capture: first_capture.map(|_| ep_after.summary(ep_collisions_after, ep_within_after)),
            training_return: ret,
        });
        traces.push(trace);
    }
    let steps = all.distance.n;
    let episodes = per_episode.len().max(1) as f64;
    let pooled = Pooled {
        steps,
        tracking: all.summary(per_episode.iter().map(|e| e.tracking.collisions).sum(), within_total),
        capture_rate: per_episode.iter().filter(|e| e.first_capture_step.is_some()).count() as f64 / episodes,
        after_capture: (all_after.distance.n > 0).then(|| all_after.summary(collisions_after, within_after)),
        steps_to_capture: per_episode
            .iter()
            .any(|e| e.first_capture_step.is_some())
            .then(|| Spread::of(per_episode.iter().filter_map(|e| e.first_capture_step).map(f64::from))),
        training_return: Spread::of(per_episode.iter().map(|e| e.training_return)),
    };
    let report = EvalReport {
        scene: scene.name.clone(),
        scene_hash: format!("{scene_hash:016x}"),
        start: scene.episode.test_start,
        policy: policy.name(),
        episodes: settings.episodes,
        steps_per_episode: settings.steps,
        seed: settings.seed,
        pooled,
        per_episode,
    };
    Ok((report, traces))
}

/// Steps of the paper's test simulation, the N of eq. (13).
pub const PAPER_STEPS: u32 = 2000;

/// Simulations of the paper-style test. The paper reports one; one 2000-step simulation per
/// policy left MAG against GAIL ordered differently by every metric (issue 47), so each policy
/// is tested from ten near starts and the statistics pooled over them.
pub const PAPER_EPISODES: u32 = 10;

/// The test as the paper ran it, repeated: [`PAPER_EPISODES`] continuous simulations of
/// [`PAPER_STEPS`] steps that start near the target ([`Start::Near`], whatever the scene's own
/// start), so that d, Var_d and the mean coordinates measure tracking rather than a long
/// approach. `scene_hash` is the hash of the scene as configured; the report's `start` says
/// that the starts were near. Returns the first simulation's trace.
pub fn paper_style(
    scene: &SceneConfig,
    scene_hash: u64,
    policy: &mut dyn Policy,
    seed: u64,
) -> Result<(EvalReport, Trace), EnvError> {
    let mut near = scene.clone();
    near.episode.test_start = Start::Near;
    let settings = EvalSettings { episodes: PAPER_EPISODES, steps: PAPER_STEPS, seed };
    let (report, mut traces) = evaluate(&near, scene_hash, policy, None, settings)?;
    Ok((report, traces.swap_remove(0)))
}
