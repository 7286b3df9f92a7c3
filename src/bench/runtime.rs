//! `mag bench runtime`: whole `mag train` runs as a user starts them, timed from their own
//! summaries (the machine's two cores are shared by every process of a run).

use std::path::Path;
use std::process::Command;

use crate::summary::RunSummary;

fn train(config: &str, steps: u64, actors: u32, sample_only: bool, out: &Path) -> anyhow::Result<RunSummary> {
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
    Ok(mag_protocol::run_dir::read_json(&mag_protocol::run_dir::RunDir::new(out).summary())?)
}

pub fn run(steps: u64, out: &Path) -> anyhow::Result<()> {
    anyhow::ensure!(steps >= 4096, "--steps must be at least 4096");
    std::fs::create_dir_all(out)?;
    let ppo = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/ppo-scene1.toml");
    let gail = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/gail-scene1.toml");
    let mag = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs/mag-scene1.toml");
    println!("bench runtime: scene 1, {steps} env steps per run, mag train on loopback, 2 cores");
    let mut sampling = crate::table::new(&["actors", "sampling only (sps)", "PPO training (sps)"]);
    for actors in [1u32, 2, 4, 8] {
        let s = train(ppo, steps, actors, true, &out.join(format!("sample-{actors}")))?;
        let t = train(ppo, steps, actors, false, &out.join(format!("ppo-{actors}")))?;
        sampling.add_row(vec![
            actors.to_string(),
            format!("{:.0}", s.training.sps),
            format!("{:.0}", t.training.sps),
        ]);
    }
    println!("{sampling}");
    let mut runs = crate::table::new(&["algorithm", "actors", "learner wall_time_s", "run_wall_time_s"]);
    for (name, config, actors) in [("PPO", ppo, 1u32), ("GAIL", gail, 1), ("MAG", mag, 8)] {
        let s = train(config, steps, actors, false, &out.join(format!("{name}-100k")))?;
        runs.add_row(vec![
            name.to_string(),
            actors.to_string(),
            format!("{:.1}", s.training.wall_time_s),
            format!("{:.1}", s.runtime.as_ref().map_or(f64::NAN, |r| r.run_wall_time_s)),
        ]);
    }
    println!("{runs}");
    Ok(())
}
