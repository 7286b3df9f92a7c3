//! Scenes by name or file: the built-in `configs/*.toml` are compiled in, so the binary works
//! from any directory; a path to a TOML file of the same form selects a custom scene.

use std::path::{Path, PathBuf};

use mag_protocol::hash::fnv1a64;

use crate::config::{InvalidField, SceneConfig};
use crate::pendulum::PendulumConfig;

/// The built-in scenes: name and TOML text.
pub const BUILTIN: [(&str, &str); 5] = [
    ("scene1", include_str!("../../configs/scene1.toml")),
    ("scene2", include_str!("../../configs/scene2.toml")),
    ("scene2-strong", include_str!("../../configs/scene2-strong.toml")),
    ("scene3", include_str!("../../configs/scene3.toml")),
    ("pendulum", include_str!("../../configs/pendulum.toml")),
];

/// A resolved scene: which environment, with which parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum Scene {
    Auv(Box<SceneConfig>),
    Pendulum(PendulumConfig),
}

/// A scene that could not be loaded, with where it came from.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error(
        "unknown scene '{0}': give a built-in name (scene1, scene2, scene2-strong, scene3, pendulum) or a path to a TOML file"
    )]
    Unknown(String),
    #[error("scene file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("scene {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("scene {origin}: {source}")]
    Invalid {
        origin: String,
        #[source]
        source: InvalidField,
    },
}

impl Scene {
    /// A built-in scene by name, or a TOML file when `name_or_path` names an existing file or
    /// ends in `.toml`.
    pub fn load(name_or_path: &str) -> Result<Self, SceneError> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::from_toml(text, &format!("'{name_or_path}' (built in)"));
        }
        let path = Path::new(name_or_path);
        if path.is_file() || path.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(path)
                .map_err(|source| SceneError::Io { path: path.to_owned(), source })?;
            return Self::from_toml(&text, &path.display().to_string());
        }
        Err(SceneError::Unknown(name_or_path.to_owned()))
    }

    /// Parses a scene from TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, SceneError> {
        let parse = |message: String| SceneError::Parse { origin: origin.to_owned(), message };
        let mut table: toml::Table = toml::from_str(text).map_err(|e| parse(e.to_string()))?;
        let kind = match table.remove("kind") {
            None => "auv".to_owned(),
            Some(toml::Value::String(s)) => s,
            Some(other) => return Err(parse(format!("kind must be a string, got {other}"))),
        };
        let invalid = |source| SceneError::Invalid { origin: origin.to_owned(), source };
        match kind.as_str() {
            "auv" => {
                let cfg: SceneConfig = table.try_into().map_err(|e| parse(e.to_string()))?;
                cfg.validate().map_err(invalid)?;
                Ok(Scene::Auv(Box::new(cfg)))
            }
            "pendulum" => {
                let cfg: PendulumConfig = table.try_into().map_err(|e| parse(e.to_string()))?;
                cfg.validate().map_err(invalid)?;
                Ok(Scene::Pendulum(cfg))
            }
            other => Err(parse(format!("unknown kind '{other}' (expected \"auv\" or \"pendulum\")"))),
        }
    }

    /// The scene's name.
    pub fn name(&self) -> &str {
        match self {
            Scene::Auv(c) => &c.name,
            Scene::Pendulum(c) => &c.name,
        }
    }

    /// The resolved config as TOML, every field explicit.
    pub fn to_toml(&self) -> String {
        let (kind, body) = match self {
            Scene::Auv(c) => ("auv", toml::to_string(c.as_ref())),
            Scene::Pendulum(c) => ("pendulum", toml::to_string(c)),
        };
        format!("kind = \"{kind}\"\n{}", body.expect("scene configs serialise to TOML"))
    }

    /// A stable hash of the resolved config: demonstrations carry it so that data recorded in
    /// another scene, or with other physics, is refused.
    pub fn config_hash(&self) -> u64 {
        fnv1a64(self.to_toml().as_bytes())
    }

    /// The AUV config, or an error naming the scene when it is not an AUV scene.
    pub fn auv(&self) -> Result<&SceneConfig, SceneError> {
        match self {
            Scene::Auv(c) => Ok(c),
            Scene::Pendulum(c) => Err(SceneError::Parse {
                origin: format!("'{}'", c.name),
                message: "this command needs an AUV scene (kind = \"auv\")".into(),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_scenes_load_and_differ() {
        let s1 = Scene::load("scene1").unwrap();
        let s2 = Scene::load("scene2").unwrap();
        let s3 = Scene::load("scene3").unwrap();
        assert!(!s1.auv().unwrap().current.enabled);
        assert!(s2.auv().unwrap().current.enabled);
        assert_eq!(s3.auv().unwrap().obstacles.len(), 4);
        assert_ne!(s1.config_hash(), s3.config_hash());
        assert!(matches!(Scene::load("pendulum").unwrap(), Scene::Pendulum(_)));
    }

    #[test]
    fn resolved_toml_round_trips_to_the_same_hash() {
        for (name, _) in BUILTIN {
            let s = Scene::load(name).unwrap();
            let back = Scene::from_toml(&s.to_toml(), "round trip").unwrap();
            assert_eq!(back, s);
            assert_eq!(back.config_hash(), s.config_hash());
        }
    }

    #[test]
    fn unknown_fields_and_bad_values_are_errors_naming_the_origin() {
        let e = Scene::from_toml("[target]\nspeeed = 1.0\n", "t.toml").unwrap_err().to_string();
        assert!(e.contains("t.toml") && e.contains("speeed"), "{e}");
        let e = Scene::from_toml("[target]\nspeed = -1.0\n", "t.toml").unwrap_err().to_string();
        assert!(e.contains("target.speed"), "{e}");
        let e = Scene::from_toml("kind = \"boat\"\n", "t.toml").unwrap_err().to_string();
        assert!(e.contains("boat"), "{e}");
        assert!(matches!(Scene::load("nope"), Err(SceneError::Unknown(_))));
        let e = Scene::load("/nonexistent/x.toml").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/x.toml"), "{e}");
    }
}
