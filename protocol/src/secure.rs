//! A secure run: the files `mag certs` writes into one folder, the Zenoh settings each process
//! makes of them, and the router's access rules.
//!
//! Every process of a secure run is a Zenoh client of one router and opens its session over TLS
//! with a certificate of the run's own authority (mutual TLS) and a user name and password; the
//! router admits no other link and lets each principal put, subscribe, query, answer and declare
//! liveliness on exactly the keys its role needs ([`Grants`]), denying everything else. The
//! subjects of the rules are matched by certificate common name *and* user name, so a stolen
//! password alone gives nothing.
//!
//! | file | what it holds | secret (0600) |
//! |---|---|---|
//! | `ca.pem` | the run's certificate authority, which every process trusts | no |
//! | `ca.key` | the authority's key: keep it off the run's hosts | yes |
//! | `<principal>.pem`, `<principal>.key` | its certificate (common name: the principal's name) and key | the key |
//! | `<principal>.password` | its Zenoh password (user name: the principal's name) | yes |
//! | `passwords` | the router's `user:password` dictionary | yes |
//! | `<principal>.json5` | the same settings as a Zenoh config file, for clients other than `mag` (Python, `zenohd`) | a client's (it holds the password) |

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::keys::ROOT;

/// The link of a secure run: QUIC, which is TLS 1.3 with the certificates and settings of
/// zenoh's `transport/link/tls` section. Not zenoh's `tls` link: in zenoh 1.10.2 it reads and
/// writes one rustls stream from two tasks at once (eclipse-zenoh/zenoh#2557, unsound), and here
/// it corrupted the learner's heap within seconds in 2 of 3 runs (an abort in rustls). QUIC keeps
/// a send and a receive stream apart.
pub const PROTOCOL: &str = "quic";

/// Who opens a session in a secure run: a certificate, a password and a set of access rules each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Principal {
    Router,
    Learner,
    Discriminator,
    Actor,
    /// `mag monitor`, the supervisor of `mag train`, and any dashboard: reads metrics and membership.
    Monitor,
    /// A vehicle (or its bridge) that `mag drive` steers: sends observations, reads commands.
    Vehicle,
    /// `mag drive`: answers vehicles' observations with commands.
    Controller,
}

impl Principal {
    pub const ALL: [Principal; 7] = [
        Principal::Router,
        Principal::Learner,
        Principal::Discriminator,
        Principal::Actor,
        Principal::Monitor,
        Principal::Vehicle,
        Principal::Controller,
    ];

    /// Its name: certificate common name, Zenoh user name, file stem, ACL subject.
    pub fn name(self) -> &'static str {
        match self {
            Principal::Router => "router",
            Principal::Learner => "learner",
            Principal::Discriminator => "discriminator",
            Principal::Actor => "actor",
            Principal::Monitor => "monitor",
            Principal::Vehicle => "vehicle",
            Principal::Controller => "controller",
        }
    }
}

impl std::fmt::Display for Principal {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a secure folder lacks, or holds that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum SecureError {
    #[error("--secure {dir}: {file} is missing (make the folder with `mag certs --out {dir}`)")]
    Missing { dir: String, file: String },
    #[error("--secure: reading {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("--secure: {path} is empty")]
    EmptyPassword { path: String },
}

/// The folder of a secure run's files (see the module's table).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SecureDir(PathBuf);

impl SecureDir {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self(dir.into())
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    pub fn ca_cert(&self) -> PathBuf {
        self.0.join("ca.pem")
    }

    pub fn ca_key(&self) -> PathBuf {
        self.0.join("ca.key")
    }

    pub fn cert(&self, p: Principal) -> PathBuf {
        self.0.join(format!("{p}.pem"))
    }

    pub fn key(&self, p: Principal) -> PathBuf {
        self.0.join(format!("{p}.key"))
    }

    pub fn password(&self, p: Principal) -> PathBuf {
        self.0.join(format!("{p}.password"))
    }

    pub fn dictionary(&self) -> PathBuf {
        self.0.join("passwords")
    }

    pub fn config(&self, p: Principal) -> PathBuf {
        self.0.join(format!("{p}.json5"))
    }

    /// The files `p` opens its session with.
    fn needed(&self, p: Principal) -> Vec<PathBuf> {
        let mut files = vec![self.ca_cert(), self.cert(p), self.key(p)];
        files.push(if p == Principal::Router { self.dictionary() } else { self.password(p) });
        files
    }

    /// The Zenoh settings of `p` (config path and JSON value): TLS only, mutual; the user name and
    /// password; on the router, the password dictionary and the access rules (for any run id:
    /// the authority is the run's own). Paths are the folder's as given, so the same folder mounted elsewhere
    /// (a container) works.
    pub fn settings(&self, p: Principal) -> Result<Vec<(&'static str, Value)>, SecureError> {
        for f in self.needed(p) {
            if !f.is_file() {
                let file = f.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
                return Err(SecureError::Missing { dir: self.0.display().to_string(), file });
            }
        }
        let path = |f: PathBuf| Value::String(f.display().to_string());
        let mut s = vec![("transport/link/protocols", json!([PROTOCOL]))];
        if p == Principal::Router {
            s.push((
                "transport/link/tls",
                json!({
                    "root_ca_certificate": path(self.ca_cert()),
                    "listen_certificate": path(self.cert(p)),
                    "listen_private_key": path(self.key(p)),
                    "enable_mtls": true,
                }),
            ));
            s.push(("transport/auth/usrpwd", json!({ "dictionary_file": path(self.dictionary()) })));
            s.push(("access_control", access_control("*")));
        } else {
            let file = self.password(p);
            let password = std::fs::read_to_string(&file)
                .map_err(|source| SecureError::Read { path: file.display().to_string(), source })?;
            let password = password.trim();
            if password.is_empty() {
                return Err(SecureError::EmptyPassword { path: file.display().to_string() });
            }
            s.push((
                "transport/link/tls",
                json!({
                    "root_ca_certificate": path(self.ca_cert()),
                    "connect_certificate": path(self.cert(p)),
                    "connect_private_key": path(self.key(p)),
                    // Without it a client does not present its certificate.
                    "enable_mtls": true,
                    "verify_name_on_connect": true,
                }),
            ));
            s.push(("transport/auth/usrpwd", json!({ "user": p.name(), "password": password })));
        }
        Ok(s)
    }

    /// `p`'s settings as one Zenoh config document (the `<principal>.json5` files): the mode,
    /// and the settings nested by their paths. Endpoints are left to the command line.
    pub fn config_document(&self, p: Principal) -> Result<Value, SecureError> {
        let mut doc = json!({ "mode": if p == Principal::Router { "router" } else { "client" } });
        for (key, value) in self.settings(p)? {
            let mut at = &mut doc;
            let parts: Vec<&str> = key.split('/').collect();
            for part in &parts[..parts.len() - 1] {
                at = at.as_object_mut().expect("an object").entry(*part).or_insert_with(|| json!({}));
            }
            at[parts[parts.len() - 1]] = value;
        }
        Ok(doc)
    }
}

/// What one principal may do, by key under `mag/<run>/`. Each kind of grant becomes the rules of
/// both directions a router needs to carry it (see [`access_control`]).
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Grants {
    /// Keys it publishes on (it is told who subscribes there).
    pub puts: &'static [&'static str],
    /// Wider subscriptions that take what it puts, which it must be told of too: zenoh matches a
    /// rule's key by inclusion, and a publisher that does not hear of a subscriber sends it
    /// nothing (a monitor's `metrics/**` is not within `metrics/actor/*`).
    pub heard: &'static [&'static str],
    /// Keys it subscribes to (it receives what is put there).
    pub subscribes: &'static [&'static str],
    /// Queryables it asks (it receives their replies).
    pub queries: &'static [&'static str],
    /// Queryables it declares and answers.
    pub answers: &'static [&'static str],
    /// Liveliness tokens it declares.
    pub tokens: &'static [&'static str],
    /// Liveliness tokens it watches or asks about.
    pub watches: &'static [&'static str],
}

impl Grants {
    /// What each principal's role needs, and nothing more. The router itself is not a client.
    pub fn of(p: Principal) -> Grants {
        match p {
            Principal::Actor => Grants {
                puts: &["traj/*", "ledger/*", "metrics/actor/*"],
                heard: &["metrics/**"],
                subscribes: &["policy", "credit/*", "control"],
                queries: &["hello", "policy/latest"],
                tokens: &["member/actor/**"],
                // An actor told to stop leaves after the learner.
                watches: &["member/learner/**"],
                ..Grants::default()
            },
            Principal::Learner => Grants {
                puts: &["policy", "credit/*", "control", "metrics/learner/*"],
                heard: &["metrics/**"],
                subscribes: &["traj/*", "ledger/*"],
                queries: &["disc/score"],
                answers: &["hello", "policy/latest"],
                tokens: &["member/learner/**"],
                watches: &["member/**"],
            },
            Principal::Discriminator => Grants {
                puts: &["metrics/discriminator/*"],
                heard: &["metrics/**"],
                subscribes: &["control"],
                queries: &["hello"],
                answers: &["disc/score"],
                tokens: &["member/discriminator/**"],
                watches: &["member/learner/**"],
            },
            Principal::Monitor => {
                Grants { subscribes: &["metrics/**"], watches: &["member/**"], ..Grants::default() }
            }
            Principal::Vehicle => Grants {
                puts: &["vehicle/*/observation", "vehicle/*/reset"],
                subscribes: &["vehicle/*/command"],
                ..Grants::default()
            },
            Principal::Controller => Grants {
                puts: &["vehicle/*/command", "metrics/controller/*"],
                heard: &["metrics/**"],
                subscribes: &["vehicle/*/observation", "vehicle/*/reset"],
                ..Grants::default()
            },
            Principal::Router => Grants::default(),
        }
    }
}

/// The router's `access_control` section for a run named `run` (`*`: any run): default deny;
/// one subject per principal (certificate common name and user name both its name), and the
/// rules of its [`Grants`]. Ingress is what a client sends the router, egress what the router
/// sends it; declarations are granted in the direction that lets the other side's matching work
/// (a publisher hears of subscribers, a querier of queryables).
pub fn access_control(run: &str) -> Value {
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for p in Principal::ALL {
        let g = Grants::of(p);
        let mut ids = Vec::new();
        let mut rule = |what: &str, keys: &[&str], flow: &str, messages: &[&str]| {
            if keys.is_empty() {
                return;
            }
            let id = format!("{p} {what} {flow}");
            let key_exprs: Vec<String> = keys.iter().map(|k| format!("{ROOT}/{run}/{k}")).collect();
            rules.push(json!({
                "id": id,
                "permission": "allow",
                "flows": [flow],
                "messages": messages,
                "key_exprs": key_exprs,
            }));
            ids.push(id);
        };
        rule("puts", g.puts, "ingress", &["put"]);
        rule("puts", &[g.puts, g.heard].concat(), "egress", &["declare_subscriber"]);
        rule("subscribes", g.subscribes, "ingress", &["declare_subscriber"]);
        rule("subscribes", g.subscribes, "egress", &["put"]);
        rule("queries", g.queries, "ingress", &["query"]);
        rule("queries", g.queries, "egress", &["reply", "declare_queryable"]);
        rule("answers", g.answers, "ingress", &["declare_queryable", "reply"]);
        rule("answers", g.answers, "egress", &["query"]);
        rule("tokens", g.tokens, "ingress", &["liveliness_token"]);
        rule("watches", g.watches, "ingress", &["declare_liveliness_subscriber", "liveliness_query"]);
        rule("watches", g.watches, "egress", &["liveliness_token", "reply"]);
        if ids.is_empty() {
            continue;
        }
        subjects.push(json!({
            "id": p.name(),
            "cert_common_names": [p.name()],
            "usernames": [p.name()],
        }));
        policies.push(json!({ "id": p.name(), "rules": ids, "subjects": [p.name()] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The keys of `p`'s allowed rules for one message kind and flow.
    fn allowed(acl: &Value, p: Principal, message: &str, flow: &str) -> Vec<String> {
        let policy = acl["policies"].as_array().unwrap().iter().find(|x| x["id"] == p.name());
        let Some(policy) = policy else { return Vec::new() };
        let ids: Vec<&Value> = policy["rules"].as_array().unwrap().iter().collect();
        let mut keys = Vec::new();
        for r in acl["rules"].as_array().unwrap() {
            let of_p = ids.contains(&&r["id"]);
            let m = r["messages"].as_array().unwrap().iter().any(|x| x == message);
            let f = r["flows"].as_array().unwrap().iter().any(|x| x == flow);
            if of_p && m && f {
                keys.extend(
                    r["key_exprs"].as_array().unwrap().iter().map(|k| k.as_str().unwrap().to_owned()),
                );
            }
        }
        keys
    }

    #[test]
    fn only_the_learner_may_put_policies_and_control_and_a_monitor_may_put_nothing() {
        let acl = access_control("r");
        assert_eq!(acl["default_permission"], "deny");
        for p in [Principal::Actor, Principal::Discriminator, Principal::Monitor] {
            let puts = allowed(&acl, p, "put", "ingress");
            assert!(!puts.iter().any(|k| k == "mag/r/policy" || k == "mag/r/control"), "{p}: {puts:?}");
        }
        let learner = allowed(&acl, Principal::Learner, "put", "ingress");
        assert!(learner.contains(&"mag/r/policy".into()) && learner.contains(&"mag/r/control".into()));
        for message in ["put", "delete", "query", "reply", "declare_queryable", "liveliness_token"] {
            assert_eq!(
                allowed(&acl, Principal::Monitor, message, "ingress"),
                Vec::<String>::new(),
                "{message}"
            );
        }
        assert_eq!(allowed(&acl, Principal::Monitor, "declare_subscriber", "ingress"), ["mag/r/metrics/**"]);
        assert_eq!(
            allowed(&acl, Principal::Actor, "put", "ingress"),
            ["mag/r/traj/*", "mag/r/ledger/*", "mag/r/metrics/actor/*"]
        );
        assert_eq!(
            allowed(&acl, Principal::Discriminator, "declare_queryable", "ingress"),
            ["mag/r/disc/score"]
        );
        assert_eq!(allowed(&acl, Principal::Router, "put", "ingress"), Vec::<String>::new());
    }

    #[test]
    fn the_access_rules_are_a_config_zenoh_accepts() {
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &access_control("*").to_string()).expect("zenoh's schema");
    }

    #[test]
    fn a_folder_without_its_files_is_named_with_the_missing_one() {
        let dir = std::env::temp_dir().join(format!("mag-secure-missing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("ca.pem"), "x").unwrap();
        let err = SecureDir::new(&dir).settings(Principal::Actor).unwrap_err();
        assert!(err.to_string().contains("actor.pem is missing"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
