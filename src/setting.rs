//! `--set KEY=VALUE`: one setting of a run config given on the command line, as a dotted path
//! into the config's TOML and a TOML value (`ppo.learning_rate=1e-4`, `ppo.policy.hidden=[64,64]`,
//! `scene=scene3`: a value that is not TOML is taken as a string).

use std::fmt;
use std::str::FromStr;

/// Why a `--set` argument cannot be taken.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SettingError {
    #[error("'{0}' is not KEY=VALUE")]
    NoEquals(String),
    #[error("'{0}': an empty part of the path")]
    EmptyPart(String),
    #[error("{path}: '{at}' is a value, not a section")]
    NotASection { path: String, at: String },
}

/// One `--set`.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    /// The dotted path, split.
    pub path: Vec<String>,
    pub value: toml::Value,
}

impl FromStr for Setting {
    type Err = SettingError;

    fn from_str(arg: &str) -> Result<Self, SettingError> {
        let (key, raw) = arg.split_once('=').ok_or_else(|| SettingError::NoEquals(arg.into()))?;
        let path: Vec<String> = key.trim().split('.').map(str::to_owned).collect();
        if path.iter().any(String::is_empty) {
            return Err(SettingError::EmptyPart(key.into()));
        }
        let raw = raw.trim();
        let value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(raw.into()));
        Ok(Setting { path, value })
    }
}

impl fmt::Display for Setting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}={}", self.path.join("."), self.value)
    }
}

impl Setting {
    /// The dotted path.
    pub fn key(&self) -> String {
        self.path.join(".")
    }

    /// Writes the value into `table`, making the sections on its path that are missing.
    pub fn apply(&self, table: &mut toml::Table) -> Result<(), SettingError> {
        let (leaf, sections) = self.path.split_last().expect("a path has a part");
        let mut at = table;
        for (i, part) in sections.iter().enumerate() {
            let entry = at.entry(part.clone()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            at = entry.as_table_mut().ok_or_else(|| SettingError::NotASection {
                path: self.key(),
                at: self.path[..=i].join("."),
            })?;
        }
        at.insert(leaf.clone(), self.value.clone());
        Ok(())
    }
}

/// Every leaf of a TOML table as (dotted path, value); arrays are leaves.
pub fn leaves(table: &toml::Table) -> Vec<(String, toml::Value)> {
    fn walk(prefix: &str, t: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
        for (k, v) in t {
            let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match v {
                toml::Value::Table(sub) => walk(&path, sub, out),
                _ => out.push((path, v.clone())),
            }
        }
    }
    let mut out = Vec::new();
    walk("", table, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_toml_or_else_strings() {
        let s: Setting = "ppo.learning_rate=1e-4".parse().unwrap();
        assert_eq!(s.path, ["ppo", "learning_rate"]);
        assert_eq!(s.value, toml::Value::Float(1e-4));
        let s: Setting = "ppo.policy.hidden=[64, 64]".parse().unwrap();
        assert_eq!(s.value.as_array().map(Vec::len), Some(2));
        assert_eq!("scene=scene3".parse::<Setting>().unwrap().value, toml::Value::String("scene3".into()));
        assert_eq!("scene=\"a b\"".parse::<Setting>().unwrap().value, toml::Value::String("a b".into()));
        assert_eq!("seed=3".parse::<Setting>().unwrap().value, toml::Value::Integer(3));
        assert_eq!("ppo.gamma".parse::<Setting>(), Err(SettingError::NoEquals("ppo.gamma".into())));
        assert!(matches!("ppo..gamma=1".parse::<Setting>(), Err(SettingError::EmptyPart(_))));
    }

    #[test]
    fn a_setting_makes_its_sections_and_refuses_to_descend_into_a_value() {
        let mut t: toml::Table = toml::from_str("seed = 1\n").unwrap();
        "ppo.memory.size=128".parse::<Setting>().unwrap().apply(&mut t).unwrap();
        assert_eq!(t["ppo"]["memory"]["size"].as_integer(), Some(128));
        let e = "seed.x=1".parse::<Setting>().unwrap().apply(&mut t).unwrap_err();
        assert_eq!(e, SettingError::NotASection { path: "seed.x".into(), at: "seed".into() });
        let paths: Vec<String> = leaves(&t).into_iter().map(|(p, _)| p).collect();
        assert_eq!(paths, ["ppo.memory.size", "seed"]);
    }
}
