//! `mag experiment`: the quick suite writes the whole report with its figures, and a second
//! invocation redoes only the runs that are not finished.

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
    let first = mag(&["experiment", "--suite", "quick", "--seeds", "1", "--out", o]);
    assert!(first.status.success(), "{}", text(&first));
    // 3 expert tests, 12 long runs, 6 short runs.
    assert!(text(&first).contains("21 jobs, 0 already done, 21 to run"), "{}", text(&first));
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
        "## Departures from the paper",
    ] {
        assert!(report.contains(part), "report.md lacks {part:?}:\n{report}");
    }
    let figures: Vec<&str> =
        report.lines().filter_map(|l| l.strip_prefix("![")).filter_map(|l| l.split("](").nth(1)).collect();
    assert!(figures.len() >= 15, "{figures:?}");
    for f in figures {
        let path = out.join(f.trim_end_matches(')'));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(bytes.starts_with(b"\x89PNG"), "{} is not a PNG", path.display());
    }

    // Nothing is redone; a run whose summary is gone is redone alone.
    std::fs::remove_file(out.join("runs/mag-scene1-6k-seed1/summary.json")).unwrap();
    let second = mag(&["experiment", "--suite", "quick", "--seeds", "1", "--out", o]);
    assert!(second.status.success(), "{}", text(&second));
    assert!(text(&second).contains("21 jobs, 20 already done, 1 to run"), "{}", text(&second));
    assert!(text(&second).contains("MAG scene1 6k seed 1"), "{}", text(&second));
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
