//! The AUV environment's contract: determinism, every reward and termination case, walls and
//! obstacles, and the vector of environments.

use mag_protocol::spaces::{AUV_OBS_DIM, OBS_AUV_POS, OBS_RAYS, SENSOR_RAYS};
use mag_sim::auv_env::{AuvEnv, AuvModel, Mode};
use mag_sim::config::{Obstacle, SceneConfig, Start};
use mag_sim::env::{Env, EnvError, VecEnv};
use mag_sim::scene::Scene;

fn scene(name: &str) -> SceneConfig {
    Scene::load(name).unwrap().auv().unwrap().clone()
}

fn env(cfg: &SceneConfig, mode: Mode) -> AuvEnv {
    AuvEnv::new(AuvModel::new(cfg), mode)
}

/// Runs `steps` steps of a fixed action pattern and returns every observation and reward.
fn trajectory(cfg: &SceneConfig, seed: u64, steps: usize) -> Vec<f32> {
    let mut e = env(cfg, Mode::Tracking { steps: steps as u32 });
    let mut obs = vec![0.0; AUV_OBS_DIM];
    e.reset(seed, &mut obs).unwrap();
    let mut out = obs.clone();
    for i in 0..steps {
        let a = [((i as f32) * 0.37).sin(), ((i as f32) * 0.11).cos()];
        let s = e.step(&a, &mut obs).unwrap();
        out.extend_from_slice(&obs);
        out.push(s.reward);
    }
    out
}

#[test]
fn same_seed_same_config_gives_a_bit_identical_trajectory() {
    for name in ["scene1", "scene2", "scene3"] {
        let cfg = scene(name);
        let a = trajectory(&cfg, 42, 1500);
        let b = trajectory(&cfg, 42, 1500);
        assert_eq!(
            a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            "{name}"
        );
        assert_ne!(a, trajectory(&cfg, 43, 1500), "{name}: other seed, other trajectory");
    }
}

#[test]
fn starts_are_clear_far_from_the_target_and_at_rest() {
    let mut cfg = scene("scene3");
    cfg.episode.start = Start::Far;
    let mut e = env(&cfg, Mode::Training);
    let mut obs = vec![0.0; AUV_OBS_DIM];
    for seed in 0..500 {
        e.reset(seed, &mut obs).unwrap();
        let v = *e.vehicle();
        let t = e.target();
        assert!((v.x - t.x).hypot(v.y - t.y) >= cfg.episode.min_start_distance);
        assert!(v.x.abs() < 12.5 - 1.5 && v.y.abs() < 12.5 - 1.5);
        for o in &cfg.obstacles {
            assert!((v.x - o.x).hypot(v.y - o.y) > o.radius + 1.5);
        }
        assert_eq!((v.u, v.v, v.r), (0.0, 0.0, 0.0));
        assert_eq!(obs[OBS_AUV_POS], v.x as f32);
    }
}

#[test]
fn a_near_start_is_behind_the_target_on_its_loop_moving_with_it() {
    for name in ["scene1", "scene2", "scene3"] {
        let mut cfg = scene(name);
        cfg.episode.start = Start::Near;
        let mut e = env(&cfg, Mode::Tracking { steps: 50 });
        let mut obs = vec![0.0; AUV_OBS_DIM];
        for seed in 0..200 {
            e.reset(seed, &mut obs).unwrap();
            let (v, t) = (*e.vehicle(), *e.target());
            let d = (v.x - t.x).hypot(v.y - t.y);
            // Along a corner the chord is shorter than the arc, never shorter than the capture distance.
            assert!(d <= cfg.episode.near_distance + 1e-9 && d > 2.0, "{name} seed {seed}: d {d}");
            let (cx, cy) = e.current().velocity_at(v.x, v.y, 12.5, cfg.current.wall_layer);
            let (gx, gy) = v.body_to_world(v.u, v.v);
            let (gx, gy) = (gx + cx, gy + cy);
            let speed = t.loop_speed(&cfg.target);
            assert!((gx.hypot(gy) - speed).abs() < 1e-9, "{name} seed {seed}: moves with the target");
            let towards = ((t.x - v.x) * v.c + (t.y - v.y) * v.s) / d;
            assert!(towards > 0.7, "{name} seed {seed}: heads towards the target ({towards})");
            for o in &cfg.obstacles {
                assert!((v.x - o.x).hypot(v.y - o.y) > o.radius + 1.5);
            }
        }
        // The start's thrust holds the start's speed: with that throttle and the rudder amidships
        // the vehicle keeps its surge for a second.
        e.reset(7, &mut obs).unwrap();
        let u0 = e.vehicle().u;
        let throttle = (2.0 * e.actuators().thrust / cfg.actuators.max_thrust - 1.0) as f32;
        for _ in 0..10 {
            e.step(&[throttle, 0.0], &mut obs).unwrap();
        }
        assert!((e.vehicle().u - u0).abs() < 0.02, "{name}: surge {u0} -> {}", e.vehicle().u);
    }
}

#[test]
fn a_mixed_start_draws_near_starts_at_its_fraction_and_far_ones_otherwise() {
    let mut cfg = scene("scene1");
    cfg.episode.start = Start::Mixed;
    cfg.episode.near_fraction = 0.25;
    let mut e = env(&cfg, Mode::Training);
    let mut obs = vec![0.0; AUV_OBS_DIM];
    let mut near = 0;
    for seed in 0..800 {
        e.reset(seed, &mut obs).unwrap();
        let (v, t) = (e.vehicle(), e.target());
        let d = (v.x - t.x).hypot(v.y - t.y);
        if d <= cfg.episode.near_distance {
            near += 1;
            assert!(v.u > 0.0);
        } else {
            assert!(d >= cfg.episode.min_start_distance);
            assert_eq!((v.u, v.v, v.r), (0.0, 0.0, 0.0));
        }
    }
    assert!((150..=250).contains(&near), "{near} of 800 near starts at a fraction of 0.25");
}

#[test]
fn an_ordinary_step_costs_one_thousandth() {
    let cfg = scene("scene1");
    let mut e = env(&cfg, Mode::Training);
    let mut obs = vec![0.0; AUV_OBS_DIM];
    e.reset(1, &mut obs).unwrap();
    let s = e.step(&[-1.0, 0.0], &mut obs).unwrap();
    assert_eq!(s.reward, -0.001);
    assert!(!s.terminated && !s.truncated && !s.info.captured);
}

/// A scene whose target barely moves, so a test can place the vehicle relative to it.
fn still_target(mut cfg: SceneConfig) -> SceneConfig {
    cfg.target.speed = 1e-6;
    cfg.target.speed_noise = 0.0;
    cfg.target.heading_noise = 0.0;
    cfg
}

/// Drives straight at full throttle until the episode ends; returns the last step.
fn drive_until_done(e: &mut AuvEnv, limit: usize) -> mag_sim::env::Step<mag_sim::auv_env::AuvInfo> {
    let mut obs = vec![0.0; AUV_OBS_DIM];
    for _ in 0..limit {
        let s = e.step(&[1.0, 0.0], &mut obs).unwrap();
        if s.done() {
            return s;
        }
    }
    panic!("no episode end within {limit} steps");
}

/// Resets until the vehicle starts heading at `goal` (the target when `None`) within 12 m,
/// with the target off the line when aiming elsewhere.
fn reset_facing(e: &mut AuvEnv, goal: Option<(f64, f64)>) {
    let mut obs = vec![0.0; AUV_OBS_DIM];
    for seed in 0..200_000 {
        e.reset(seed, &mut obs).unwrap();
        let v = *e.vehicle();
        let t = *e.target();
        let g = goal.unwrap_or((t.x, t.y));
        let (dx, dy) = (g.0 - v.x, g.1 - v.y);
        let d = dx.hypot(dy);
        let aligned = (v.c * dx + v.s * dy) / d > 0.9995;
        let q = mag_sim::geometry::closest_on_segment((t.x, t.y), (v.x, v.y), g);
        let target_clear = goal.is_none() || (q.0 - t.x).hypot(q.1 - t.y) > 3.0;
        if aligned && target_clear && d < 12.0 {
            return;
        }
    }
    panic!("no start facing {goal:?}");
}

#[test]
fn reaching_the_target_pays_one_and_terminates() {
    let cfg = still_target(scene("scene1"));
    let mut e = env(&cfg, Mode::Training);
    reset_facing(&mut e, None);
    let s = drive_until_done(&mut e, 1000);
    assert!(s.terminated && !s.truncated, "{s:?}");
    assert!(s.info.captured && s.info.distance <= 1.0);
    assert_eq!(s.reward, 1.0);
}

#[test]
fn an_obstacle_collision_costs_a_tenth_and_terminates() {
    let mut cfg = still_target(scene("scene1"));
    cfg.obstacles = vec![Obstacle { x: 0.0, y: 0.0, radius: 2.0 }];
    let mut e = env(&cfg, Mode::Training);
    reset_facing(&mut e, Some((0.0, 0.0)));
    let s = drive_until_done(&mut e, 1000);
    assert!(s.terminated && s.info.collision && !s.info.captured, "{s:?}");
    assert_eq!(s.reward, -0.1);
}

#[test]
fn episodes_are_truncated_at_the_step_limit_and_not_terminated() {
    let mut cfg = scene("scene1");
    cfg.episode.max_steps = 50;
    let mut e = env(&cfg, Mode::Training);
    let mut obs = vec![0.0; AUV_OBS_DIM];
    e.reset(3, &mut obs).unwrap();
    for i in 1..=50 {
        let s = e.step(&[-1.0, 0.0], &mut obs).unwrap();
        assert!(!s.terminated);
        assert_eq!(s.truncated, i == 50);
    }
}

#[test]
fn tracking_tests_never_terminate() {
    let cfg = still_target(scene("scene1"));
    let mut e = env(&cfg, Mode::Tracking { steps: 600 });
    reset_facing(&mut e, None);
    let mut obs = vec![0.0; AUV_OBS_DIM];
    let mut captured = false;
    for i in 1..=600 {
        let s = e.step(&[1.0, 0.0], &mut obs).unwrap();
        captured |= s.info.captured;
        assert!(!s.terminated);
        assert_eq!(s.truncated, i == 600);
    }
    assert!(captured);
}

#[test]
fn walls_keep_the_vehicle_in_the_pool_at_full_speed() {
    let cfg = scene("scene1");
    let mut e = env(&cfg, Mode::Tracking { steps: 20_000 });
    let mut obs = vec![0.0; AUV_OBS_DIM];
    e.reset(9, &mut obs).unwrap();
    let mut touched = false;
    for i in 0..20_000 {
        // Full throttle with slowly alternating rudder sweeps the pool and hits walls.
        let steer = if (i / 300) % 2 == 0 { 0.05 } else { -0.3 };
        let s = e.step(&[1.0, steer], &mut obs).unwrap();
        touched |= s.info.wall;
        let v = e.vehicle();
        for end in [1.0, -1.0] {
            let x = v.x + end * 0.665 * v.c;
            let y = v.y + end * 0.665 * v.s;
            assert!(x.abs() <= 12.5 - 0.095 + 1e-9 && y.abs() <= 12.5 - 0.095 + 1e-9, "step {i}: ({x}, {y})");
        }
        assert!(obs.iter().all(|o| o.is_finite()));
    }
    assert!(touched, "the sweep never reached a wall");
}

#[test]
fn obstacles_stop_the_hull_and_count_one_collision_per_contact() {
    let mut cfg = scene("scene1");
    cfg.obstacles = vec![Obstacle { x: 0.0, y: 0.0, radius: 4.0 }];
    let mut e = env(&cfg, Mode::Tracking { steps: 20_000 });
    let mut obs = vec![0.0; AUV_OBS_DIM];
    e.reset(5, &mut obs).unwrap();
    let mut collisions = 0;
    for i in 0..20_000 {
        let steer = if (i / 200) % 2 == 0 { 0.1 } else { -0.4 };
        let s = e.step(&[1.0, steer], &mut obs).unwrap();
        collisions += u32::from(s.info.collision);
        let v = e.vehicle();
        let gap = mag_sim::geometry::closest_on_segment(
            (0.0, 0.0),
            (v.x + 0.665 * v.c, v.y + 0.665 * v.s),
            (v.x - 0.665 * v.c, v.y - 0.665 * v.s),
        );
        assert!(gap.0.hypot(gap.1) >= 4.095 - 1e-9, "step {i}: the hull is inside the obstacle");
    }
    assert!(collisions > 0);
}

#[test]
fn the_sensor_sees_an_obstacle_ahead() {
    let mut cfg = scene("scene1");
    cfg.obstacles = vec![Obstacle { x: 0.0, y: 0.0, radius: 3.0 }];
    let mut e = env(&cfg, Mode::Tracking { steps: 5000 });
    let mut obs = vec![0.0; AUV_OBS_DIM];
    e.reset(2, &mut obs).unwrap();
    let mut seen = false;
    for _ in 0..5000 {
        e.step(&[0.5, 0.1], &mut obs).unwrap();
        seen |= obs[OBS_RAYS..OBS_RAYS + SENSOR_RAYS].iter().any(|&r| r < 1.0);
        assert!(obs[OBS_RAYS..OBS_RAYS + SENSOR_RAYS].iter().all(|&r| (0.0..=1.0).contains(&r)));
    }
    assert!(seen);
}

#[test]
fn non_finite_or_misshapen_actions_are_errors_not_nan_states() {
    let cfg = scene("scene1");
    let mut e = env(&cfg, Mode::Training);
    let mut obs = vec![0.0; AUV_OBS_DIM];
    e.reset(1, &mut obs).unwrap();
    let before = *e.vehicle();
    assert!(matches!(e.step(&[f32::NAN, 0.0], &mut obs), Err(EnvError::NonFiniteAction { index: 0, .. })));
    assert!(matches!(
        e.step(&[0.0, f32::INFINITY], &mut obs),
        Err(EnvError::NonFiniteAction { index: 1, .. })
    ));
    assert!(matches!(e.step(&[0.0], &mut obs), Err(EnvError::ActionShape { found: 1, expected: 2 })));
    assert_eq!(*e.vehicle(), before);
    // Out-of-range values are clipped: the same as the range's end.
    let mut a = env(&cfg, Mode::Training);
    let mut b = env(&cfg, Mode::Training);
    a.reset(1, &mut obs).unwrap();
    b.reset(1, &mut obs).unwrap();
    a.step(&[5.0, -9.0], &mut obs).unwrap();
    b.step(&[1.0, -1.0], &mut obs).unwrap();
    assert_eq!(a.vehicle(), b.vehicle());
}

#[test]
fn a_vector_of_environments_resets_finished_episodes_and_keeps_their_final_observation() {
    let mut cfg = scene("scene1");
    cfg.episode.max_steps = 10;
    let model = AuvModel::new(&cfg);
    let envs = (0..3).map(|_| AuvEnv::new(model.clone(), Mode::Training)).collect();
    let mut v = VecEnv::new(envs, 11).unwrap();
    let first = v.obs().to_vec();
    assert_ne!(first[..AUV_OBS_DIM], first[AUV_OBS_DIM..2 * AUV_OBS_DIM], "distinct streams");
    let actions = [-1.0f32; 6];
    for i in 1..=10 {
        v.step(&actions).unwrap();
        let done = v.steps().iter().all(|s| s.truncated);
        assert_eq!(done, i == 10);
    }
    for k in 0..3 {
        assert_ne!(v.final_obs(k), &v.obs()[k * AUV_OBS_DIM..(k + 1) * AUV_OBS_DIM]);
        assert_eq!(v.envs()[k].steps(), 0);
    }
    v.step(&actions).unwrap();
    for k in 0..3 {
        assert_eq!(v.final_obs(k), &v.obs()[k * AUV_OBS_DIM..(k + 1) * AUV_OBS_DIM]);
    }
}

#[test]
fn a_resumed_vector_of_environments_continues_exactly_where_the_original_was() {
    let cfg = scene("scene1");
    let model = AuvModel::new(&cfg);
    let make = || (0..2).map(|_| AuvEnv::new(model.clone(), Mode::Training)).collect::<Vec<_>>();
    let mut v = VecEnv::new(make(), 5).unwrap();
    let mut logs: Vec<Vec<f32>> = vec![Vec::new(); 2];
    for t in 0..150 {
        let a = [((t as f32) * 0.1).sin(), 0.8, -0.3, ((t as f32) * 0.05).cos()];
        v.step(&a).unwrap();
        for (k, log) in logs.iter_mut().enumerate() {
            if v.steps()[k].done() {
                log.clear();
            } else {
                log.extend_from_slice(&a[k * 2..k * 2 + 2]);
            }
        }
    }
    let positions: Vec<(u64, &[f32])> = (0..2).map(|k| (v.episode(k), logs[k].as_slice())).collect();
    let mut w = VecEnv::resume(make(), 5, &positions).unwrap();
    assert_eq!(v.obs(), w.obs());
    for _ in 0..50 {
        v.step(&[0.3, 0.9, 0.1, -0.9]).unwrap();
        w.step(&[0.3, 0.9, 0.1, -0.9]).unwrap();
        assert_eq!(v.obs(), w.obs());
        assert_eq!(v.steps(), w.steps());
    }
}
