//! `mag config show`: a run config resolved (every default filled in, `--set`s applied) and
//! printed as TOML, each field above its documentation, the doc comment of the struct that holds it.

use std::path::PathBuf;

use clap::Args;
use documented::DocumentedFields;
use mag_discriminator::config::{GailConfig, VailConfig};
use mag_learner::config::{MemoryConfig, NetConfig, PpoConfig, SacConfig};

use crate::run_config::{EvalConfig, Overrides, RunConfig};
use crate::setting::Setting;

#[derive(Args, Debug)]
pub struct ShowArgs {
    /// Run config (TOML); see `configs/runs/`.
    #[arg(long)]
    config: PathBuf,
    /// Sets a value before the config is checked: a dotted path and a TOML value, e.g.
    /// `ppo.learning_rate=1e-4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<Setting>,
}

pub fn show(a: ShowArgs) -> anyhow::Result<()> {
    let cfg = RunConfig::load_with(&a.config, &Overrides { sets: a.sets, ..Overrides::default() })?;
    print!("{}", documented_toml(&cfg));
    Ok(())
}

/// The documentation of the field at a dotted path of a run config, if the path is one.
pub fn field_doc(path: &[&str]) -> Option<&'static str> {
    match path {
        [f] => RunConfig::get_field_docs(f).ok(),
        ["ppo", "policy" | "critic", f] | ["sac", "actor" | "critic", f] | ["gail", "net", f] => {
            NetConfig::get_field_docs(f).ok()
        }
        ["ppo", "memory", f] => MemoryConfig::get_field_docs(f).ok(),
        ["gail", "vail", f] => VailConfig::get_field_docs(f).ok(),
        ["eval", f] => EvalConfig::get_field_docs(f).ok(),
        ["ppo", f] => PpoConfig::get_field_docs(f).ok(),
        ["sac", f] => SacConfig::get_field_docs(f).ok(),
        ["gail", f] => GailConfig::get_field_docs(f).ok(),
        _ => None,
    }
}

/// The config as TOML with every field's documentation as comments above it.
pub fn documented_toml(cfg: &RunConfig) -> String {
    let table = toml::Table::try_from(cfg).expect("a run config serialises");
    let mut out = String::new();
    write_table(&mut out, &[], &table);
    out
}

fn write_table(out: &mut String, at: &[&str], table: &toml::Table) {
    let (sections, values): (Vec<_>, Vec<_>) = table.iter().partition(|(_, v)| v.is_table());
    for (k, v) in values {
        comment(out, &[at, &[k.as_str()]].concat());
        let mut one = toml::Table::new();
        one.insert(k.clone(), v.clone());
        out.push_str(&toml::to_string(&one).expect("a value serialises"));
    }
    for (k, v) in sections {
        let path = [at, &[k.as_str()]].concat();
        out.push('\n');
        comment(out, &path);
        out.push_str(&format!("[{}]\n", path.join(".")));
        write_table(out, &path, v.as_table().expect("partitioned on is_table"));
    }
}

fn comment(out: &mut String, path: &[&str]) {
    for line in field_doc(path).unwrap_or("(undocumented)").lines() {
        out.push_str(&format!("# {}\n", line.trim()).replace("# \n", "#\n"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field of every shipped config has its documentation found, and what is printed
    /// reads back as the same config.
    #[test]
    fn every_field_of_the_shipped_configs_is_documented_and_the_print_reads_back() {
        for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs")).unwrap() {
            let path = entry.unwrap().path();
            let cfg = RunConfig::load(&path).unwrap();
            let table = toml::Table::try_from(&cfg).unwrap();
            for (key, _) in crate::setting::leaves(&table) {
                let parts: Vec<&str> = key.split('.').collect();
                assert!(field_doc(&parts).is_some(), "{}: {key} has no documentation", path.display());
            }
            let printed = documented_toml(&cfg);
            assert!(!printed.contains("(undocumented)"), "{}", path.display());
            let back: RunConfig = toml::from_str(&printed).unwrap();
            assert_eq!(back, cfg, "{}", path.display());
        }
    }
}
