//! `mag inspect`: check a file and summarise what it holds.

use std::path::PathBuf;

use clap::Args;
use mag_protocol::demo::Demonstrations;

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// A demonstration file written by `mag demo`.
    file: PathBuf,
}

pub fn run(a: InspectArgs) -> anyhow::Result<()> {
    let d = Demonstrations::read(&a.file)?;
    let h = &d.header;
    let captures = d.terminated.iter().zip(&d.rewards).filter(|(t, r)| **t && **r > 0.0).count();
    let total: f64 = d.rewards.iter().map(|&r| f64::from(r)).sum();
    let episodes = d.episodes();
    println!("{}: demonstrations, format version {}", a.file.display(), mag_protocol::demo::FORMAT_VERSION);
    println!("  scene '{}' (config hash {:016x})", h.scene, h.scene_hash);
    println!("  observation size {}, action size {}", h.obs_dim, h.act_dim);
    println!(
        "  {} episodes, {} steps, {} ended by a capture, mean return {:.4}",
        episodes,
        d.len(),
        captures,
        total / episodes as f64
    );
    Ok(())
}
