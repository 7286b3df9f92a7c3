//! What `mag learn` learns for a fixed seed, against hashes recorded from the code before the
//! processes became types and the simulator its own crate (issue 48, recorded at 2cf122e): a
//! change that alters a single weight bit of these runs changes what every run learns, and
//! must say so by updating the hashes with its reason.

use std::path::{Path, PathBuf};
use std::process::Command;

use mag_protocol::hash::fnv1a64;

/// A shipped run config, with `extra` appended (a section the shipped file does not have).
fn config(dir: &Path, shipped: &str, extra: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/runs").join(shipped);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let out = dir.join(shipped);
    std::fs::write(&out, text + extra).unwrap();
    out
}

/// Hash of the policy file `mag learn` writes for `cfg` over `steps` env steps, seed 3.
fn learned(cfg: &Path, steps: u64, out: &Path) -> u64 {
    let o = Command::new(env!("CARGO_BIN_EXE_mag"))
        .args(["learn", "--config", cfg.to_str().unwrap(), "--seed", "3", "--steps", &steps.to_string()])
        .args(["--eval-episodes", "0", "--out", out.to_str().unwrap()])
        .output()
        .expect("mag runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    fnv1a64(&std::fs::read(out.join("policy.magpol")).unwrap())
}

#[test]
fn mag_learn_reaches_the_recorded_weights_for_a_fixed_seed() {
    let dir = std::env::temp_dir().join(format!("mag-weights-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // MAG (PPO, GAIL, cloning; 8 environments), PPO with gSDE, PPO with memory, SAC (warm-up
    // and updates).
    let memory = "\n[ppo.memory]\nsize = 32\nsequence_length = 16\n";
    let runs = [
        ("mag", config(&dir, "mag-scene1.toml", ""), 4096, 0xfe85_2cc8_1b1f_417d),
        ("ppo-gsde", config(&dir, "ppo-pendulum-gsde.toml", ""), 4096, 0x598e_cb74_13be_ea4e),
        ("ppo-memory", config(&dir, "ppo-pendulum.toml", memory), 8192, 0x6b7a_4090_0ae6_df47),
        ("sac", config(&dir, "sac-pendulum.toml", ""), 1300, 0x23d4_bba4_467f_8236),
    ];
    let got: Vec<(&str, u64)> =
        runs.iter().map(|(name, cfg, steps, _)| (*name, learned(cfg, *steps, &dir.join(name)))).collect();
    let recorded: Vec<(&str, u64)> = runs.iter().map(|(name, _, _, hash)| (*name, *hash)).collect();
    assert_eq!(got, recorded, "policy file hashes (name, fnv1a64) differ from the recorded ones");
    let _ = std::fs::remove_dir_all(&dir);
}
