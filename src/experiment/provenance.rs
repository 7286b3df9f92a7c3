//! What made a report: every invocation of the suite that ran jobs, with its wall time, its
//! command line and the commit of the source tree the binary was built from (marked `-dirty`
//! when that tree held uncommitted changes), kept in `invocations.json` across resumptions.

use std::path::Path;
use std::process::Command;

use anyhow::Context;
use serde::{Deserialize, Serialize};

const FILE: &str = "invocations.json";
/// What reports made before the commit was recorded kept: wall times only.
const OLD_TIMING: &str = "timing.json";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Invocation {
    /// Wall-clock seconds it spent running jobs.
    pub seconds: f64,
    /// `git rev-parse --short=12 HEAD` of the source tree, `-dirty` with uncommitted changes.
    pub commit: String,
    pub command: String,
}

/// The commit of the source tree this binary was built from, as it was at the first call (the
/// commands call it when they start, so that edits made while they run are not taken for theirs).
pub fn source_commit() -> String {
    static COMMIT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    COMMIT.get_or_init(ask_git).clone()
}

fn ask_git() -> String {
    let dir = env!("CARGO_MANIFEST_DIR");
    let git = |args: &[&str]| {
        Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(head) => {
            let dirty =
                git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{head}-dirty") } else { head }
        }
        None => "unknown (not built from a git checkout)".into(),
    }
}

/// The invocations recorded in `out`, with this one appended when it ran jobs (`ran`: its wall
/// time in seconds); written back.
pub fn record(out: &Path, ran: Option<f64>) -> anyhow::Result<Vec<Invocation>> {
    let path = out.join(FILE);
    let mut all: Vec<Invocation> = match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).with_context(|| format!("reading {}", path.display()))?,
        Err(_) => old_timing(out),
    };
    if let Some(seconds) = ran {
        let command: Vec<String> = std::env::args().collect();
        all.push(Invocation { seconds, commit: source_commit(), command: command.join(" ") });
    }
    std::fs::write(&path, serde_json::to_string_pretty(&all)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(all)
}

/// The "made by" lines of a report: the wall time summed over `invocations`, each invocation's
/// command, commit and time, and the commit that writes the report now.
pub fn made_by(invocations: &[Invocation]) -> String {
    let written = format!("This report was written at commit {}.\n", source_commit());
    if invocations.is_empty() {
        return format!(
            "No invocation that ran its jobs was recorded (they came before `{FILE}`).\n\n{written}"
        );
    }
    let total = invocations.iter().fold(0.0, |t, i| t + i.seconds);
    let mut text = format!(
        "Wall-clock time: {:.0} s ({:.1} min) over {} invocation(s), on {} cores. Made by:\n\n",
        total,
        total / 60.0,
        invocations.len(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    for i in invocations {
        text.push_str(&format!("- `{}` at commit {}, {:.0} s\n", i.command, i.commit, i.seconds));
    }
    text.push('\n');
    text.push_str(&written);
    text
}

fn old_timing(out: &Path) -> Vec<Invocation> {
    let times: Vec<f64> = std::fs::read_to_string(out.join(OLD_TIMING))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    times
        .into_iter()
        .map(|seconds| Invocation { seconds, commit: "not recorded".into(), command: String::new() })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invocations_accumulate_and_old_timings_are_kept() {
        let dir = std::env::temp_dir().join(format!("mag-provenance-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(OLD_TIMING), "[12.5]").unwrap();
        let first = record(&dir, Some(30.0)).unwrap();
        assert_eq!(first.len(), 2);
        assert_eq!((first[0].seconds, first[0].commit.as_str()), (12.5, "not recorded"));
        assert!(!first[1].commit.is_empty() && first[1].seconds == 30.0);
        assert_eq!(record(&dir, None).unwrap(), first, "a resumption that ran nothing adds nothing");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_report_without_recorded_invocations_says_so_and_names_its_writer() {
        let none = made_by(&[]);
        assert!(none.starts_with("No invocation") && none.contains(&source_commit()), "{none}");
        let one = made_by(&[Invocation { seconds: 90.0, commit: "abc".into(), command: "mag x".into() }]);
        assert!(
            one.contains("90 s (1.5 min) over 1 invocation(s)") && one.contains("`mag x` at commit abc"),
            "{one}"
        );
    }
}
