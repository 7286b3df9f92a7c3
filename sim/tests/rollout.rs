//! Recording demonstrations: the recording's start distribution replaces the scene's.

use mag_sim::auv_env::Mode;
use mag_sim::config::Start;
use mag_sim::expert::Expert;
use mag_sim::rollout::{Recording, record};
use mag_sim::scene::Scene;

#[test]
fn a_recordings_start_replaces_the_scenes_and_none_keeps_it() {
    let scene = Scene::load("scene1").unwrap();
    let mut cfg = scene.auv().unwrap().clone();
    cfg.episode.start = Start::Far;
    let rec = |start| {
        let mut expert = Expert::new(&cfg);
        let r = Recording { episodes: 4, seed: 3, mode: Mode::Tracking { steps: 300 }, noise: 0.0, start };
        record(&cfg, scene.config_hash(), &mut expert, r).unwrap()
    };
    let (kept, far, near) = (rec(None), rec(Some(Start::Far)), rec(Some(Start::Near)));
    assert_eq!(kept.observations, far.observations, "None is the scene's own start");
    // Within the capture distance (reward > 0) far more of the time from 3 m behind the target
    // than from at least 5 m away at rest.
    let within = |d: &mag_protocol::demo::Demonstrations| {
        d.rewards.iter().filter(|r| **r > 0.0).count() as f64 / d.len() as f64
    };
    eprintln!("within epsilon: far {:.3}, near {:.3}", within(&far), within(&near));
    assert!(within(&near) > within(&far) + 0.2, "far {} near {}", within(&far), within(&near));
}
