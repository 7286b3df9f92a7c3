//! The distributed runtime end to end, with real processes on loopback: `mag train` finishes
//! and its books balance; a killed actor or learner is started again and the run completes;
//! garbage on the trajectory key is dropped and counted. And across hosts: the router
//! setup of docs/distributed.md on three network namespaces.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mag::summary::{RunSummary, RuntimeReport};
use mag_actor::service::ActorReport;
use mag_learner::trainer::TrainingSummary;
use mag_protocol::books::{Accounting, BooksReport, Counts};
use mag_protocol::secure::Principal;
use mag_sim::eval::EvalReport;
use serde::de::DeserializeOwned;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mag-rt-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A MAG run config for tests: the paper's MAG settings, checkpoints every 2 updates.
fn config(dir: &Path, steps: u64) -> PathBuf {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/mag-scene1.toml"))
        .unwrap()
        .replace("steps = 100000", &format!("steps = {steps}"))
        .replace("demo_episodes = 40", "demo_episodes = 4\ncheckpoint_every = 2");
    assert!(text.contains("checkpoint_every = 2"), "the shipped MAG config changed its demo_episodes line");
    let path = dir.join("mag-test.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn train(cfg: &Path, out: &Path, actors: u32, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_mag"))
        .args(["train", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--actors", &actors.to_string(), "--eval-episodes", "1", "--eval-steps", "200"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("mag train starts")
}

/// `mag learn` of `cfg` into `out`, with the short evaluation of [`train`].
fn learn(cfg: &Path, out: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_mag"))
        .args(["learn", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--eval-episodes", "1", "--eval-steps", "200"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn finish(child: Child, limit: Duration) -> String {
    let t = Instant::now();
    let pid = child.id();
    let waiter = std::thread::spawn(move || child.wait_with_output().unwrap());
    while !waiter.is_finished() {
        if t.elapsed() > limit {
            kill(pid as i32);
            panic!("mag train did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = waiter.join().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "mag train failed:\n{text}");
    text
}

/// A loopback port free now, for a run's `--port`.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// SIGKILL to a process this test started.
fn kill(pid: i32) {
    signal(pid, nix::sys::signal::Signal::SIGKILL);
}

/// A signal to a process this test started.
fn signal(pid: i32, sig: nix::sys::signal::Signal) {
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), sig);
}

/// Resident memory of a process, in MiB (0 once it has gone).
fn rss_mib(pid: i32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let kb = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .unwrap_or(0.0);
    kb / 1024.0
}

/// A JSON file a process wrote (summaries, books, actor reports) as its type; its path in the
/// panic if it cannot be read.
fn json<T: DeserializeOwned>(path: &Path) -> T {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn summary(out: &Path) -> RunSummary {
    json(&out.join("summary.json"))
}

/// What the processes of a `mag train` run did.
fn runtime(s: &RunSummary) -> &RuntimeReport {
    s.runtime.as_ref().unwrap_or_else(|| panic!("not a mag train summary: {s:#?}"))
}

/// The pid of the process whose command line has all of `parts`.
fn find_process(parts: &[&str]) -> Option<i32> {
    for entry in std::fs::read_dir("/proc").ok()? {
        let entry = entry.ok()?;
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else { continue };
        let Ok(cmd) = std::fs::read(entry.path().join("cmdline")) else { continue };
        let args: Vec<String> =
            cmd.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        if parts.iter().all(|p| args.iter().any(|a| a == p)) {
            return Some(pid);
        }
    }
    None
}

/// Waits until the run's metrics.csv has at least `rows` data rows.
fn wait_for_updates(out: &Path, rows: usize, limit: Duration) {
    let t = Instant::now();
    loop {
        let n = std::fs::read_to_string(out.join("metrics.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0);
        if n >= rows {
            return;
        }
        assert!(t.elapsed() < limit, "only {n} updates after {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `mag train` of the test MAG config for `steps` with `actors` actors, as run `run` in a scratch
/// folder of that name, once it has made `updates` updates. Returns the run folder and the child.
fn train_until(run: &str, steps: u64, actors: u32, extra: &[&str], updates: usize) -> (PathBuf, Child) {
    let dir = scratch(run);
    let cfg = config(&dir, steps);
    let out = dir.join("run");
    let child = train(&cfg, &out, actors, &[&["--run", run][..], extra].concat());
    wait_for_updates(&out, updates, Duration::from_secs(120));
    (out, child)
}

/// `books`: the learner's accounting (`accounting.json`, or `accounting` in a run's summary).
fn assert_balanced(books: &BooksReport) {
    assert!(books.balanced, "books do not balance: {books:#?}");
    assert!(books.accounting.consumed.steps > 0, "{books:#?}");
}

/// Each actor report (its own count of what it published) equals what the books say that
/// actor's incarnation published.
fn assert_reports_agree(books: &BooksReport, reports: &[ActorReport]) {
    for r in reports {
        let booked = books.accounting.published_by_actor.get(&r.id).and_then(|b| b.get(&r.incarnation));
        let theirs = (r.published_chunks, r.published_steps, r.published_episodes);
        assert_eq!(
            booked.map(|b| (b.chunks, b.steps, b.episodes)),
            Some(theirs),
            "actor {r:#?} against the books {books:#?}"
        );
    }
}

/// Nothing was lost in transit (`lost` counts gaps, heads and tails).
fn assert_nothing_lost(books: &BooksReport) {
    assert_eq!(books.accounting.lost.chunks, 0, "{books:#?}");
}

#[test]
fn mag_train_with_four_actors_finishes_with_a_growing_policy_and_balanced_books() {
    let dir = scratch("four");
    let cfg = config(&dir, 20_000);
    let out = dir.join("run");
    let log = finish(train(&cfg, &out, 4, &[]), Duration::from_secs(180));
    let s = summary(&out);
    assert!(s.training.env_steps >= 20_000, "{s:#?}");
    assert!(s.training.finished);
    // 2048-step buffers: at least 9 updates for 20 000 steps, one policy version each.
    assert!(s.training.policy_version >= 9, "{s:#?}");
    assert!(s.tracking().is_some(), "{s:#?}");
    let rt = runtime(&s);
    assert_balanced(&rt.accounting);
    assert_nothing_lost(&rt.accounting);
    // Every actor's own count of what it published equals what the learner booked for it.
    let reports: Vec<ActorReport> =
        (0..4).map(|i| json(&out.join(format!("actors/actor-{i}.json")))).collect();
    assert_reports_agree(&rt.accounting, &reports);
    assert_eq!(rt.actor_reports.compared, 4, "{log}");
    let books = &rt.accounting.accounting;
    assert_eq!(books.streams_ended, books.streams, "every stream sent its last ledger: {books:#?}");
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert!(csv.lines().next().unwrap().contains("approx_kl") && csv.contains("gail_reward_mean"));
}

/// One column of a metrics file, as numbers.
fn column(path: &Path, name: &str) -> Vec<u64> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let k = lines.next().unwrap().split(',').position(|h| h == name).expect("the column is there");
    lines.map(|l| l.split(',').nth(k).unwrap().parse().unwrap()).collect()
}

/// The first line of a metrics file.
fn header(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines().next().unwrap_or_default().to_owned()
}

/// The checkpoint files a run kept, by name (the name holds the update count).
fn checkpoints(out: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(out.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn mag_learn_and_mag_train_write_the_same_metrics_as_csv_and_tensorboard_and_checkpoint_at_the_same_versions()
{
    let dir = scratch("both-ways");
    let cfg = config(&dir, 10_000);
    let learned = dir.join("learn");
    learn(&cfg, &learned);
    let trained = dir.join("train");
    finish(train(&cfg, &trained, 8, &[]), Duration::from_secs(180));
    for file in ["metrics.csv", "disc-metrics.csv"] {
        assert_eq!(header(&learned.join(file)), header(&trained.join(file)), "{file}");
    }
    assert!(header(&trained.join("metrics.csv")).contains("episodic_return,capture_rate,sps"));
    // 10 000 steps in 2048-step buffers: 4 updates both ways, checkpoints after 2 and 4.
    let versions = column(&learned.join("metrics.csv"), "policy_version");
    assert_eq!(versions, vec![1, 2, 3, 4]);
    assert_eq!(column(&trained.join("metrics.csv"), "policy_version"), versions);
    assert_eq!(checkpoints(&learned), checkpoints(&trained));
    assert_eq!(checkpoints(&learned), vec!["ppo-0000000002.ckpt", "ppo-0000000004.ckpt"]);
    assert_eq!(summary(&learned).training.updates, summary(&trained).training.updates);
    assert_tensorboard_matches_csv(&learned);
    assert_tensorboard_matches_csv(&trained);
}

#[test]
fn a_recurrent_mag_trains_in_process_and_distributed_and_its_policy_runs_in_mag_eval() {
    let dir = scratch("memory");
    let text = std::fs::read_to_string(config(&dir, 4096)).unwrap().replace("epochs = 20", "epochs = 3")
        + "\n[ppo.memory]\nsize = 256\nsequence_length = 64\n";
    let cfg = dir.join("mag-memory.toml");
    std::fs::write(&cfg, text).unwrap();
    let learned = dir.join("learn");
    learn(&cfg, &learned);
    let trained = dir.join("train");
    finish(train(&cfg, &trained, 2, &[]), Duration::from_secs(240));
    let s = summary(&trained);
    assert!(s.training.finished, "{s:#?}");
    assert_eq!(column(&trained.join("metrics.csv"), "policy_version"), vec![1, 2]);
    // Every chunk carried the memory its stream had: none was refused for its shape.
    assert_balanced(&runtime(&s).accounting);
    assert_nothing_lost(&runtime(&s).accounting);
    let invalid = &runtime(&s).accounting.accounting.invalid;
    assert!(invalid.is_empty(), "chunks refused: {invalid:#?}");
    for out in [&learned, &trained] {
        let policy = out.join("policy.magpol");
        let snapshot = mag_protocol::snapshot::PolicySnapshot::load(&policy).unwrap();
        assert_eq!(snapshot.memory_size(), 256, "{}", policy.display());
        let o = Command::new(env!("CARGO_BIN_EXE_mag"))
            .args(["eval", "--policy", policy.to_str().unwrap(), "--episodes", "1", "--steps", "300"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let demo = out.join("by-policy.magdemo");
        let o = Command::new(env!("CARGO_BIN_EXE_mag"))
            .args([
                "demo",
                "--policy",
                policy.to_str().unwrap(),
                "--episodes",
                "1",
                "--out",
                demo.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success() && demo.exists(), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

/// The interpreter with the tests' Python packages (`tests/requirements.txt`): `MAG_PYTHON`
/// (`.ci/run` points it at its virtual environment) or `python3`.
fn python() -> Command {
    Command::new(std::env::var("MAG_PYTHON").unwrap_or_else(|_| "python3".into()))
}

/// Checks a run folder's TensorBoard files against its metrics CSVs with tensorboard's own
/// reader (`tests/python/check_tensorboard.py`).
fn assert_tensorboard_matches_csv(out: &Path) {
    let o = python()
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/check_tensorboard.py"))
        .arg(out)
        .output()
        .expect("python starts (set MAG_PYTHON to an interpreter with tests/requirements.txt)");
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "TensorBoard check of {}:\n{text}", out.display());
}

#[test]
fn a_killed_actor_is_restarted_with_current_weights_and_the_books_still_balance() {
    let run = "killactor";
    let (out, child) = train_until(run, 30_000, 3, &[], 3);
    let pid = find_process(&["actor", "--run", run, "1"]).expect("actor 1 is running");
    kill(pid); // a process this test started, through mag train
    finish(child, Duration::from_secs(240));
    let s = summary(&out);
    assert!(s.training.finished);
    assert!(runtime(&s).restarts.actors >= 1, "{s:#?}");
    assert_balanced(&runtime(&s).accounting);
    // The restarted actor fetched the current policy before acting: it did not start at 0.
    let log = std::fs::read_to_string(out.join("logs/actor-1.log")).unwrap();
    let versions: Vec<u64> = log
        .lines()
        .filter_map(|l| l.split("starts with policy version ").nth(1))
        .map(|v| v.trim().parse().unwrap())
        .collect();
    assert_eq!(versions.len(), 2, "{log}");
    assert!(versions[1] >= 3, "restarted with version {}", versions[1]);
}

#[test]
fn an_actor_frozen_past_its_lease_is_dropped_and_goes_on_as_a_new_incarnation() {
    use nix::sys::signal::Signal;
    let run = "lease";
    // Long enough that the two other actors cannot finish the run while this one is frozen
    // (40 000 steps once ended within the 15 s freeze, before the actor could hear of its lease).
    let (out, child) = train_until(run, 160_000, 3, &["--lease", "4"], 3);
    let pid = find_process(&["actor", "--run", run, "1"]).expect("actor 1 is running");
    signal(pid, Signal::SIGSTOP);
    // Well past the 4 s lease, whose clock stands still while the learner's ingest waits on an
    // update, and past Zenoh's own 10 s transport lease: the notice sent at expiry is lost with
    // the connection, and the one sent again at the actor's next chunk tells it.
    std::thread::sleep(Duration::from_secs(15));
    signal(pid, Signal::SIGCONT);
    let log = finish(child, Duration::from_secs(420));
    let s = summary(&out);
    assert!(s.training.finished);
    assert_eq!(runtime(&s).restarts.actors, 0, "frozen, not killed: {s:#?}");
    let learner = std::fs::read_to_string(out.join("logs/learner.log")).unwrap();
    assert!(learner.contains("lease expired: actor 1 "), "{learner}");
    let actor = std::fs::read_to_string(out.join("logs/actor-1.log")).unwrap();
    assert!(actor.contains("lease on incarnation") && actor.contains("goes on as incarnation"), "{actor}");
    let books = &runtime(&s).accounting;
    assert!(books.accounting.leases_expired >= 1, "{books:#?}");
    // The new incarnation's report agrees with the books; the old one's streams closed with
    // its last ledger.
    assert_balanced(books);
    let report: ActorReport = json(&out.join("actors/actor-1.json"));
    assert!(report.leases_expired >= 1, "{report:#?}\n{log}");
    assert_reports_agree(books, &[report]);
}

/// The learner frozen 20 s (SIGSTOP, longer than Zenoh's 10 s transport lease): every process's
/// resident memory stays bounded while it is, and the run recovers and finishes.
#[test]
fn a_stalled_learner_keeps_every_process_memory_bounded_and_the_run_recovers() {
    use nix::sys::signal::Signal;
    let run = "stall";
    let (out, child) = train_until(run, 40_000, 2, &[], 3);
    let procs: Vec<(&str, i32)> = [
        ("learner", &["learner", "--run", run][..]),
        ("discriminator", &["discriminator", "--run", run]),
        ("actor-0", &["actor", "--run", run, "0"]),
        ("actor-1", &["actor", "--run", run, "1"]),
    ]
    .into_iter()
    .map(|(name, parts)| (name, find_process(parts).unwrap_or_else(|| panic!("{name} is running"))))
    .collect();
    let measure = || procs.iter().map(|(_, pid)| rss_mib(*pid)).collect::<Vec<_>>();
    let before = measure();
    let learner = procs[0].1;
    signal(learner, Signal::SIGSTOP);
    let mut during = vec![0.0f64; procs.len()];
    for _ in 0..20 {
        std::thread::sleep(Duration::from_secs(1));
        for (d, m) in during.iter_mut().zip(measure()) {
            *d = d.max(m);
        }
    }
    signal(learner, Signal::SIGCONT);
    wait_for_updates(&out, 5, Duration::from_secs(120));
    let after = measure();
    for (i, (name, _)) in procs.iter().enumerate() {
        eprintln!(
            "{name}: resident {:.0} MiB before, {:.0} at most while stalled, {:.0} after",
            before[i], during[i], after[i]
        );
        // Credit windows, bounded channels and FIFOs: nothing piles up while the learner sleeps.
        assert!(
            during[i] < before[i] * 1.25 + 32.0,
            "{name} grew from {:.0} to {:.0} MiB",
            before[i],
            during[i]
        );
    }
    finish(child, Duration::from_secs(240));
    let s = summary(&out);
    assert!(s.training.finished);
    assert_eq!(runtime(&s).restarts.learner, 0, "{s:#?}");
    let books = &runtime(&s).accounting;
    assert_eq!(books.accounting.leases_expired, 0, "a stalled learner expires no lease: {books:#?}");
    assert_balanced(books);
}

#[test]
fn a_killed_learner_resumes_from_its_checkpoint_and_the_version_keeps_growing() {
    let run = "killlearner";
    let (out, child) = train_until(run, 36_000, 2, &[], 5);
    let pid = find_process(&["learner", "--run", run]).expect("the learner is running");
    kill(pid);
    finish(child, Duration::from_secs(240));
    let s = summary(&out);
    assert!(s.training.finished);
    assert_eq!(runtime(&s).restarts.learner, 1, "{s:#?}");
    let log = std::fs::read_to_string(out.join("logs/learner.log")).unwrap();
    assert!(log.contains("learner resumes from"), "{log}");
    // Versions in metrics.csv never go back past the checkpoint and end at the total update count.
    let versions = column(&out.join("metrics.csv"), "policy_version");
    // Monotone across the restart: the resumed learner goes on above what its predecessor
    // broadcast after its last checkpoint (the actors' chunks show it), never repeating a version.
    assert!(versions.windows(2).all(|w| w[0] < w[1]), "versions went back: {versions:?}");
    let last = *versions.last().unwrap();
    assert!(last >= 17, "36 000 steps in 2048-step buffers are 17 updates, the last version is {last}");
    assert_eq!(s.training.policy_version, last);
    assert_balanced(&runtime(&s).accounting);
    // The rows and points the killed learner wrote after its checkpoint are gone from both.
    let steps = column(&out.join("metrics.csv"), "env_steps");
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "env steps went back: {steps:?}");
    assert_tensorboard_matches_csv(&out);
}

/// A checkpoint save of the learner service that fails (EIO from every fsync, injected with
/// strace into the running learner after its checkpoint of update 2) is published on its
/// metrics, which `mag monitor` shows; the learner stops without telling the actors to, `mag
/// train` starts it again from the previous checkpoint and the run finishes.
#[test]
fn a_failed_checkpoint_save_of_the_learner_is_published_and_the_run_resumes_from_the_previous_one() {
    if !common::capable("strace", common::runs("strace", &["-V"])) {
        return;
    }
    let port = free_port().to_string();
    let (out, child) = train_until("ckfail", 30_000, 2, &["--port", &port], 3);
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut monitor = Command::new(env!("CARGO_BIN_EXE_mag"))
        .args(["monitor", "--run", "ckfail", "--connect", &endpoint, "--every", "1", "--duration", "240"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The failure is published once: wait until the monitor hears the learner's training metrics.
    let (lines_tx, lines) = std::sync::mpsc::channel::<String>();
    let stdout = std::io::BufReader::new(monitor.stdout.take().unwrap());
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        stdout.lines().map_while(Result::ok).for_each(|l| drop(lines_tx.send(l)));
    });
    let mut text = String::new();
    while !text.contains("learner/1") {
        let line = lines.recv_timeout(Duration::from_secs(60)).expect("mag monitor shows the learner");
        text.push_str(&line);
        text.push('\n');
    }
    let pid = find_process(&["learner", "--run", "ckfail"]).expect("the learner is running");
    // Attached until the learner exits: every fsync of it fails from now on.
    let strace = Command::new("strace")
        .args(["-f", "-qq", "-o", "/dev/null", "-p", &pid.to_string()])
        .args(["-e", "trace=fsync", "-e", "inject=fsync:error=EIO"])
        .spawn()
        .unwrap();
    finish(child, Duration::from_secs(240));
    let _ = strace.wait_with_output();
    let s = summary(&out);
    assert!(s.training.finished);
    assert!(runtime(&s).restarts.learner >= 1, "{s:#?}");
    let log = std::fs::read_to_string(out.join("logs/learner.log")).unwrap();
    assert!(log.contains("Input/output error") && log.contains("learner resumes from"), "{log}");
    assert_balanced(&runtime(&s).accounting);
    monitor.wait().unwrap();
    reader.join().unwrap();
    text.extend(lines.try_iter().map(|l| l + "\n"));
    assert!(
        text.contains("learner/1: checkpoint save failed") && text.contains("Input/output error"),
        "mag monitor did not show the failed save:\n{text}"
    );
}

#[test]
fn python_and_mag_monitor_clients_see_every_process_and_leave_when_the_run_ends() {
    let dir = scratch("monitors");
    let cfg = config(&dir, 20_000);
    let out = dir.join("run");
    let port = free_port().to_string();
    let run = train(&cfg, &out, 2, &["--run", "monitors", "--port", &port]);
    wait_for_updates(&out, 1, Duration::from_secs(120));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let watch =
        |mut c: Command| c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("the monitor starts");
    let mut py = python();
    py.arg(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/monitor.py"));
    py.args(["--run", "monitors", "--connect", &endpoint, "--every", "1", "--duration", "240"]);
    let py = watch(py);
    let mut mag = Command::new(env!("CARGO_BIN_EXE_mag"));
    mag.args(["monitor", "--run", "monitors", "--connect", &endpoint, "--every", "1", "--duration", "240"]);
    let mag = watch(mag);
    finish(run, Duration::from_secs(180));
    for (name, child) in [("examples/monitor.py", py), ("mag monitor", mag)] {
        let o = child.wait_with_output().unwrap();
        let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        assert!(o.status.success(), "{name} failed:\n{text}");
        assert!(text.contains("ended: the learner stopped"), "{name} did not see the run end:\n{text}");
        if name == "mag monitor" {
            assert!(text.contains("episodic_return") && text.contains("env steps)"), "no curve:\n{text}");
        } else {
            let seen = text.lines().last().unwrap_or_default();
            assert_eq!(
                seen,
                "seen metrics: actor/0 actor/1 discriminator/0 learner/0 learner/1; \
                 members: actor=2 discriminator=1 learner=1",
                "{text}"
            );
        }
    }
}

/// Joins run `run` on the loopback port of a `mag train` as a hostile actor would: its session,
/// the run's keys, and a subscriber of the learner's ingest metrics (the books as it keeps them).
async fn intruder(
    run: &str,
    port: u16,
) -> (mag_protocol::transport::Session, mag_protocol::keys::RunKeys, mag_protocol::transport::JsonSubscriber)
{
    use mag_protocol::transport::{self, TransportConfig};
    let tc = TransportConfig { connect: vec![format!("tcp/127.0.0.1:{port}")], ..TransportConfig::default() };
    let session = transport::open(&tc).await.unwrap();
    let keys = mag_protocol::keys::RunKeys::new(run).unwrap();
    let books = books_of(&session, &keys).await;
    (session, keys, books)
}

/// A subscriber of the learner's ingest metrics.
async fn books_of(
    session: &mag_protocol::transport::Session,
    keys: &mag_protocol::keys::RunKeys,
) -> mag_protocol::transport::JsonSubscriber {
    let metrics = keys.metrics(mag_protocol::keys::Role::Learner, 0);
    mag_protocol::transport::JsonSubscriber::declare(session, metrics, 64).await.unwrap()
}

/// Says hello to the learner as actor `id` of scene 1, incarnation `incarnation` (admitted).
async fn greet_as(
    session: &mag_protocol::transport::Session,
    keys: &mag_protocol::keys::RunKeys,
    id: u32,
    incarnation: u64,
) {
    use mag_protocol::keys::Role;
    let hello = mag_protocol::message::Hello {
        protocol_version: mag_protocol::codec::PROTOCOL_VERSION,
        run: keys.run().to_owned(),
        role: Role::Actor,
        id,
        incarnation,
        obs_dim: 23,
        act_dim: 2,
        config_hash: mag_sim::scene::Scene::load("scene1").unwrap().config_hash(),
    };
    let (_, mut never) = tokio::sync::watch::channel(false);
    let answer =
        mag_protocol::handshake::greet(session, &keys.hello(Role::Actor, id), &hello, &mut never).await;
    answer.unwrap().unwrap().unwrap();
}

/// A valid one-step chunk of scene 1's shapes: actor 77, incarnation 1, stream 0, seq 0.
fn one_step_chunk(run: &str) -> mag_protocol::message::TrajectoryChunk {
    use mag_protocol::floats::Floats;
    mag_protocol::message::TrajectoryChunk {
        run: run.into(),
        actor: 77,
        incarnation: 1,
        env: 0,
        seq: 0,
        first_step: 0,
        first_episode: 0,
        policy_version: 0,
        obs_dim: 23,
        act_dim: 2,
        obs: Floats(vec![0.0; 23]),
        actions: Floats(vec![0.0; 2]),
        log_probs: Floats(vec![0.0]),
        rewards: Floats(vec![0.0]),
        flags: vec![0],
        final_obs: Floats(vec![]),
        next_obs: Floats(vec![0.0; 23]),
        memory: Floats::default(),
    }
}

/// Waits until the learner's books, as its ingest metrics carry them, satisfy `done`; returns
/// them and the size of the metrics document.
async fn books_until(
    books: &mag_protocol::transport::JsonSubscriber,
    what: &str,
    done: impl Fn(&Accounting) -> bool,
) -> (Accounting, usize) {
    let t = Instant::now();
    let mut last = None;
    loop {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "the learner never booked {what}; its last books: {last:#?}"
        );
        let (_, doc) = tokio::time::timeout(Duration::from_secs(30), books.recv()).await.unwrap().unwrap();
        let Ok(doc) = doc else { continue };
        let a: Accounting = serde_json::from_value(doc["accounting"].clone()).unwrap();
        if done(&a) {
            return (a, doc.to_string().len());
        }
        last = Some(a);
    }
}

/// `mag train` of the test config for `steps` with two actors, as run `run` on a free loopback
/// port that an intruder can join, once it has made one update: its scratch folder, config,
/// run folder, port and process.
fn train_on_port(run: &str, steps: u64) -> (PathBuf, PathBuf, PathBuf, u16, Child) {
    let dir = scratch(run);
    let cfg = config(&dir, steps);
    let out = dir.join("run");
    let port = free_port();
    let child = train(&cfg, &out, 2, &["--run", run, "--port", &port.to_string()]);
    wait_for_updates(&out, 1, Duration::from_secs(120));
    (dir, cfg, out, port, child)
}

fn chunks_of(m: &BTreeMap<String, Counts>, reason: &str) -> u64 {
    m.get(reason).map_or(0, |c| c.chunks)
}

#[test]
fn garbage_on_the_trajectory_key_is_dropped_and_counted_and_an_actor_or_discriminator_of_another_scene_is_refused()
 {
    use mag_protocol::message::{Ledger, TrajectoryChunk};
    use mag_protocol::transport::{self, Publisher};

    let run = "garbage";
    let (dir, cfg, out, port, child) = train_on_port(run, 30_000);
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let (session, keys, books) = intruder(run, port).await;
        greet_as(&session, &keys, 77, 1).await;
        let p = Publisher::<TrajectoryChunk>::declare(&session, keys.trajectory(77)).await.unwrap();
        assert!(p.wait_for_subscribers(Duration::from_secs(30)).await.unwrap(), "the learner is never seen");
        for i in 0..5u8 {
            p.put_bytes(vec![i; 40]).await.unwrap();
        }
        let valid = one_step_chunk(run);
        let nan = TrajectoryChunk { obs: mag_protocol::floats::Floats(vec![f32::NAN; 23]), ..valid.clone() };
        p.put(&nan).await.unwrap();
        // A chunk naming actor 78 on actor 77's key, one of 77's stream numbered a million
        // (were it the stream's position, 77's later chunks would all be duplicates), and one of
        // an incarnation of 77 that made no hello.
        p.put(&TrajectoryChunk { actor: 78, ..valid.clone() }).await.unwrap();
        p.put(&TrajectoryChunk { seq: 1_000_000, ..valid.clone() }).await.unwrap();
        p.put(&TrajectoryChunk { incarnation: 2, ..valid.clone() }).await.unwrap();
        // A ledger naming actor 78 on 77's key.
        let l = Publisher::<Ledger>::declare(&session, keys.ledger(77)).await.unwrap();
        let ledger = Ledger { run: run.into(), actor: 78, incarnation: 1, last: true, streams: vec![] };
        l.put(&ledger).await.unwrap();
        // Closed once the learner's books show them all: none is lost in the closing session.
        books_until(&books, "the garbage", |a| {
            a.undecodable.values().sum::<u64>() >= 5
                && chunks_of(&a.invalid, "non_finite") == 1
                && chunks_of(&a.foreign, "beyond_window") == 1
                && chunks_of(&a.foreign, "no_hello") == 1
                && a.ledgers_refused.get("key") == Some(&1)
        })
        .await;
        transport::close(session, Duration::from_secs(3)).await.unwrap();
    });
    // An actor of another scene joins: its handshake fails, naming the field, and it exits.
    let other = dir.join("scene2.toml");
    let text = std::fs::read_to_string(&cfg).unwrap().replace("scene = \"scene1\"", "scene = \"scene2\"");
    std::fs::write(&other, text).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let o = Command::new(env!("CARGO_BIN_EXE_mag"))
        .args([
            "actor",
            "--id",
            "9",
            "--run",
            run,
            "--config",
            other.to_str().unwrap(),
            "--connect",
            &endpoint,
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && text.contains("config_hash differs"), "{text}");
    // So does a discriminator of another scene, before it serves a score.
    let o = Command::new(env!("CARGO_BIN_EXE_mag"))
        .args(["discriminator", "--run", run, "--config", other.to_str().unwrap(), "--connect", &endpoint])
        .arg("--out")
        .arg(dir.join("other-disc"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && text.contains("the learner refused this discriminator: ")
            && text.contains("config_hash differs"),
        "{text}"
    );
    finish(child, Duration::from_secs(240));
    let learner = std::fs::read_to_string(out.join("logs/learner.log")).unwrap();
    assert!(learner.contains("refused actor 9 ") && learner.contains("config_hash differs"), "{learner}");
    assert!(learner.contains("refused discriminator 0 "), "{learner}");
    let s = summary(&out);
    assert!(s.training.finished);
    let a = &runtime(&s).accounting.accounting;
    let undecodable: u64 = a.undecodable.values().sum();
    assert_eq!(undecodable, 5, "{a:#?}");
    assert_eq!(chunks_of(&a.invalid, "non_finite"), 1, "{a:#?}");
    assert_eq!(a.invalid_by_actor.get(&77).map_or(0, |m| chunks_of(m, "non_finite")), 1, "{a:#?}");
    assert_eq!(chunks_of(&a.foreign, "key"), 1, "{a:#?}");
    assert_eq!(chunks_of(&a.foreign, "beyond_window"), 1, "{a:#?}");
    assert_eq!(chunks_of(&a.foreign, "no_hello"), 1, "{a:#?}");
    assert_eq!(a.ledgers_refused.get("key"), Some(&1), "{a:#?}");
    assert!(!a.published_by_actor.contains_key(&78), "{a:#?}");
    assert_eq!(a.published_by_actor[&77].len(), 1, "only the greeted incarnation is booked: {a:#?}");
    assert!(learner.contains("is not its own (key)"), "{learner}");
    assert_balanced(&runtime(&s).accounting);
}

/// An actor of the run (admitted by its hello) whose chunks lie in their headers: a policy version
/// near `u64::MAX`, counters at `u64::MAX`, 300 and 500 000 steps in one chunk (`too_long`, and
/// `too_large` unread); then a flood of 100 000 chunks, each of a fresh incarnation that made no
/// hello (refused, or shed when the ingest's queue is full). Each is refused by its reason, the
/// learner's version stays its own (taken, the first would lift it past every honest chunk), its
/// memory and its books document stay within fixed bounds of before the flood, and the run
/// finishes with balanced books. The learner checks overflow in this build, so a counter that
/// wrapped would have panicked it.
#[test]
fn chunks_with_forged_headers_and_a_flood_of_fresh_incarnations_are_refused_by_reason_and_the_learner_stays_bounded()
 {
    use mag_protocol::floats::Floats;
    use mag_protocol::message::TrajectoryChunk;
    use mag_protocol::transport::{self, Publisher};

    let run = "forged";
    // Long enough to outlast the flood: the books are read while it runs (100 000 steps ended
    // 18 s into the flood on an idle machine, before the learner had booked it).
    let (_, _, out, port, child) = train_on_port(run, 300_000);
    let learner = find_process(&["learner", "--run", run]).expect("the learner is running");
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    let (rss, doc) = rt.block_on(async {
        let (session, keys, books) = intruder(run, port).await;
        greet_as(&session, &keys, 77, 1).await;
        let p = Publisher::<TrajectoryChunk>::declare(&session, keys.trajectory(77)).await.unwrap();
        assert!(p.wait_for_subscribers(Duration::from_secs(30)).await.unwrap(), "the learner is never seen");
        let valid = one_step_chunk(run);
        p.put(&TrajectoryChunk { policy_version: u64::MAX - 4, ..valid.clone() }).await.unwrap();
        p.put(&TrajectoryChunk { env: 1, seq: u64::MAX, first_step: u64::MAX, ..valid.clone() })
            .await
            .unwrap();
        // Longer than a chunk may be (256 steps), and far longer than the learner reads.
        for n in [300, 500_000] {
            let long = TrajectoryChunk {
                env: 2,
                obs: Floats(vec![0.0; n * 23]),
                actions: Floats(vec![0.0; n * 2]),
                log_probs: Floats(vec![0.0; n]),
                rewards: Floats(vec![0.0; n]),
                flags: vec![0; n],
                ..valid.clone()
            };
            p.put(&long).await.unwrap();
        }
        let (before, doc_before) = books_until(&books, "the forged headers", |a| {
            chunks_of(&a.foreign, "policy_ahead") == 1
                && chunks_of(&a.foreign, "overflow") == 1
                && chunks_of(&a.foreign, "too_long") == 1
                && a.undecodable.get("too_large") == Some(&1)
        })
        .await;
        let rss_before = rss_mib(learner);
        // Not read while flooding: a full FIFO would stall this session's links.
        drop(books);
        let flood = 100_000u64;
        for i in 0..flood {
            p.put(&TrajectoryChunk { incarnation: 1000 + i, ..valid.clone() }).await.unwrap();
        }
        let books = books_of(&session, &keys).await;
        // Each flood chunk is refused unread by its incarnation, or shed if the queue was full; the
        // actors' own chunks shed beside them are booked lost once their streams go on (checked at the end).
        let (after, doc_after) =
            books_until(&books, "the flood", |a| chunks_of(&a.foreign, "no_hello") + a.shed >= flood).await;
        let rss_after = rss_mib(learner);
        assert_eq!(after.streams, before.streams, "the flood opened streams: {after:#?}");
        assert!(!after.published_by_actor.contains_key(&77), "{after:#?}");
        eprintln!(
            "flood of {flood}: {} refused (no_hello), {} shed",
            chunks_of(&after.foreign, "no_hello"),
            after.shed
        );
        transport::close(session, Duration::from_secs(3)).await.unwrap();
        ((rss_before, rss_after), (doc_before, doc_after))
    });
    eprintln!(
        "learner resident memory {:.1} MiB before the flood, {:.1} after; books document {} bytes before, {} after",
        rss.0, rss.1, doc.0, doc.1
    );
    assert!(rss.1 < rss.0 + 16.0, "the learner grew from {:.1} to {:.1} MiB under the flood", rss.0, rss.1);
    // One reason more (no_hello), nothing per incarnation.
    assert!(doc.1 < doc.0 + 512, "the books document grew from {} to {} bytes", doc.0, doc.1);
    finish(child, Duration::from_secs(600));
    let s = summary(&out);
    assert!(s.training.finished, "{s:#?}");
    // About 150 updates of its own; the forged one was u64::MAX - 4.
    assert!(s.training.policy_version < 1000, "the forged version was taken: {s:#?}");
    let books = &runtime(&s).accounting;
    assert_eq!(runtime(&s).restarts.learner, 0, "{s:#?}");
    assert_balanced(books);
    let a = &books.accounting;
    let genuine_shed = a.lost.chunks + a.lost_head.chunks + a.lost_tail.chunks;
    assert_eq!(chunks_of(&a.foreign, "no_hello") + a.shed, 100_000 + genuine_shed, "{a:#?}");
    let learner_log = std::fs::read_to_string(out.join("logs/learner.log")).unwrap();
    for reason in ["policy_ahead", "overflow", "too_long", "no_hello"] {
        assert!(learner_log.contains(&format!("is not its own ({reason})")), "{reason}: {learner_log}");
    }
}

#[test]
fn the_learner_waits_for_a_missing_discriminator_with_a_warning_and_goes_on_when_it_comes() {
    let dir = scratch("no-disc");
    let cfg = config(&dir, 8_000);
    let out = dir.join("run");
    std::fs::create_dir_all(&out).unwrap();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let log = |name: &str| std::fs::File::create(out.join(name)).unwrap();
    let spawn = |args: &[&str], name: &str| {
        Command::new(env!("CARGO_BIN_EXE_mag"))
            .args(args)
            .args(["--run", "nodisc", "--config", cfg.to_str().unwrap()])
            .stdout(log(name))
            .stderr(log(&format!("{name}.err")))
            .spawn()
            .unwrap()
    };
    let mut learner = spawn(
        &["learner", "--out", out.to_str().unwrap(), "--listen", &endpoint, "--discriminator-timeout", "1"],
        "learner.log",
    );
    let t = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(t.elapsed() < Duration::from_secs(30), "the learner does not listen");
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut actor = spawn(&["actor", "--id", "0", "--connect", &endpoint], "actor.log");
    // The first buffer is full after 2048 steps: the learner asks for scores and warns.
    let t = Instant::now();
    let warned =
        |p: &Path| std::fs::read_to_string(p).unwrap_or_default().contains("no discriminator answered");
    while !warned(&out.join("learner.log.err")) {
        assert!(t.elapsed() < Duration::from_secs(60), "no warning about the missing discriminator");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        !out.join("metrics.csv").exists()
            || std::fs::read_to_string(out.join("metrics.csv")).unwrap().lines().count() <= 1
    );
    let first_warning = Instant::now();
    let mut disc =
        spawn(&["discriminator", "--out", out.to_str().unwrap(), "--connect", &endpoint], "disc.log");
    let t = Instant::now();
    let status = loop {
        if let Some(s) = learner.try_wait().unwrap() {
            break s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "the learner did not finish after the discriminator came"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(status.success());
    // Asked again every 200 ms while missing, it says so once per 1 s timeout, not per try.
    let text = std::fs::read_to_string(out.join("learner.log.err")).unwrap();
    let warnings = text.matches("no discriminator answered").count();
    let bound = first_warning.elapsed().as_secs_f64() + 2.0;
    assert!(warnings as f64 <= bound, "{warnings} warnings in {:?}", first_warning.elapsed());
    for p in [&mut actor, &mut disc] {
        let t = Instant::now();
        while p.try_wait().unwrap().is_none() && t.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = p.kill();
    }
    let s: TrainingSummary = json(&out.join("learner-summary.json"));
    assert!(s.finished, "{s:#?}");
    assert!(std::fs::read_to_string(out.join("metrics.csv")).unwrap().contains("gail_reward_mean"));
}

/// Three test hosts in network namespaces, linked as the example of docs/distributed.md: A (router, learner,
/// discriminator) at 10.231.1.1 towards B (10.231.1.2) and at 10.231.2.1 towards C (10.231.2.2).
/// Both ends of each veth pair live inside namespaces, so the machine's own network is not
/// touched (no bridge, no firewall rule). Removed on drop, with everything started in them.
struct Hosts {
    names: [String; 3],
    children: Vec<Child>,
}

impl Hosts {
    /// `None` where namespaces cannot be made: not root, or no iproute2. Past that, any failure
    /// to make them is a test failure, not a skip.
    fn new() -> Option<Hosts> {
        static MADE: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let able = nix::unistd::geteuid().is_root() && common::runs("ip", &["-V"]);
        if !common::capable("network namespaces (root and iproute2)", able) {
            return None;
        }
        // Unique per test in this process, since the tests run in parallel threads.
        let id = format!("{}{}", std::process::id(), MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
        let names = ["a", "b", "c"].map(|h| format!("mag-{id}-{h}"));
        let ip = |args: &[&str]| Command::new("ip").args(args).status().is_ok_and(|s| s.success());
        let hosts = Hosts { names, children: Vec::new() };
        for n in &hosts.names {
            assert!(ip(&["netns", "add", n]), "ip netns add {n} failed");
            assert!(ip(&["-n", n, "link", "set", "lo", "up"]));
        }
        for (peer, subnet) in [(1, 1), (2, 2)] {
            let (a_end, p_end) = (format!("m{id}a{peer}"), format!("m{id}p{peer}"));
            let (a, p) = (&hosts.names[0], &hosts.names[peer]);
            assert!(ip(&[
                "link", "add", &a_end, "netns", a, "type", "veth", "peer", "name", &p_end, "netns", p
            ]));
            for (ns, dev, host) in [(a, &a_end, 1), (p, &p_end, 2)] {
                assert!(ip(&["-n", ns, "addr", "add", &format!("10.231.{subnet}.{host}/24"), "dev", dev]));
                assert!(ip(&["-n", ns, "link", "set", dev, "up"]));
            }
        }
        Some(hosts)
    }

    /// Starts `mag ARGS` on host `h` (0 = A), its output in `log`.
    fn start(&mut self, h: usize, args: &[&str], log: &Path) -> u32 {
        let out = std::fs::File::create(log).unwrap();
        let child = Command::new("ip")
            .args(["netns", "exec", &self.names[h], env!("CARGO_BIN_EXE_mag")])
            .args(args)
            .stdout(out.try_clone().unwrap())
            .stderr(out)
            .spawn()
            .unwrap();
        self.children.push(child);
        self.children.len() as u32 - 1
    }

    /// Runs a command inside host `h`'s namespace to its end; its output.
    fn output(&self, h: usize, cmd: &mut Command) -> std::process::Output {
        let mut inner = Command::new("ip");
        inner.args(["netns", "exec", &self.names[h]]).arg(cmd.get_program()).args(cmd.get_args());
        for (k, v) in cmd.get_envs() {
            match v {
                Some(v) => inner.env(k, v),
                None => inner.env_remove(k),
            };
        }
        inner.output().unwrap()
    }

    /// Runs a command inside host `h`'s namespace (iptables, tc); panics naming it if it fails.
    fn exec(&self, h: usize, cmd: &[&str]) {
        let ok = Command::new("ip")
            .args(["netns", "exec", &self.names[h]])
            .args(cmd)
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "on host {h}: `{}` failed", cmd.join(" "));
    }

    /// Host `h`'s link (its one device besides loopback).
    fn link(&self, h: usize) -> String {
        let o = Command::new("ip").args(["-n", &self.names[h], "-o", "link", "show"]).output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        text.lines()
            .filter_map(|l| l.split(": ").nth(1))
            .map(|n| n.split('@').next().unwrap().to_owned())
            .find(|n| n != "lo")
            .unwrap_or_else(|| panic!("host {h} has no link: {text}"))
    }

    /// Sends `sig` to process `i` (`ip netns exec` runs it in its own pid).
    fn signal(&self, i: u32, sig: nix::sys::signal::Signal) {
        signal(self.children[i as usize].id() as i32, sig);
    }

    /// Kills process `i` (SIGKILL) and reaps it.
    fn kill(&mut self, i: u32) {
        let c = &mut self.children[i as usize];
        c.kill().unwrap();
        c.wait().unwrap();
    }

    /// Waits for process `i` to exit on its own with success; its status and log are in the panic
    /// message if it does not.
    fn wait_success(&mut self, i: u32, limit: Duration, log: &Path) {
        let t = Instant::now();
        let text = || std::fs::read_to_string(log).unwrap_or_default();
        loop {
            if let Some(s) = self.children[i as usize].try_wait().unwrap() {
                assert!(s.success(), "{} exited with {s}:\n{}", log.display(), text());
                return;
            }
            assert!(t.elapsed() < limit, "{} did not exit within {limit:?}:\n{}", log.display(), text());
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).status();
        }
    }
}

/// A scratch folder for processes started one by one: the test config for `steps` and a run
/// folder holding four expert demonstrations (as `mag train` would record). Returns the folder,
/// the config and the run folder.
fn folder_with_demos(name: &str, steps: u64) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch(name);
    let cfg = config(&dir, steps);
    let out = dir.join("run");
    std::fs::create_dir_all(&out).unwrap();
    let demo = Command::new(env!("CARGO_BIN_EXE_mag"))
        .args(["demo", "--scene", "scene1", "--episodes", "4", "--seed", "7", "--out"])
        .arg(out.join("expert.magdemo"))
        .output()
        .unwrap();
    assert!(demo.status.success(), "{}", String::from_utf8_lossy(&demo.stderr));
    (dir, cfg, out)
}

/// How a run on three hosts ends after its fault.
#[derive(Clone, Copy, PartialEq)]
enum End {
    /// The learner collects its steps.
    AtSteps,
    /// Every process is sent SIGTERM, the actors first (as Ctrl-C under `mag train`): each
    /// leaves with a final ledger, the learner with a final checkpoint.
    Stop,
}

/// the router setup of docs/distributed.md on three hosts: router, learner and discriminator on A, one actor on
/// each of B and C, every process but the router with `extra` flags. `fault` gets the hosts (the
/// router is process 0) and the log folder once the learner has made two updates, and says how
/// the run ends. Asserts that the learner finishes with balanced books and that both actors took
/// part and exited on their own; `None` if it skipped.
fn run_on_three_hosts(
    name: &str,
    steps: u64,
    extra: &[&str],
    fault: impl FnOnce(&mut Hosts, &Path) -> End,
) -> Option<HostRun> {
    run_on_three_hosts_with(name, steps, extra, None, fault)
}

/// [`run_on_three_hosts`], secure with the `mag certs` folder `secure` if given: the router
/// enforces its access rules and every process joins it over QUIC with its role's certificate.
fn run_on_three_hosts_with(
    name: &str,
    steps: u64,
    extra: &[&str],
    secure: Option<&Path>,
    fault: impl FnOnce(&mut Hosts, &Path) -> End,
) -> Option<HostRun> {
    let mut hosts = Hosts::new()?;
    let (dir, cfg, out) = folder_with_demos(name, steps);
    let cfg = cfg.to_str().unwrap();
    let o = out.to_str().unwrap();
    let log = |name: &str| dir.join(format!("{name}.log"));
    // Each process gets its own folder of the secure run's.
    let certs = secure.map(mag_protocol::secure::RunCerts::new);
    let folder = |p: Principal| certs.as_ref().map(|c| c.of(p).path().display().to_string());
    let secure_flags =
        |p: Principal| -> Vec<String> { folder(p).map_or(Vec::new(), |f| vec!["--secure".to_owned(), f]) };
    let run = [&["--run", name, "--config", cfg][..], extra].concat();
    let scheme = if secure.is_some() { "quic" } else { "tcp" };
    let listen = format!("{scheme}/0.0.0.0:7447");
    let args = |base: &[&str], p: Principal| -> Vec<String> {
        let mut v: Vec<String> = base.iter().map(|a| a.to_string()).collect();
        v.extend(secure_flags(p));
        v
    };
    fn strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    hosts.start(0, &strs(&args(&["router", "--listen", &listen], Principal::Router)), &log("router"));
    // As docs/distributed.md says: the router first. A peer started before the router listened
    // never linked to the learner in one of two runs (zenoh 1.10's gossip), and waited for it.
    wait_for_line(&log("router"), "listening on", Duration::from_secs(30));
    let router = format!("{scheme}/10.231.1.1:7447");
    let router = router.as_str();
    let learner_args =
        args(&[&["learner", "--out", o, "--connect", router][..], &run].concat(), Principal::Learner);
    let learner = hosts.start(0, &strs(&learner_args), &log("learner"));
    let disc_args = args(
        &[&["discriminator", "--out", o, "--connect", router][..], &run].concat(),
        Principal::Discriminator,
    );
    let disc = hosts.start(0, &strs(&disc_args), &log("disc"));
    let mut actors = Vec::new();
    let towards_c = format!("{scheme}/10.231.2.1:7447");
    for (h, endpoint) in [(1, router), (2, towards_c.as_str())] {
        let report = dir.join(format!("actor-{h}.json"));
        let id = (h - 1) as u32;
        let who = certs.as_ref().map_or(Principal::Actor, |c| c.actor(id));
        let id = id.to_string();
        let base =
            [&["actor", "--id", &id, "--connect", endpoint, "--report", report.to_str().unwrap()][..], &run];
        let actor_log = log(&format!("actor-{h}"));
        actors.push((hosts.start(h, &strs(&args(&base.concat(), who)), &actor_log), report, actor_log));
    }
    wait_for_updates(&out, 2, Duration::from_secs(120));
    let end = fault(&mut hosts, &dir);
    if end == End::Stop {
        for (i, ..) in &actors {
            hosts.signal(*i, nix::sys::signal::Signal::SIGTERM);
        }
        hosts.signal(learner, nix::sys::signal::Signal::SIGTERM);
        hosts.signal(disc, nix::sys::signal::Signal::SIGTERM);
    }
    hosts.wait_success(learner, Duration::from_secs(180), &log("learner"));
    let s: TrainingSummary = json(&out.join("learner-summary.json"));
    if end == End::AtSteps {
        assert!(s.finished, "{s:#?}");
        let updates = steps / 2048;
        assert!(s.env_steps >= steps && s.policy_version >= updates, "{s:#?}");
    }
    let books: BooksReport = json(&out.join("accounting.json"));
    assert_balanced(&books);
    let mut reports = Vec::new();
    for (i, report, actor_log) in actors {
        hosts.wait_success(i, Duration::from_secs(30), &actor_log);
        let r: ActorReport = json(&report);
        assert!(r.published_steps > 0, "{r:#?}");
        reports.push(r);
    }
    // What the actors say they published is what the learner booked for each of them.
    assert_reports_agree(&books, &reports);
    Some(HostRun { dir, books })
}

/// Waits until the log at `path` holds `line`.
fn wait_for_line(path: &Path, line: &str, limit: Duration) {
    let t = Instant::now();
    while !std::fs::read_to_string(path).unwrap_or_default().contains(line) {
        assert!(t.elapsed() < limit, "{} has no '{line}' within {limit:?}", path.display());
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// What a run on three hosts leaves: its log folder and the learner's books (`accounting.json`).
struct HostRun {
    dir: PathBuf,
    books: BooksReport,
}

/// `mag router` as host A of docs/distributed.md runs it.
const ROUTER: [&str; 3] = ["router", "--listen", "tcp/0.0.0.0:7447"];

#[test]
fn a_run_across_three_hosts_through_a_router_finishes_with_balanced_books() {
    if let Some(r) = run_on_three_hosts("hosts", 10_000, &[], |_, _| End::AtSteps) {
        assert_nothing_lost(&r.books);
    }
}

#[test]
fn a_router_killed_and_restarted_mid_run_stops_no_process_and_the_books_balance() {
    for mode in ["peer", "client"] {
        let run = run_on_three_hosts(&format!("router-{mode}"), 30_000, &["--mode", mode], |hosts, dir| {
            hosts.kill(0);
            std::thread::sleep(Duration::from_secs(2));
            hosts.start(0, &ROUTER, &dir.join("router-again.log"));
            End::AtSteps
        });
        // Clients talk only through the router: they lost it and came back to the same learner.
        // What was lost while it was down is booked (gaps, or heads and tails from the ledgers).
        if let (Some(r), "client") = (run, mode) {
            let log = std::fs::read_to_string(r.dir.join("learner.log")).unwrap();
            assert!(log.matches("joined: actor 1").count() >= 2, "actor 1 did not come back:\n{log}");
        }
    }
}

/// The three hosts of docs/distributed.md, secure (`mag certs`, `--secure`): the run finishes with its books
/// matching while, from host C, a hostile client tries plain TCP, QUIC without a certificate,
/// one of another authority and a wrong password (each refused by the router), then with the
/// actor's own certificate and password puts a stop on the control key and a policy update of
/// version 10 000 on the policy key (denied by the access rules: no actor takes the policy, the
/// run is not stopped, the router's log names the denials); and a Python client with the
/// monitor's certificate reads the run's metrics and cannot put a stop either.
#[test]
fn a_secure_run_across_three_hosts_refuses_strangers_and_denies_a_role_what_it_may_not_do() {
    use mag_protocol::floats::Floats;
    use mag_protocol::message::{Control, PolicyUpdate};
    use mag_protocol::snapshot::{Activation, Head, PolicySnapshot};

    let certs = scratch("secure-certs");
    let make = |dir: &Path, hosts: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_mag"))
            .arg("certs")
            .arg("--out")
            .arg(dir)
            .args(["--actors", "2", "--hosts"])
            .args(hosts)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (ours, foreign) = (certs.join("run"), certs.join("foreign"));
    make(&ours, &["10.231.1.1", "10.231.2.1"]);
    make(&foreign, &["10.231.1.1", "10.231.2.1"]);
    let stop = certs.join("stop.bin");
    std::fs::write(&stop, mag_protocol::codec::encode(&Control::Stop { reason: "forged".into() }).unwrap())
        .unwrap();
    let mut snapshot = PolicySnapshot {
        version: 10_000,
        obs_dim: 23,
        act_dim: 2,
        hidden: vec![8],
        activation: Activation::Tanh,
        memory: None,
        head: Head::Gaussian,
        obs_mean: Floats(vec![0.0; 23]),
        obs_std: Floats(vec![1.0; 23]),
        obs_clip: 5.0,
        weights: Floats(vec![]),
        log_std: Floats(vec![0.0; 2]),
    };
    snapshot.weights = Floats(vec![0.0; snapshot.parameter_count()]);
    let policy = certs.join("policy.bin");
    let update = PolicyUpdate { run: "secure".into(), snapshot };
    std::fs::write(&policy, mag_protocol::codec::encode(&update).unwrap()).unwrap();

    let mut tried = String::new();
    let r = run_on_three_hosts_with("secure", 40_000, &[], Some(&ours), |hosts, logs| {
        // Actor 0's incarnation, as a host of the run could learn it; its identity is then taken
        // by the holder of actor 1's certificate.
        let learner_log = std::fs::read_to_string(logs.join("learner.log")).unwrap();
        let joined =
            learner_log.lines().find_map(|l| l.split("joined: actor 0 (").nth(1)).expect("actor 0 joined");
        let victim = u64::from_str_radix(&joined[..16], 16).unwrap();
        let victims = victim_payloads(&certs, victim);
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/intrude.py");
        let mut cmd = python();
        cmd.arg(script).arg("--certs").arg(&ours).arg("--foreign").arg(&foreign);
        for (name, file) in &victims {
            cmd.arg(format!("--victim-{name}")).arg(file);
        }
        cmd.args(["--router", "10.231.2.1:7447", "--run", "secure", "--stop"])
            .arg(&stop)
            .arg("--policy")
            .arg(&policy);
        let o = hosts.output(2, &mut cmd);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        tried = String::from_utf8_lossy(&o.stdout).into_owned();
        End::AtSteps
    });
    let Some(r) = r else { return };
    let attempts: Vec<serde_json::Value> = tried.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let attempt = |name: &str| {
        attempts.iter().find(|a| a["attempt"] == name).unwrap_or_else(|| panic!("{name}: {tried}"))
    };
    for name in ["plain_tcp", "no_certificate", "foreign_authority", "wrong_password"] {
        assert_eq!(attempt(name)["opened"], serde_json::json!(false), "{name} opened a session: {tried}");
    }
    let actor = attempt("actor_puts")["zid"].as_str().unwrap().to_owned();
    let monitor = attempt("monitor");
    assert!(monitor["metrics"].as_u64().unwrap() >= 3, "the monitor read no metrics: {tried}");
    let monitor = monitor["zid"].as_str().unwrap().to_owned();
    let router_log = std::fs::read_to_string(r.dir.join("router.log")).unwrap();
    let denied: Vec<&str> = router_log.lines().filter(|l| l.contains("access denied: ")).collect();
    let denial = |zid: &str, what: &str| denied.iter().any(|l| l.contains(zid) && l.contains(what));
    assert!(denial(&actor, "Put (ingress) on mag/secure/control"), "{router_log}");
    assert!(denial(&actor, "Put (ingress) on mag/secure/policy"), "{router_log}");
    // Actor 1's certificate is actor 1's alone: actor 0's keys are denied it.
    for key in ["traj/0", "ledger/0", "hello/actor/0", "member/actor/0/"] {
        assert!(denial(&actor, &format!("on mag/secure/{key}")), "{key}: {router_log}");
    }
    // What the router let through, on actor 1's own keys, the learner refused by name: a
    // ledger and a chunk naming actor 0, a hello naming actor 0.
    let books = &r.books.accounting;
    assert!(books.ledgers_refused.get("key").is_some_and(|n| *n >= 1), "{books:#?}");
    assert!(books.foreign.get("key").is_some_and(|c| c.chunks >= 1), "{books:#?}");
    assert_eq!(books.duplicates, Counts::default(), "{books:#?}");
    let learner_log = std::fs::read_to_string(r.dir.join("learner.log")).unwrap();
    assert!(learner_log.contains("on mag/secure/hello/actor/1, not its own key"), "{learner_log}");
    assert!(!learner_log.contains("refused actor 0"), "{learner_log}");
    assert!(denial(&monitor, "Put (ingress) on mag/secure/control"), "{router_log}");
    // The run's own processes were denied nothing: the rules give each role what it needs.
    let strangers: Vec<&&str> =
        denied.iter().filter(|l| !l.contains(&actor) && !l.contains(&monitor)).collect();
    assert!(strangers.is_empty(), "{strangers:#?}");
    // Not stopped (it reached its steps), and no actor acted with the forged policy: the
    // learner's version, which follows the newest one its chunks carry, stayed its own.
    let s: TrainingSummary = json(&r.dir.join("run/learner-summary.json"));
    assert!(s.policy_version < 1000, "{s:#?}");
    for h in [1, 2] {
        let report: ActorReport = json(&r.dir.join(format!("actor-{h}.json")));
        assert_eq!(report.policies_refused, 0, "{report:#?}");
    }
}

/// Messages that would take actor 0's incarnation `victim` over, encoded into files of `dir`: a
/// hello that the learner would refuse (another scene), a ledger of 10^6 chunks, a chunk
/// numbered 10^6 and a plain chunk.
fn victim_payloads(dir: &Path, victim: u64) -> Vec<(&'static str, PathBuf)> {
    use mag_protocol::codec::encode;
    use mag_protocol::message::{Hello, Ledger, StreamTally, TrajectoryChunk};
    let hello = Hello {
        protocol_version: mag_protocol::codec::PROTOCOL_VERSION,
        run: "secure".into(),
        role: mag_protocol::keys::Role::Actor,
        id: 0,
        incarnation: victim,
        obs_dim: 23,
        act_dim: 2,
        config_hash: 0,
    };
    let tally = StreamTally { env: 0, chunks: 1_000_000, steps: 64_000_000, episodes: 0 };
    let ledger =
        Ledger { run: "secure".into(), actor: 0, incarnation: victim, last: false, streams: vec![tally] };
    let chunk =
        TrajectoryChunk { run: "secure".into(), actor: 0, incarnation: victim, ..one_step_chunk("secure") };
    let far = TrajectoryChunk { seq: 1_000_000, ..chunk.clone() };
    let bytes = [
        ("hello", encode(&hello).unwrap()),
        ("ledger", encode(&ledger).unwrap()),
        ("far", encode(&far).unwrap()),
        ("chunk", encode(&chunk).unwrap()),
    ];
    bytes
        .into_iter()
        .map(|(name, b)| {
            let path = dir.join(format!("victim-{name}.bin"));
            std::fs::write(&path, b).unwrap();
            (name, path)
        })
        .collect()
}

/// Network faults on actor 1's host C, one after another, each for a while: 5 % random packet
/// loss both ways (iptables statistic), TCP resets (REJECT with tcp-reset) for 3 s, a 30 s
/// partition (DROP everything: past both Zenoh's and the learner's lease, so the actor comes
/// back as a new incarnation), and a 1 Mbit/s link (tc tbf). No process crashes, nothing
/// corrupted is trained on, the books match the actors' reports. Prints the run's throughput
/// under each fault.
#[test]
fn lossy_reset_partitioned_and_slow_links_crash_nothing_and_the_books_match() {
    let mut figures = Vec::new();
    // Steps enough to outlast the faults on any machine; the run is stopped after them.
    let r = run_on_three_hosts("netfaults", 1_000_000, &[], |hosts, dir| {
        let out = dir.join("run");
        // The newest update's env steps and the learner's wall time at it (metrics.csv).
        let progress = || {
            let text = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
            let mut rows = text.lines().map(|l| l.split(',').collect::<Vec<_>>());
            let head = rows.next().unwrap();
            let col = |name| head.iter().position(|h| *h == name).unwrap();
            let (steps, wall) = (col("env_steps"), col("wall_time_s"));
            let last = rows.next_back().unwrap();
            (last[steps].parse::<f64>().unwrap(), last[wall].parse::<f64>().unwrap())
        };
        fn ipt(rule: &'static str) -> Vec<&'static str> {
            std::iter::once("iptables").chain(rule.split(' ')).collect()
        }
        let link = hosts.link(2);
        let tbf = [
            "tc", "qdisc", "add", "dev", &link, "root", "tbf", "rate", "1mbit", "burst", "32kbit", "latency",
            "400ms",
        ];
        let untbf = ["tc", "qdisc", "del", "dev", &link, "root"];
        type Step<'a> = (&'a str, Vec<Vec<&'a str>>, u64, Vec<Vec<&'a str>>, u64);
        let phases: Vec<Step> = vec![
            ("no fault", vec![], 6, vec![], 0),
            (
                "5 % loss",
                vec![
                    ipt("-A INPUT -m statistic --mode random --probability 0.05 -j DROP"),
                    ipt("-A OUTPUT -m statistic --mode random --probability 0.05 -j DROP"),
                ],
                10,
                vec![ipt("-F")],
                0,
            ),
            ("resets", vec![ipt("-A INPUT -p tcp -j REJECT --reject-with tcp-reset")], 3, vec![ipt("-F")], 8),
            (
                "30 s partition",
                vec![ipt("-A INPUT -j DROP"), ipt("-A OUTPUT -j DROP")],
                30,
                vec![ipt("-F")],
                15,
            ),
            ("1 Mbit/s link", vec![tbf.to_vec()], 10, vec![untbf.to_vec()], 0),
        ];
        for (name, on, secs, off, recover) in phases {
            let start = progress();
            on.iter().for_each(|c| hosts.exec(2, c));
            std::thread::sleep(Duration::from_secs(secs));
            off.iter().for_each(|c| hosts.exec(2, c));
            std::thread::sleep(Duration::from_secs(recover));
            let end = progress();
            let sps = (end.0 - start.0) / (end.1 - start.1);
            figures.push(format!("{name}: {sps:.0} env steps/s over {} s", secs + recover));
        }
        End::Stop
    });
    for f in &figures {
        eprintln!("throughput, {f}");
    }
    if let Some(r) = r {
        let books = &r.books.accounting;
        // Once in five runs Zenoh delivered ten of the run's ledgers on `traj/*` and as many
        // chunks on `ledger/*` as its links to the cut-off host were closed and made again: each
        // was refused by its kind byte and its chunk booked lost. Nothing else may be undecodable.
        assert!(books.undecodable.keys().all(|r| r == "wrong_kind"), "{books:#?}");
        assert!(books.invalid.is_empty(), "{books:#?}");
        let actor = std::fs::read_to_string(r.dir.join("actor-2.log")).unwrap();
        assert!(actor.contains("goes on as incarnation"), "the partitioned actor did not come back: {actor}");
    }
}

/// One run of the chaos test: the router setup of docs/distributed.md on loopback (router; learner,
/// discriminator and three actors as clients through it), `steps` of MAG, with random faults
/// every 8 to 15 s when `chaos`: an actor killed (and started again), an actor stopped for 15 s
/// (past its lease), the discriminator killed (started again 1 s later), the router killed
/// (started again 2 s later). Returns the books, the faults and MAG's tracking distance d (m)
/// over 20 test episodes.
fn chaos_run(name: &str, steps: u64, chaos: bool) -> (BooksReport, Vec<String>, f64) {
    use nix::sys::signal::Signal;
    use rand::{Rng, SeedableRng};
    let (dir, cfg, out) = folder_with_demos(name, steps);
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let (cfg, o) = (cfg.to_str().unwrap().to_owned(), out.to_str().unwrap().to_owned());
    let client = |role: &str| -> Vec<String> {
        [role, "--run", name, "--config", &cfg, "--connect", &endpoint, "--mode", "client"]
            .map(String::from)
            .to_vec()
    };
    let mut args: Vec<Vec<String>> = vec![
        ["router", "--listen", &endpoint].map(String::from).to_vec(),
        [client("learner"), vec!["--out".into(), o.clone()]].concat(),
        [client("discriminator"), vec!["--out".into(), o.clone()]].concat(),
    ];
    for i in 0..3 {
        let report = dir.join(format!("actor-{i}.json")).to_str().unwrap().to_owned();
        args.push([client("actor"), vec!["--id".into(), i.to_string(), "--report".into(), report]].concat());
    }
    let start = |i: usize| {
        let log =
            std::fs::OpenOptions::new().create(true).append(true).open(dir.join(format!("{i}.log"))).unwrap();
        Command::new(env!("CARGO_BIN_EXE_mag"))
            .args(&args[i])
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap()
    };
    let mut procs: Vec<Child> = (0..args.len()).map(start).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut faults = Vec::new();
    let began = Instant::now();
    let mut next_fault = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(st) = procs[1].try_wait().unwrap() {
            assert!(st.success(), "the learner failed; see {}", dir.join("1.log").display());
            break;
        }
        assert!(began.elapsed() < Duration::from_secs(1800), "the run did not end in 30 min");
        // Restart what crashed (the supervisor's job, as `mag train` does it).
        for i in [0, 2, 3, 4, 5] {
            if let Some(st) = procs[i].try_wait().unwrap() {
                assert!(i != 0 || !st.success(), "the router exited on its own");
                if !st.success() {
                    procs[i] = start(i);
                }
            }
        }
        if chaos && Instant::now() >= next_fault {
            let pid = |p: &Child| p.id() as i32;
            let actor = 3 + rng.random_range(0..3usize);
            match rng.random_range(0..4) {
                0 => {
                    kill(pid(&procs[actor]));
                    procs[actor].wait().unwrap();
                    procs[actor] = start(actor);
                    faults.push(format!(
                        "{:.0} s: actor {} killed",
                        began.elapsed().as_secs_f64(),
                        actor - 3
                    ));
                }
                1 => {
                    signal(pid(&procs[actor]), Signal::SIGSTOP);
                    std::thread::sleep(Duration::from_secs(15));
                    signal(pid(&procs[actor]), Signal::SIGCONT);
                    faults.push(format!(
                        "{:.0} s: actor {} stopped 15 s",
                        began.elapsed().as_secs_f64(),
                        actor - 3
                    ));
                }
                2 => {
                    kill(pid(&procs[2]));
                    procs[2].wait().unwrap();
                    std::thread::sleep(Duration::from_secs(1));
                    procs[2] = start(2);
                    faults.push(format!("{:.0} s: discriminator killed", began.elapsed().as_secs_f64()));
                }
                _ => {
                    kill(pid(&procs[0]));
                    procs[0].wait().unwrap();
                    std::thread::sleep(Duration::from_secs(2));
                    procs[0] = start(0);
                    faults.push(format!("{:.0} s: router killed", began.elapsed().as_secs_f64()));
                }
            }
            next_fault = Instant::now() + Duration::from_secs(rng.random_range(8..=15));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut reports = Vec::new();
    for (i, p) in procs.iter_mut().enumerate().skip(3) {
        let t = Instant::now();
        while p.try_wait().unwrap().is_none() && t.elapsed() < Duration::from_secs(30) {
            std::thread::sleep(Duration::from_millis(100));
        }
        if p.try_wait().unwrap().is_none() {
            // Cut off (stopped, or its router down) through the whole drain, it never heard the
            // stop: its supervisor ends it, and what it published after the learner left is in
            // no books, so its report is not compared.
            signal(p.id() as i32, Signal::SIGTERM);
            p.wait().unwrap();
            faults.push(format!("end: actor {} never heard the stop; ended with SIGTERM", i - 3));
            continue;
        }
        if let Ok(text) = std::fs::read_to_string(dir.join(format!("actor-{}.json", i - 3))) {
            reports.push(serde_json::from_str(&text).unwrap());
        }
    }
    for p in procs.iter_mut().take(3) {
        let _ = p.kill();
        let _ = p.wait();
    }
    let books: BooksReport = json(&out.join("accounting.json"));
    assert_balanced(&books);
    assert_reports_agree(&books, &reports);
    let eval = dir.join("eval.json");
    let e = Command::new(env!("CARGO_BIN_EXE_mag"))
        .args(["eval", "--scene", "scene1", "--episodes", "20", "--policy"])
        .arg(out.join("policy.magpol"))
        .arg("--json")
        .arg(&eval)
        .output()
        .unwrap();
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let d = json::<EvalReport>(&eval).pooled.tracking.mean_distance;
    (books, faults, d)
}

/// The chaos run: random kills and stops of actors, the discriminator and the router through a
/// whole MAG run, against the same run without faults. The books match the actors' reports and
/// MAG's d is within 1.3 times the calm run's. About 20 minutes on 2 cores; `MAG_CHAOS_STEPS`
/// (default 200 000) sets the length: `cargo test --release --test runtime -- --ignored chaos
/// --nocapture`.
#[test]
#[ignore = "a long run; docs/reliability.md gives its last figures"]
fn chaos_leaves_the_books_matching_and_tracking_within_1_3_times_a_calm_run() {
    let steps = std::env::var("MAG_CHAOS_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(200_000);
    let (calm_books, _, calm) = chaos_run("calm", steps, false);
    let (books, faults, d) = chaos_run("chaos", steps, true);
    for f in &faults {
        eprintln!("fault at {f}");
    }
    let counts = |b: &BooksReport| {
        let a = &b.accounting;
        format!(
            "published {} steps, consumed {}, lost {}, expired {}, leases expired {}",
            a.published.steps, a.consumed.steps, a.lost.steps, a.expired.steps, a.leases_expired
        )
    };
    eprintln!("calm: d = {calm:.2} m; {}", counts(&calm_books));
    eprintln!("chaos: d = {d:.2} m after {} faults; {}", faults.len(), counts(&books));
    assert!(d <= 1.3 * calm, "d {d:.2} m under chaos, {calm:.2} m calm");
}

/// The compose run as docs/distributed.md documents it (`deploy/run.sh`), with the image built from
/// this build's binary: one of three actor containers is killed (`docker kill`) once the learner
/// has made two updates, with enough of the run left for its lease (10 s) to end (60 000 steps once
/// ended within it on an idle machine, before the lease could be booked). The run goes on
/// without it (its incarnation's lease ends and is booked), the learner finishes, and the command
/// returns 0 with the books balanced.
#[test]
fn a_compose_run_survives_a_killed_actor_container_and_the_documented_command_returns_0() {
    let able = common::runs("docker", &["info"]) && common::runs("docker-compose", &["version"]);
    if !common::capable("docker and docker-compose", able) {
        return;
    }
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let image =
        Command::new(repo.join("deploy/build-image.sh")).env("MAG_BIN", env!("CARGO_BIN_EXE_mag")).output();
    let image = image.unwrap();
    assert!(image.status.success(), "{}", String::from_utf8_lossy(&image.stderr));
    let id = std::process::id();
    let (run, project) = (format!("killed-actor-{id}"), format!("magtest{id}"));
    let out = repo.join("deploy/runs").join(&run);
    let file = repo.join("deploy/docker-compose.yml");
    let log = scratch("compose").join("run.log");
    let logged = std::fs::File::create(&log).unwrap();
    let compose = |cmd: &mut Command| {
        cmd.env("MAG_RUN", &run).env("MAG_STEPS", "150000").env("COMPOSE_PROJECT_NAME", &project);
    };
    let mut command = Command::new(repo.join("deploy/run.sh"));
    command.arg(&file).args(["--scale", "actor=3"]).stdout(logged.try_clone().unwrap()).stderr(logged);
    compose(&mut command);
    let mut child = command.spawn().unwrap();
    wait_for_updates(&out, 2, Duration::from_secs(300));
    let mut ps = Command::new("docker-compose");
    ps.arg("-f").arg(&file).args(["ps", "-q", "actor"]);
    compose(&mut ps);
    let ids = String::from_utf8(ps.output().unwrap().stdout).unwrap();
    let victim = ids.lines().next().expect("an actor container").to_owned();
    assert!(common::runs("docker", &["kill", &victim]), "docker kill {victim}");
    let t = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        let text = || std::fs::read_to_string(&log).unwrap_or_default();
        assert!(t.elapsed() < Duration::from_secs(600), "the compose run did not end:\n{}", text());
        std::thread::sleep(Duration::from_millis(500));
    };
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(status.success(), "deploy/run.sh returned {status}:\n{text}");
    let s: TrainingSummary = json(&out.join("learner-summary.json"));
    assert!(s.finished && s.env_steps >= 150_000, "{s:#?}");
    let books: BooksReport = json(&out.join("accounting.json"));
    assert_balanced(&books);
    assert!(books.accounting.leases_expired >= 1, "the killed actor's lease never ended: {books:#?}");
    let a = &books.accounting;
    eprintln!(
        "compose run with a killed actor: ended {} s after the kill, {} steps published, {} consumed, {} lost, {} expired, {} lease(s) expired",
        t.elapsed().as_secs(),
        a.published.steps,
        a.consumed.steps,
        a.lost.steps,
        a.expired.steps,
        a.leases_expired
    );
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_file(repo.join("deploy/runs").join(format!("{run}.log")));
}
