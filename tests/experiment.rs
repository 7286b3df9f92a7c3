//! `mag experiment`: the quick suite writes the whole report with its figures, a second
//! invocation redoes only the runs that are not finished (recording demonstrations only for
//! them), and results from another scene are refused.

use std::path::PathBuf;
use std::process::{Command, Output};

fn mag(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mag")).args(args).output().expect("mag runs")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mag-experiment-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn the_quick_suite_writes_the_report_and_resumes_without_redoing_runs() {
    let out = scratch("quick");
    let o = out.to_str().unwrap();
    let first = mag(&["experiment", "--suite", "quick", "--seeds", "1", "--memory", "--out", o]);
    assert!(first.status.success(), "{}", text(&first));
    // 3 expert tests, 3 demonstration recordings (one per scene), 12 long runs, 6 short runs, 3
    // long runs of MAG with memory (`--memory`).
    assert!(text(&first).contains("27 jobs, 0 already done, 27 to run"), "{}", text(&first));
    // GAIL and MAG at both lengths learn from the one recording of their scene and seed.
    for scene in ["scene1", "scene2", "scene3"] {
        assert!(out.join(format!("demos/{scene}-seed1.magdemo")).exists(), "{scene}");
    }
    for run in std::fs::read_dir(out.join("runs")).unwrap() {
        let run = run.unwrap().path();
        assert!(!run.join("expert.magdemo").exists(), "{} recorded its own demonstrations", run.display());
    }
    let cfg = std::fs::read_to_string(out.join("runs/gail-scene2-2k-seed1/config.toml")).unwrap();
    assert!(cfg.contains("demos/scene2-seed1.magdemo"), "{cfg}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for part in [
        "## Table 1",
        "## Table 2",
        "## Table 3",
        "## Table 4",
        "Paper, Table 1",
        "Paper, Table 2",
        "Paper, Table 3",
        "Paper, Table 4",
        "| Expert |",
        "## Which of the paper's claims held here",
        "## Memory: MAG with the paper's LSTM",
        "| | MAG | MAG with memory | Expert |",
        "## Departures from the paper",
        "## Sample efficiency",
        "This report was written at commit",
        "--suite quick --seeds 1 --memory",
    ] {
        assert!(report.contains(part), "report.md lacks {part:?}:\n{report}");
    }
    let claims: Vec<&str> = report
        .lines()
        .skip_while(|l| !l.starts_with("## Which of the paper's claims"))
        .skip(1)
        .take_while(|l| !l.starts_with("## "))
        .filter(|l| l.starts_with("- "))
        .collect();
    assert!(!claims.is_empty(), "{report}");
    for c in &claims {
        let verdict = ["held", "did not hold", "not separated"].iter().any(|v| c.contains(v));
        assert!(c.contains(" [") && verdict, "no interval or verdict: {c}");
    }
    let figures: Vec<&str> =
        report.lines().filter_map(|l| l.strip_prefix("![")).filter_map(|l| l.split("](").nth(1)).collect();
    assert!(figures.len() >= 15, "{figures:?}");
    for f in figures {
        let path = out.join(f.trim_end_matches(')'));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(bytes.starts_with(b"\x89PNG"), "{} is not a PNG", path.display());
    }

    // Nothing is redone; a run whose summary is gone is redone alone, and lost demonstrations
    // are recorded again before the run that reads them.
    std::fs::remove_file(out.join("runs/mag-scene1-6k-seed1/summary.json")).unwrap();
    std::fs::remove_file(out.join("demos/scene1-seed1.magdemo")).unwrap();
    let second = mag(&["experiment", "--suite", "quick", "--seeds", "1", "--memory", "--out", o]);
    assert!(second.status.success(), "{}", text(&second));
    assert!(text(&second).contains("27 jobs, 25 already done, 2 to run"), "{}", text(&second));
    assert!(text(&second).contains("[  1/2] demonstrations scene1 seed 1"), "{}", text(&second));
    assert!(text(&second).contains("MAG scene1 6k seed 1"), "{}", text(&second));
    assert!(out.join("runs/mag-scene1-6k-seed1/summary.json").exists());

    // A finished suite without its demonstrations (as committed) records none and runs nothing.
    std::fs::remove_dir_all(out.join("demos")).unwrap();
    let finished = mag(&["experiment", "--suite", "quick", "--seeds", "1", "--memory", "--out", o]);
    assert!(finished.status.success(), "{}", text(&finished));
    assert!(text(&finished).contains("27 jobs, 27 already done, 0 to run"), "{}", text(&finished));
    assert!(!out.join("demos").exists());

    // Results made in another scene are refused, not mixed in, and nothing is removed.
    let changed = out.join("scene1-wider.toml");
    let scene1 =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/scene1.toml")).unwrap();
    std::fs::write(&changed, format!("{scene1}\n[expert]\nobstacle_clearance = 1.5\n")).unwrap();
    let c = changed.to_str().unwrap();
    let third = mag(&[
        "experiment",
        "--suite",
        "quick",
        "--seeds",
        "1",
        "--out",
        o,
        "--scene",
        c,
        "--scene",
        "scene2",
    ]);
    assert!(!third.status.success(), "{}", text(&third));
    assert!(
        text(&third).contains("expert scene1 seed 1") && text(&third).contains("hash"),
        "{}",
        text(&third)
    );
    assert!(out.join("runs/mag-scene1-6k-seed1/summary.json").exists());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_suite_arguments_are_clear_errors() {
    let out = scratch("bad");
    let o = out.to_str().unwrap();
    let e = mag(&["experiment", "--suite", "quick", "--seeds", "0", "--out", o]);
    assert!(!e.status.success() && text(&e).contains("--seeds"), "{}", text(&e));
    let e = mag(&["experiment", "--suite", "quick", "--scene", "no/such/scene.toml", "--out", o]);
    assert!(!e.status.success() && text(&e).contains("no/such/scene.toml"), "{}", text(&e));
    let e = mag(&["experiment", "--suite", "quick", "--scene", "scene1", "--scene", "scene1", "--out", o]);
    assert!(!e.status.success() && text(&e).contains("already in the suite"), "{}", text(&e));
    let e = mag(&["experiment", "--suite", "quick", "--scene", "pendulum", "--out", o]);
    assert!(!e.status.success() && text(&e).contains("AUV scenes"), "{}", text(&e));
    let _ = std::fs::remove_dir_all(&out);
}

/// `mag experiment --grid`: every combination of the listed values over the seeds, a row per
/// run and per combination, finished runs not redone, and a changed grid refused.
#[test]
fn a_grid_trains_every_combination_and_seed_and_resumes() {
    let out = scratch("grid");
    std::fs::create_dir_all(&out).unwrap();
    let grid = out.join("lr.toml");
    let write = |lrs: &str| {
        let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/ppo-pendulum.toml");
        let text = format!(
            "config = \"{cfg}\"\nseeds = [1, 2]\neval_episodes = 1\n[values]\n\"ppo.learning_rate\" = {lrs}\n\"ppo.epochs\" = [1]\n"
        );
        std::fs::write(&grid, text).unwrap();
    };
    write("[1e-3, 3e-4]");
    let args = [
        "experiment",
        "--grid",
        grid.to_str().unwrap(),
        "--set",
        "steps=512",
        "--set",
        "ppo.buffer_size=256",
        "--out",
        out.to_str().unwrap(),
    ];
    let first = mag(&args);
    assert!(first.status.success(), "{}", text(&first));
    assert!(text(&first).contains("4 runs, 4 to train"), "{}", text(&first));
    let csv = std::fs::read_to_string(out.join("grid.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .starts_with("combination,ppo.epochs,ppo.learning_rate,seed,training_return"),
        "{csv}"
    );
    let md = std::fs::read_to_string(out.join("grid.md")).unwrap();
    assert_eq!(
        md.lines().filter(|l| l.starts_with("| 1 | 0.001") || l.starts_with("| 1 | 0.0003")).count(),
        2,
        "{md}"
    );
    assert!(!md.contains("Sample efficiency"), "Pendulum's episodes cannot end in a capture: {md}");
    // What made it: the invocation that trained (its command and commit), and the commit now.
    let made_by = |md: &str| md.lines().filter(|l| l.starts_with("- `") && l.contains("--grid")).count();
    assert_eq!(made_by(&md), 1, "{md}");
    assert!(md.contains(" at commit ") && md.contains("This report was written at commit"), "{md}");
    let recorded = std::fs::read_to_string(out.join("runs/001-seed2/config.toml")).unwrap();
    assert!(recorded.contains("learning_rate = 0.0003") && recorded.contains("steps = 512"), "{recorded}");
    let again = mag(&args);
    assert!(again.status.success() && text(&again).contains("4 runs, 0 to train"), "{}", text(&again));
    let md = std::fs::read_to_string(out.join("grid.md")).unwrap();
    assert_eq!(made_by(&md), 1, "a resumption that trained nothing is no invocation: {md}");
    write("[1e-2, 3e-4]");
    let changed = mag(&args);
    assert!(!changed.status.success() && text(&changed).contains("000-seed1"), "{}", text(&changed));
    let bad = mag(&[
        "experiment",
        "--grid",
        grid.to_str().unwrap(),
        "--set",
        "ppo.epoch=1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!bad.status.success() && text(&bad).contains("ppo.epoch"), "{}", text(&bad));
}
