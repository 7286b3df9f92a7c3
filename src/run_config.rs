//! The run config (`configs/*.toml`): which algorithm, on which scene, for how long, and every
//! learner hyperparameter in its section. Command-line flags override the top-level values.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mag_discriminator::config::{GailConfig, TerminationRemedy};
use mag_learner::config::{PpoConfig, SacConfig};
use mag_learner::ppo::Signal;
use mag_learner::trainer::{Method, TrainerConfig};
use serde::{Deserialize, Serialize};

use crate::setting::Setting;

/// The training algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    /// PPO on the extrinsic reward only.
    Ppo,
    /// Soft actor-critic on the extrinsic reward.
    Sac,
    /// PPO on the extrinsic reward plus the GAIL reward, one environment (the paper's GAIL).
    Gail,
    /// GAIL with many vehicles sharing one policy and one discriminator (the paper's MAG).
    Mag,
}

impl Algorithm {
    /// Trained by the PPO learner.
    pub fn on_policy(self) -> bool {
        self != Algorithm::Sac
    }

    /// Needs the discriminator and expert demonstrations.
    pub fn uses_gail(self) -> bool {
        matches!(self, Algorithm::Gail | Algorithm::Mag)
    }
}

/// What the recorded expert episodes show.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum DemoMode {
    /// Training episodes of eq. (11): each ends at the capture.
    Training,
    /// The task of the tracking test: the expert reaches the target and keeps following it
    /// until the training step limit, so the demonstrations also show what to do after a capture.
    Tracking,
}

impl DemoMode {
    pub fn env_mode(self, sc: &mag_sim::config::SceneConfig) -> mag_sim::auv_env::Mode {
        match self {
            DemoMode::Training => mag_sim::auv_env::Mode::Training,
            DemoMode::Tracking => mag_sim::auv_env::Mode::Tracking { steps: sc.episode.max_steps },
        }
    }
}

/// One training run.
#[derive(documented::DocumentedFields, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// `ppo`, `sac`, `gail` or `mag`. Required.
    pub algorithm: Algorithm,
    /// Built-in scene name or scene TOML path. Default `scene1`.
    #[serde(default = "default_scene")]
    pub scene: String,
    /// Env steps to train for. Default 100000 (the paper).
    #[serde(default = "default_steps")]
    pub steps: u64,
    /// Run seed: weights, episodes and sampling all derive from it. Default 1.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Actor processes of `mag train` (each with one environment). Default 1.
    #[serde(default = "default_envs")]
    pub actors: u32,
    /// Environments stepped together (in-process runs). Default 1.
    #[serde(default = "default_envs")]
    pub envs: u32,
    /// Updates between checkpoints (SAC: thousands of updates). Default 10.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
    /// Demonstration files (`mag demo`) for `gail` and `mag`. Empty: `demo_episodes` expert
    /// episodes are recorded into the run folder when the run starts. Default empty.
    #[serde(default)]
    pub demos: Vec<PathBuf>,
    /// Expert episodes recorded when `demos` is empty. Default 20.
    #[serde(default = "default_demo_episodes")]
    pub demo_episodes: u32,
    /// `tracking` or `training`: what the recorded expert episodes show. Default `tracking`.
    #[serde(default = "default_demo_mode")]
    pub demo_mode: DemoMode,
    /// Standard deviation of the noise added to the expert's actions while recording (the
    /// recorded action stays the expert's; see `mag demo --noise`). Default 0.
    #[serde(default)]
    pub demo_noise: f32,
    /// Where the recorded expert episodes start (`far`, `near`, `mixed`) instead of the scene's
    /// `[episode] start`, which the training episodes keep. Default: the scene's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub demo_start: Option<mag_sim::config::Start>,
    /// PPO hyperparameters (`ppo`, `gail`, `mag`); `max_steps` 0 means the run's `steps`.
    #[serde(default)]
    pub ppo: PpoConfig,
    /// Discriminator hyperparameters (`gail`, `mag`).
    #[serde(default)]
    pub gail: GailConfig,
    /// SAC hyperparameters.
    #[serde(default)]
    pub sac: SacConfig,
    /// Periodic evaluation during training, which keeps the best policy (`mag learn`).
    #[serde(default)]
    pub eval: EvalConfig,
}

/// The `[eval]` section: every `every` updates the policy is tested from the scene's test starts
/// on validation seeds (never those of the final test) and the best so far is kept as
/// `policy-best.magpol` beside the last, as rl-zoo's evaluation callback does.
#[derive(documented::DocumentedFields, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Updates between two evaluations (SAC: thousands of updates, as `checkpoint_every`); 0
    /// turns them off. Default 0.
    pub every: u64,
    /// Episodes of each evaluation (AUV scenes: from the scene's `test_start`). Default 5.
    pub episodes: u32,
    /// Steps per evaluation episode (AUV scenes; Pendulum runs its own length). Default 1000.
    pub steps: u32,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self { every: 0, episodes: 5, steps: 1000 }
    }
}

fn default_scene() -> String {
    "scene1".into()
}
fn default_steps() -> u64 {
    100_000
}
fn default_seed() -> u64 {
    1
}
fn default_envs() -> u32 {
    1
}
fn default_checkpoint_every() -> u64 {
    10
}
fn default_demo_episodes() -> u32 {
    20
}
fn default_demo_mode() -> DemoMode {
    DemoMode::Tracking
}

/// Command-line values that replace the config's: `--set`s first, in order, then the named
/// top-level flags.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    pub sets: Vec<Setting>,
    pub algorithm: Option<Algorithm>,
    pub scene: Option<String>,
    pub steps: Option<u64>,
    pub seed: Option<u64>,
    pub envs: Option<u32>,
    pub actors: Option<u32>,
}

impl RunConfig {
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        Self::load_with(path, &Overrides::default())
    }

    /// Reads a config and applies `o` before the values that default to the run's own are
    /// filled in and everything is checked.
    pub fn load_with(path: &Path, o: &Overrides) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading config {}", path.display()))?;
        Self::parse_with(&text, &path.display().to_string(), o)
    }

    #[cfg(test)]
    pub fn parse(text: &str, origin: &str) -> anyhow::Result<Self> {
        Self::parse_with(text, origin, &Overrides::default())
    }

    pub fn parse_with(text: &str, origin: &str, o: &Overrides) -> anyhow::Result<Self> {
        let mut cfg: RunConfig = toml::from_str(text).with_context(|| format!("config {origin}"))?;
        if !o.sets.is_empty() {
            // Set on the config with its defaults filled in: a `--set sac.actor.activation=relu`
            // into a file without `[sac.actor]` keeps the actor's other values as they were.
            let mut table = toml::Table::try_from(&cfg).expect("a run config serialises");
            for s in &o.sets {
                s.apply(&mut table).map_err(|e| anyhow::anyhow!("--set {e}"))?;
                cfg = table.clone().try_into().map_err(|e| anyhow::anyhow!("--set {s}: {e}"))?;
            }
        }
        cfg.algorithm = o.algorithm.unwrap_or(cfg.algorithm);
        cfg.scene = o.scene.clone().unwrap_or(cfg.scene);
        cfg.steps = o.steps.unwrap_or(cfg.steps);
        cfg.seed = o.seed.unwrap_or(cfg.seed);
        cfg.envs = o.envs.unwrap_or(cfg.envs);
        cfg.actors = o.actors.unwrap_or(cfg.actors);
        cfg.resolve();
        cfg.validate().with_context(|| format!("config {origin} (with the command-line overrides)"))?;
        Ok(cfg)
    }

    /// Fills values that default to the run's own (the schedules' length).
    pub fn resolve(&mut self) {
        if self.ppo.max_steps == 0 {
            self.ppo.max_steps = self.steps;
        }
    }

    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(self.steps >= 1, "steps: must be at least 1");
        anyhow::ensure!((1..=1024).contains(&self.envs), "envs: {} is not in 1..=1024", self.envs);
        anyhow::ensure!((1..=256).contains(&self.actors), "actors: {} is not in 1..=256", self.actors);
        anyhow::ensure!(self.checkpoint_every >= 1, "checkpoint_every: must be at least 1");
        anyhow::ensure!(
            self.eval.every == 0 || (self.eval.episodes >= 1 && self.eval.steps >= 1),
            "eval: episodes and steps must be at least 1 when every is set"
        );
        if self.algorithm.on_policy() {
            self.ppo.validate("ppo")?;
            anyhow::ensure!(
                self.ppo.bc_strength == 0.0 || self.algorithm.uses_gail(),
                "ppo.bc_strength: behavioural cloning needs demonstrations, which only gail and mag runs have"
            );
        } else {
            self.sac.validate("sac")?;
        }
        if self.algorithm.uses_gail() {
            self.gail.validate("gail")?;
            anyhow::ensure!(
                self.demo_episodes >= 1 || !self.demos.is_empty(),
                "demo_episodes: must be at least 1"
            );
            anyhow::ensure!(
                self.demo_noise.is_finite() && (0.0..=2.0).contains(&self.demo_noise),
                "demo_noise: {} is not in [0, 2]",
                self.demo_noise
            );
        }
        Ok(())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("run config serialises")
    }

    /// What the trainer of this run trains, for how long, and how often it checkpoints.
    pub fn trainer(&self) -> TrainerConfig {
        let method = if self.algorithm.on_policy() {
            Method::Ppo { cfg: self.ppo.clone(), signals: self.signals() }
        } else {
            Method::Sac(self.sac.clone())
        };
        TrainerConfig { method, steps: self.steps, checkpoint_every: self.checkpoint_every, seed: self.seed }
    }

    /// The reward signals of a PPO run: the extrinsic reward, and GAIL's when it is used.
    fn signals(&self) -> Vec<Signal> {
        let mut s =
            vec![Signal { name: "extrinsic".into(), gamma: self.ppo.gamma, bootstrap_terminals: false }];
        if self.algorithm.uses_gail() {
            s.push(Signal {
                name: "gail".into(),
                gamma: self.gail.gamma,
                bootstrap_terminals: self.gail.termination_remedy == TerminationRemedy::BootstrapTerminals,
            });
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_config_parses() {
        for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs")).unwrap() {
            let path = entry.unwrap().path();
            RunConfig::load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        }
    }

    #[test]
    fn unknown_keys_and_bad_values_name_where() {
        let e = RunConfig::parse("algorithm = \"ppo\"\n[ppo]\nbuffer = 3\n", "t.toml").unwrap_err();
        assert!(format!("{e:#}").contains("buffer"), "{e:#}");
        let e = RunConfig::parse("algorithm = \"ppo\"\n[ppo]\ngamma = 2.0\n", "t.toml").unwrap_err();
        assert!(format!("{e:#}").contains("ppo.gamma") && format!("{e:#}").contains("t.toml"), "{e:#}");
        let e = RunConfig::parse("algorithm = \"dqn\"\n", "t.toml").unwrap_err();
        assert!(format!("{e:#}").contains("dqn"), "{e:#}");
        let e = RunConfig::parse("algorithm = \"mag\"\ndemo_start = \"sideways\"\n", "t.toml").unwrap_err();
        assert!(format!("{e:#}").contains("sideways"), "{e:#}");
        let near = RunConfig::parse("algorithm = \"mag\"\ndemo_start = \"near\"\n", "t.toml").unwrap();
        assert_eq!(near.demo_start, Some(mag_sim::config::Start::Near));
    }

    fn with_sets(text: &str, sets: &[Setting]) -> anyhow::Result<RunConfig> {
        RunConfig::parse_with(text, "t.toml", &Overrides { sets: sets.to_vec(), ..Overrides::default() })
    }

    /// Every leaf of every shipped config, set on the command line to its own value and to a
    /// changed one, lands in the recorded `config.toml` (`to_toml`) at its path.
    #[test]
    fn every_set_path_of_the_shipped_configs_round_trips_into_the_recorded_config() {
        let (mut changed, mut refused) = (0, 0);
        for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/runs")).unwrap() {
            let path = entry.unwrap().path();
            let text = std::fs::read_to_string(&path).unwrap();
            let cfg = RunConfig::parse(&text, "t.toml").unwrap();
            let recorded = |c: &RunConfig, key: &str| {
                let t: toml::Table = toml::from_str(&c.to_toml()).unwrap();
                key.split('.').try_fold(toml::Value::Table(t), |v, k| v.get(k).cloned())
            };
            for (key, value) in crate::setting::leaves(&toml::Table::try_from(&cfg).unwrap()) {
                let same: Setting = format!("{key}={value}").parse().unwrap();
                let got =
                    with_sets(&text, &[same]).unwrap_or_else(|e| panic!("{}: {key}: {e:#}", path.display()));
                assert_eq!(got, cfg, "{}: {key}={value}", path.display());
                let other = match &value {
                    toml::Value::Integer(i) => toml::Value::Integer(i + 1),
                    toml::Value::Float(f) => toml::Value::Float(f * 0.5),
                    toml::Value::Boolean(b) => toml::Value::Boolean(!b),
                    _ => continue,
                };
                match with_sets(
                    &text,
                    &[Setting { path: key.split('.').map(str::to_owned).collect(), value: other.clone() }],
                ) {
                    Ok(c) => {
                        assert_eq!(recorded(&c, &key), Some(other), "{}: {key}", path.display());
                        changed += 1;
                    }
                    // A changed value may break a rule between fields; it is then named.
                    Err(e) => {
                        assert!(format!("{e:#}").contains(key.rsplit('.').next().unwrap()), "{key}: {e:#}");
                        refused += 1;
                    }
                }
            }
        }
        assert!(changed > 10 * refused, "{changed} changed values taken, {refused} refused");
    }

    #[test]
    fn a_set_with_a_typo_or_a_bad_value_is_refused_with_its_path() {
        let text = "algorithm = \"ppo\"\n";
        let set = |s: &str| with_sets(text, &[s.parse().unwrap()]).map_err(|e| format!("{e:#}"));
        assert!(set("ppo.learning_rat=1").unwrap_err().contains("--set ppo.learning_rat=1"));
        assert!(set("ppo.learning_rate=fast").unwrap_err().contains("ppo.learning_rate"));
        assert!(set("ppo.gamma=2").unwrap_err().contains("ppo.gamma"));
        assert!(set("stepz=3").unwrap_err().contains("stepz"));
        assert!(set("steps.x=3").unwrap_err().contains("'steps' is a value"));
        let c = set("ppo.policy.hidden=[64, 32]").unwrap();
        assert_eq!(c.ppo.policy.hidden, [64, 32]);
        let later = with_sets(text, &["seed=4".parse().unwrap(), "seed=5".parse().unwrap()]).unwrap();
        assert_eq!(later.seed, 5, "the last --set of a path wins");
        let flag = RunConfig::parse_with(
            text,
            "t.toml",
            &Overrides { sets: vec!["seed=4".parse().unwrap()], seed: Some(9), ..Overrides::default() },
        )
        .unwrap();
        assert_eq!(flag.seed, 9, "a named flag wins over --set");
    }
}
