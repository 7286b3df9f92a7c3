//! The `mag` binary end to end: demonstrations, evaluation and clear errors on bad input.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn mag(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mag")).args(args).output().expect("mag runs")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mag-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn demo(dir: &Path) -> PathBuf {
    let out = dir.join("scene1.demo");
    let o =
        mag(&["demo", "--scene", "scene1", "--episodes", "3", "--seed", "7", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    out
}

#[test]
fn demo_writes_a_file_that_reads_back_with_the_scene_hash() {
    let dir = scratch("demo");
    let path = demo(&dir);
    let d = mag_protocol::demo::Demonstrations::read(&path).unwrap();
    let scene = mag_sim::scene::Scene::load("scene1").unwrap();
    assert_eq!(d.episodes(), 3);
    assert_eq!(d.header.scene, "scene1");
    assert_eq!(d.header.scene_hash, scene.config_hash());
    assert_eq!(d.header.obs_dim, mag_protocol::spaces::AUV_OBS_DIM);
    let o = mag(&["inspect", path.to_str().unwrap()]);
    assert!(o.status.success() && text(&o).contains("3 episodes"), "{}", text(&o));
    // Same seed, same bytes.
    let again = dir.join("again.demo");
    let o = mag(&[
        "demo",
        "--scene",
        "scene1",
        "--episodes",
        "3",
        "--seed",
        "7",
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert_eq!(std::fs::read(&path).unwrap(), std::fs::read(&again).unwrap());
}

#[test]
fn corrupt_demo_files_are_refused_with_the_file_and_problem_named() {
    let dir = scratch("corrupt");
    let path = demo(&dir);
    let bytes = std::fs::read(&path).unwrap();
    let cases: [(&str, Vec<u8>, &str); 4] = [
        ("truncated.demo", bytes[..bytes.len() / 2].to_vec(), "truncated"),
        (
            "flipped.demo",
            {
                let mut b = bytes.clone();
                let i = b.len() - 100;
                b[i] ^= 4;
                b
            },
            "checksum",
        ),
        (
            "version.demo",
            {
                let mut b = bytes.clone();
                b[8] = 9;
                b
            },
            "version 9",
        ),
        ("foreign.demo", b"PK\x03\x04 definitely not a demo".to_vec(), "magic"),
    ];
    for (name, content, expected) in cases {
        let p = dir.join(name);
        std::fs::write(&p, content).unwrap();
        let o = mag(&["inspect", p.to_str().unwrap()]);
        let t = text(&o);
        assert!(!o.status.success(), "{name} was accepted");
        assert!(t.contains(name) && t.contains(expected), "{name}: {t}");
        assert!(!t.contains("panicked"), "{t}");
    }
}

#[test]
fn eval_reports_the_paper_metrics_as_json_and_figures() {
    let dir = scratch("eval");
    let json = dir.join("eval.json");
    let plots = dir.join("plots");
    let o = mag(&[
        "eval",
        "--scene",
        "scene3",
        "--policy",
        "expert",
        "--episodes",
        "2",
        "--steps",
        "300",
        "--seed",
        "1",
        "--json",
        json.to_str().unwrap(),
        "--plot",
        plots.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["scene"], "scene3");
    assert_eq!(v["episodes"], 2);
    assert_eq!(v["pooled"]["steps"], 600);
    for key in ["mean_distance", "var_distance", "collisions", "within_epsilon", "capture_rate"] {
        assert!(v["pooled"][key].is_number(), "{key}");
    }
    assert_eq!(v["per_episode"].as_array().unwrap().len(), 2);
    for f in ["x.png", "y.png", "distance.png", "path.png"] {
        let bytes = std::fs::read(plots.join(f)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{f}");
    }
}

#[test]
fn bad_arguments_and_configs_are_clear_errors() {
    let dir = scratch("bad");
    let o = mag(&["eval", "--scene", "scene9"]);
    assert!(!o.status.success() && text(&o).contains("unknown scene 'scene9'"), "{}", text(&o));
    let o = mag(&["eval", "--episodes", "0"]);
    assert!(!o.status.success() && text(&o).contains("--episodes"), "{}", text(&o));
    let o = mag(&["eval", "--policy", "nonsense"]);
    assert!(!o.status.success() && text(&o).contains("nonsense"), "{}", text(&o));
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "kind = \"auv\"\n[vehicle]\nmass = -3.0\n").unwrap();
    let o = mag(&["eval", "--scene", bad.to_str().unwrap()]);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("bad.toml") && t.contains("vehicle.mass"), "{t}");
    let o = mag(&["demo", "--scene", "pendulum", "--out", dir.join("p.demo").to_str().unwrap()]);
    assert!(!o.status.success() && text(&o).contains("AUV scene"), "{}", text(&o));
    assert!(!text(&o).contains("panicked"));
}

#[test]
fn scene_prints_a_resolved_config_that_loads_back() {
    let dir = scratch("scene");
    let o = mag(&["scene", "scene2"]);
    assert!(o.status.success());
    let path = dir.join("s2.toml");
    std::fs::write(&path, &o.stdout).unwrap();
    let back = mag_sim::scene::Scene::load(path.to_str().unwrap()).unwrap();
    assert_eq!(back, mag_sim::scene::Scene::load("scene2").unwrap());
}

#[test]
fn eval_takes_a_policy_file_and_refuses_one_of_another_shape() {
    use mag_protocol::floats::Floats;
    use mag_protocol::snapshot::{Activation, Head, PolicySnapshot};
    let dir = scratch("policy");
    let make = |obs_dim: u32| {
        let mut s = PolicySnapshot {
            version: 1,
            obs_dim,
            act_dim: 2,
            hidden: vec![8],
            activation: Activation::Tanh,
            memory: None,
            head: Head::Gaussian,
            obs_mean: Floats(vec![0.0; obs_dim as usize]),
            obs_std: Floats(vec![1.0; obs_dim as usize]),
            obs_clip: 5.0,
            weights: Floats::default(),
            log_std: Floats(vec![0.0; 2]),
        };
        s.weights = Floats((0..s.parameter_count()).map(|i| ((i as f32) * 0.7).sin() * 0.2).collect());
        s
    };
    let good = dir.join("good.mag");
    make(mag_protocol::spaces::AUV_OBS_DIM as u32).save(&good).unwrap();
    let o = mag(&["eval", "--policy", good.to_str().unwrap(), "--episodes", "1", "--steps", "100"]);
    assert!(o.status.success() && text(&o).contains("policy good.mag"), "{}", text(&o));
    let bad = dir.join("bad.mag");
    make(5).save(&bad).unwrap();
    let o = mag(&["eval", "--policy", bad.to_str().unwrap(), "--episodes", "1", "--steps", "10"]);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("bad.mag") && t.contains("5 observations"), "{t}");
}

/// A small PPO run on the pendulum that checkpoints after every 512-step update: `steps` env
/// steps, two hidden layers of `width`.
fn pendulum_ppo(dir: &Path, steps: u64, width: u32) -> PathBuf {
    let cfg = dir.join("ppo.toml");
    let text = format!(
        "algorithm = \"ppo\"\nscene = \"pendulum\"\nsteps = {steps}\nenvs = 2\ncheckpoint_every = 1\n\
         [ppo]\nbuffer_size = 512\nbatch_size = 64\nepochs = 4\n[ppo.policy]\nhidden = [{width}, {width}]\n\
         [ppo.critic]\nhidden = [{width}, {width}]\n"
    );
    std::fs::write(&cfg, text).unwrap();
    cfg
}

/// `mag learn` killed with SIGKILL as a real process, then started again on its folder, ends
/// with the same policy bytes as a run never interrupted (exact resume through the checkpoint).
#[test]
fn mag_learn_killed_and_resumed_ends_with_the_weights_of_an_uninterrupted_run() {
    use std::time::{Duration, Instant};
    let dir = scratch("kill-learn");
    let cfg = pendulum_ppo(&dir, 30_000, 32);
    let learn = |out: &Path| {
        Command::new(env!("CARGO_BIN_EXE_mag"))
            .args(["learn", "--config", cfg.to_str().unwrap(), "--eval-episodes", "0", "--out"])
            .arg(out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let straight = dir.join("straight");
    assert!(learn(&straight).wait().unwrap().success());

    let killed = dir.join("killed");
    let mut child = learn(&killed);
    // Killed once a few checkpoints are on disk, mid-way through the run.
    let t = Instant::now();
    let saved = |d: &Path| std::fs::read_dir(d.join("checkpoints")).map_or(0, |e| e.count());
    while saved(&killed) < 2
        || std::fs::read_to_string(killed.join("metrics.csv")).map_or(0, |m| m.lines().count()) < 8
    {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be killed");
        assert!(t.elapsed() < Duration::from_secs(120), "no checkpoints after {:?}", t.elapsed());
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!killed.join("summary.json").exists(), "killed before the end");
    assert!(learn(&killed).wait().unwrap().success());
    let policy = |d: &Path| std::fs::read(d.join("policy.magpol")).unwrap();
    assert_eq!(policy(&killed), policy(&straight), "the resumed run's policy differs");
}

/// A checkpoint save that fails (EIO from fsync, ENOSPC from write, both injected with strace
/// on the one checkpoint file's temporary) or is killed mid-way (SIGKILL at its fsync) ends
/// `mag learn` with the file and the error named, never as success; the previous checkpoint
/// stays, no temporary is left behind by an error, and a restart resumes from it to the
/// weights of a run never disturbed.
#[test]
fn a_checkpoint_save_that_fails_or_is_killed_leaves_the_previous_one_to_resume_from() {
    if !common::capable("strace", common::runs("strace", &["-V"])) {
        return;
    }
    let dir = scratch("ckpt-faults");
    let cfg = pendulum_ppo(&dir, 4096, 16);
    let learn = ["learn", "--config", cfg.to_str().unwrap(), "--eval-episodes", "0", "--out"];
    let straight = dir.join("straight");
    let o = Command::new(env!("CARGO_BIN_EXE_mag")).args(learn).arg(&straight).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let policy = |d: &Path| std::fs::read(d.join("policy.magpol")).unwrap();
    for (fault, syscall, inject, says) in [
        ("eio", "fsync", "error=EIO", Some("Input/output error")),
        ("enospc", "write", "error=ENOSPC", Some("No space left on device")),
        ("kill", "fsync", "signal=SIGKILL", None),
    ] {
        let out = dir.join(fault);
        let ckpts = out.join("checkpoints");
        let tmp = ckpts.join("ppo-0000000003.ckpt.tmp");
        let o = Command::new("strace")
            .args(["-f", "-qq", "-o", "/dev/null", "-P", tmp.to_str().unwrap()])
            .args(["-e", &format!("trace={syscall}"), "-e", &format!("inject={syscall}:{inject}")])
            .arg(env!("CARGO_BIN_EXE_mag"))
            .args(learn)
            .arg(&out)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{fault}: a failed save ended as success:\n{}", text(&o));
        if let Some(says) = says {
            let t = text(&o);
            assert!(t.contains("ppo-0000000003.ckpt") && t.contains(says), "{fault}: {t}");
            assert!(!tmp.exists(), "{fault}: the temporary was left behind");
        }
        assert!(!out.join("summary.json").exists(), "{fault}");
        let mut saved: Vec<_> = std::fs::read_dir(&ckpts)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".ckpt"))
            .collect();
        saved.sort();
        assert_eq!(saved.last().map(String::as_str), Some("ppo-0000000002.ckpt"), "{fault}: {saved:?}");
        let o = Command::new(env!("CARGO_BIN_EXE_mag")).args(learn).arg(&out).output().unwrap();
        let t = text(&o);
        assert!(o.status.success(), "{fault}: {t}");
        assert!(t.contains("resumes from") && t.contains("ppo-0000000002.ckpt"), "{fault}: {t}");
        assert_eq!(policy(&out), policy(&straight), "{fault}: the resumed run's policy differs");
    }
}

/// Every (package, features) of one resolution of `cargo tree`; a package built for the host
/// and for the target can appear twice. `-e` selects the edges.
fn resolved_features(select: &[&str], edges: &str) -> std::collections::BTreeSet<String> {
    let o = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["tree", "--offline", "--prefix", "none", "-f", "{p} [{f}]", "-e", edges])
        .args(select)
        .output()
        .expect("cargo runs");
    assert!(o.status.success(), "cargo tree: {}", text(&o));
    String::from_utf8_lossy(&o.stdout).lines().map(|l| l.trim_end_matches(" (*)").to_owned()).collect()
}

/// README's run command builds the root package; its test command, the workspace with the
/// dev-dependencies. Were a crate of the first resolved with other features in the second, the
/// test command would compile it and everything above it again (`workspace-hack/Cargo.toml`).
#[test]
fn the_run_build_and_the_test_build_resolve_the_same_features() {
    let run = resolved_features(&["-p", "mag"], "normal,build");
    let test = resolved_features(&["--workspace"], "normal,build,dev");
    let differ: Vec<&String> = run.difference(&test).filter(|l| !l.is_empty()).collect();
    let also: Vec<&String> =
        test.iter().filter(|t| differ.iter().any(|d| d.split(" [").next() == t.split(" [").next())).collect();
    assert!(
        differ.is_empty(),
        "resolved otherwise by the test build (list the features in workspace-hack/Cargo.toml):\n{differ:#?}\ntest build: {also:#?}"
    );
}

/// `--set` reaches the run folder's `config.toml`, `mag config show` prints what `--set` makes,
/// and `mag eval --run` tests the run's policy in the run's scene.
#[test]
fn set_overrides_are_recorded_shown_and_a_run_folder_is_evaluated_in_its_scene() {
    let dir = scratch("set");
    let out = dir.join("run");
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/ppo-scene1.toml");
    let o = mag(&[
        "learn",
        "--config",
        cfg,
        "--steps",
        "256",
        "--set",
        "ppo.buffer_size=128",
        "--set",
        "ppo.policy.hidden=[16, 8]",
        "--set",
        "scene=scene3",
        "--eval-episodes",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let recorded: toml::Table =
        toml::from_str(&std::fs::read_to_string(out.join("config.toml")).unwrap()).unwrap();
    assert_eq!(recorded["scene"].as_str(), Some("scene3"));
    assert_eq!(recorded["ppo"]["buffer_size"].as_integer(), Some(128));
    assert_eq!(recorded["ppo"]["policy"]["hidden"].as_array().map(Vec::len), Some(2));
    let shown = mag(&["config", "show", "--config", cfg, "--set", "ppo.buffer_size=128"]);
    assert!(shown.status.success(), "{}", text(&shown));
    let shown = String::from_utf8_lossy(&shown.stdout).into_owned();
    assert!(
        shown.contains("buffer_size = 128") && shown.contains("# Env steps collected per update"),
        "{shown}"
    );
    let typo = mag(&[
        "learn",
        "--config",
        cfg,
        "--set",
        "ppo.bufer_size=128",
        "--out",
        dir.join("typo").to_str().unwrap(),
    ]);
    assert!(!typo.status.success() && text(&typo).contains("ppo.bufer_size"), "{}", text(&typo));
    assert!(!dir.join("typo").exists(), "a refused config starts no run");

    let json = dir.join("eval.json");
    let e = mag(&[
        "eval",
        "--run",
        out.to_str().unwrap(),
        "--episodes",
        "1",
        "--steps",
        "50",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(e.status.success(), "{}", text(&e));
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["scene"], "scene3");
    assert!(report["policy"].as_str().unwrap().ends_with("policy.magpol"), "{}", report["policy"]);
    let none = mag(&["eval", "--run", dir.join("nothing").to_str().unwrap()]);
    assert!(!none.status.success() && text(&none).contains("nothing"), "{}", text(&none));
}

/// `[eval] every`: a run evaluates its policy on the cadence, keeps the best beside the last,
/// and its summary holds the best policy's final tests; a cadence without episodes is refused.
#[test]
fn a_run_with_periodic_evaluations_keeps_and_tests_its_best_policy() {
    let dir = scratch("best");
    let out = dir.join("run");
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/ppo-scene1.toml");
    let learn = |extra: &[&str], out: &Path| {
        let mut args = vec![
            "learn",
            "--config",
            cfg,
            "--steps",
            "1024",
            "--set",
            "ppo.buffer_size=256",
            "--set",
            "ppo.policy.hidden=[16, 8]",
            "--eval-episodes",
            "1",
            "--eval-steps",
            "200",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        mag(&args)
    };
    let o = learn(&["--set", "eval.every=2", "--set", "eval.episodes=1", "--set", "eval.steps=100"], &out);
    assert!(o.status.success(), "{}", text(&o));
    let rows = std::fs::read_to_string(out.join("validation.csv")).unwrap();
    let updates: Vec<&str> = rows.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(updates, ["2", "4"], "{rows}");
    assert!(out.join("policy-best.magpol").exists() && out.join("policy.magpol").exists());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let text_of = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let typed: mag::summary::RunSummary = serde_json::from_str(&text_of)
        .unwrap_or_else(|e| panic!("summary.json reads back (a NaN written as null included): {e}"));
    assert!(typed.best.is_some());
    let best = &summary["best"];
    assert!(["2", "4"].contains(&best["check"]["updates"].to_string().as_str()), "{best}");
    assert_eq!(best["evaluation"]["episodes"], 1, "{best}");
    assert_eq!(best["paper_style"]["episodes"], 10, "{best}");
    let e = mag(&[
        "eval",
        "--policy",
        out.join("policy-best.magpol").to_str().unwrap(),
        "--episodes",
        "1",
        "--steps",
        "20",
    ]);
    assert!(e.status.success(), "{}", text(&e));

    let bad = learn(&["--set", "eval.every=2", "--set", "eval.episodes=0"], &dir.join("bad"));
    assert!(!bad.status.success() && text(&bad).contains("eval"), "{}", text(&bad));
}

#[test]
fn export_refuses_a_missing_or_damaged_policy_file_naming_it() {
    let dir = scratch("export");
    let out = dir.join("p.onnx");
    let missing = dir.join("none.magpol");
    let o = mag(&["export", "--onnx", missing.to_str().unwrap(), out.to_str().unwrap()]);
    assert!(!o.status.success() && text(&o).contains("none.magpol"), "{}", text(&o));
    let damaged = dir.join("bad.magpol");
    std::fs::write(&damaged, b"MAGP not a policy").unwrap();
    let o = mag(&["export", "--onnx", damaged.to_str().unwrap(), out.to_str().unwrap()]);
    assert!(!o.status.success() && text(&o).contains("bad.magpol"), "{}", text(&o));
    assert!(!out.exists(), "nothing written for a bad policy");
}

/// `mag certs` gives each principal a folder with only its own secrets, the authority's key
/// apart; a `--secure` process given a folder that holds the authority's key (or another
/// principal's) refuses to start and names the file.
#[test]
fn a_secure_learner_given_a_folder_with_the_authoritys_key_refuses_to_start_naming_it() {
    let dir = scratch("certs-own");
    let certs = dir.join("certs");
    let o = mag(&["certs", "--out", certs.to_str().unwrap(), "--actors", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let names = |d: &Path| {
        let mut n: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        n.sort();
        n
    };
    assert_eq!(names(&certs.join("authority")), ["ca.key", "ca.pem"]);
    assert_eq!(
        names(&certs.join("actor-1")),
        ["actor-1.json5", "actor-1.key", "actor-1.password", "actor-1.pem", "ca.pem"]
    );
    assert_eq!(
        names(&certs.join("router")),
        ["ca.pem", "passwords", "router.json5", "router.key", "router.pem"]
    );
    assert!(!certs.join("actor").exists(), "--actors issues no shared actor identity");
    let learner = certs.join("learner");
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/ppo-scene1.toml");
    let start = |folder: &Path| {
        mag(&[
            "learner",
            "--config",
            config,
            "--out",
            dir.join("run").to_str().unwrap(),
            "--connect",
            "quic/127.0.0.1:9",
            "--secure",
            folder.to_str().unwrap(),
        ])
    };
    for (stolen, what) in [
        ("authority/ca.key", "ca.key, the authority's key"),
        ("actor-0/actor-0.key", "actor-0.key, another principal's secret"),
    ] {
        let file = std::path::Path::new(stolen).file_name().unwrap();
        std::fs::copy(certs.join(stolen), learner.join(file)).unwrap();
        let o = start(&learner);
        assert!(!o.status.success(), "{}", text(&o));
        assert!(text(&o).contains(&format!("holds {what}")), "{}", text(&o));
        std::fs::remove_file(learner.join(file)).unwrap();
    }
}
