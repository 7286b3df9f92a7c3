//! `mag bench runtime`: whole `mag train` runs as a user starts them, timed from their own
//! summaries (the machine's two cores are shared by every process of a run).

use std::path::Path;
use std::process::Command;

fn train(
    config: &str,
    steps: u64,
    actors: u32,
    sample_only: bool,
    out: &Path,
) -> anyhow::Result<serde_json::Value> {
    let _ = std::fs::remove_dir_all(out);
    let exe = std::env::current_exe()?;
    let mut cmd = Command::new(exe);
    cmd.args(["train", "--config", config, "--steps", &steps.to_string(), "--actors", &actors.to_string()])
        .args(["--eval-episodes", "0", "--out"])
        .arg(out);
    if sample_only {
        cmd.arg("--sample-only");
    }
    let o = cmd.output()?;
    anyhow::ensure!(o.status.success(), "mag train failed: {}", String::from_utf8_lossy(&o.stderr));
    Ok(serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?)
}

pub fn run(steps: u64, out: &Path) -> anyhow::Result<()> {
    anyhow::ensure!(steps >= 4096, "--steps must be at least 4096");
    std::fs::create_dir_all(out)?;
    let ppo = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/ppo-scene1.toml");
    let gail = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/gail-scene1.toml");
    let mag = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/mag-scene1.toml");
    println!("bench runtime: scene 1, {steps} env steps per run, mag train on loopback, 2 cores");
    println!("  {:<8} {:>22} {:>22}", "actors", "sampling only (steps/s)", "PPO training (steps/s)");
    for actors in [1u32, 2, 4, 8] {
        let s = train(ppo, steps, actors, true, &out.join(format!("sample-{actors}")))?;
        let t = train(ppo, steps, actors, false, &out.join(format!("ppo-{actors}")))?;
        println!(
            "  {actors:<8} {:>22.0} {:>22.0}",
            s["steps_per_s"].as_f64().unwrap_or(f64::NAN),
            t["steps_per_s"].as_f64().unwrap_or(f64::NAN)
        );
    }
    println!("  {:<26} {:>8} {:>14} {:>14}", "algorithm", "actors", "learner wall s", "run wall s");
    for (name, config, actors) in [("PPO", ppo, 1u32), ("GAIL", gail, 1), ("MAG", mag, 8)] {
        let s = train(config, steps, actors, false, &out.join(format!("{name}-100k")))?;
        println!(
            "  {name:<26} {actors:>8} {:>14.1} {:>14.1}",
            s["wall_time_s"].as_f64().unwrap_or(f64::NAN),
            s["run_wall_time_s"].as_f64().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}
