//! A secure run: the files `mag certs` writes, one folder per principal, the Zenoh settings each
//! process makes of its folder, and the router's access rules.
//!
//! Every process of a secure run is a Zenoh client of one router and opens its session over TLS
//! with a certificate of the run's own authority (mutual TLS) and a user name and password; the
//! router admits no other link and lets each principal put, subscribe, query, answer and declare
//! liveliness on exactly the keys its role needs ([`Grants`]), denying everything else. The
//! subjects of the rules are matched by certificate common name *and* user name, so a stolen
//! password alone gives nothing.
//!
//! [`RunCerts`] is the folder `mag certs` writes: `authority/` (`ca.pem`, and `ca.key`, which
//! makes certificates: keep it off the run's hosts) and one folder per principal, named after it,
//! holding only its own files ([`SecureDir`]). A process given a folder that holds the
//! authority's key or another principal's key or password refuses to start: a host gets what its
//! process needs and nothing more.
//!
//! | file of `<principal>/` | what it holds | secret (0600) |
//! |---|---|---|
//! | `ca.pem` | the run's certificate authority, which every process trusts | no |
//! | `<principal>.pem`, `<principal>.key` | its certificate (common name: the principal's name) and key | the key |
//! | `<principal>.password` | its Zenoh password (user name: the principal's name); not the router's | yes |
//! | `passwords` | the router's only: the `user:password` dictionary, which names every principal | yes |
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
    /// One certificate for every actor (`mag certs` without `--actors`): its holder may put on
    /// any actor's keys, and act as any actor id.
    Actor,
    /// One actor id's own certificate (`mag certs --actors N`): its holder may put only on that
    /// actor's keys.
    ActorId(u32),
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

    /// Its name: certificate common name, Zenoh user name, folder and file stem, ACL subject.
    pub fn name(self) -> String {
        match self {
            Principal::ActorId(id) => format!("actor-{id}"),
            Principal::Router => "router".into(),
            Principal::Learner => "learner".into(),
            Principal::Discriminator => "discriminator".into(),
            Principal::Actor => "actor".into(),
            Principal::Monitor => "monitor".into(),
            Principal::Vehicle => "vehicle".into(),
            Principal::Controller => "controller".into(),
        }
    }

    /// The principal of a name ([`Principal::name`]).
    pub fn parse(name: &str) -> Option<Principal> {
        if let Some(id) = name.strip_prefix("actor-") {
            return id.parse().ok().filter(|i: &u32| i.to_string() == id).map(Principal::ActorId);
        }
        Principal::ALL.into_iter().find(|p| p.name() == name)
    }
}

impl std::fmt::Display for Principal {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.name())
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
    #[error(
        "--secure {dir}: it holds {file}, {what}; give each process only its own folder \
         (`mag certs` writes one per principal, the authority's key apart)"
    )]
    NotOwn { dir: String, file: String, what: &'static str },
}

/// The folder `mag certs` writes (see the module's doc): the authority's, and one per principal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunCerts(PathBuf);

impl RunCerts {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self(dir.into())
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    /// `ca.pem` and `ca.key`: the authority's folder, for no process of the run.
    pub fn authority(&self) -> PathBuf {
        self.0.join("authority")
    }

    pub fn ca_key(&self) -> PathBuf {
        self.authority().join("ca.key")
    }

    /// One principal's folder.
    pub fn of(&self, p: Principal) -> SecureDir {
        SecureDir::new(self.0.join(p.name()))
    }

    /// Who actor `id` is: its own identity where `mag certs --actors` made one for it, else the
    /// certificate every actor shares.
    pub fn actor(&self, id: u32) -> Principal {
        let own = Principal::ActorId(id);
        if self.of(own).path().is_dir() { own } else { Principal::Actor }
    }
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

    /// Who actor `id` is with this folder: its own identity if the folder holds its
    /// certificate, else the certificate every actor shares.
    pub fn actor(&self, id: u32) -> Principal {
        let own = Principal::ActorId(id);
        if self.cert(own).is_file() { own } else { Principal::Actor }
    }

    /// Refuses a folder that holds what `p` must not: the authority's key, another principal's
    /// key or password, or (but for the router) the password dictionary.
    pub fn check_own(&self, p: Principal) -> Result<(), SecureError> {
        let dir = self.0.display().to_string();
        let entries =
            std::fs::read_dir(&self.0).map_err(|source| SecureError::Read { path: dir.clone(), source })?;
        let own = [format!("{p}.key"), format!("{p}.password")];
        for entry in entries {
            let entry = entry.map_err(|source| SecureError::Read { path: dir.clone(), source })?;
            let file = entry.file_name().to_string_lossy().into_owned();
            let what = if file == "ca.key" {
                "the authority's key (it makes certificates)"
            } else if (file.ends_with(".key") || file.ends_with(".password")) && !own.contains(&file) {
                "another principal's secret"
            } else if file == "passwords" && p != Principal::Router {
                "the router's password dictionary"
            } else {
                continue;
            };
            return Err(SecureError::NotOwn { dir, file, what });
        }
        Ok(())
    }

    /// The principals the router's dictionary names: every client of the run.
    fn clients(&self) -> Result<Vec<Principal>, SecureError> {
        let file = self.dictionary();
        let text = std::fs::read_to_string(&file)
            .map_err(|source| SecureError::Read { path: file.display().to_string(), source })?;
        Ok(text.lines().filter_map(|l| l.split(':').next()).filter_map(Principal::parse).collect())
    }

    /// The files `p` opens its session with.
    fn needed(&self, p: Principal) -> Vec<PathBuf> {
        let mut files = vec![self.ca_cert(), self.cert(p), self.key(p)];
        files.push(if p == Principal::Router { self.dictionary() } else { self.password(p) });
        files
    }

    /// The Zenoh settings of `p` (config path and JSON value): TLS only, mutual; the user name and
    /// password; on the router, the password dictionary and the access rules of every client it
    /// names (for any run id: the authority is the run's own). Paths are the folder's as given,
    /// so the same folder mounted elsewhere (a container) works.
    pub fn settings(&self, p: Principal) -> Result<Vec<(&'static str, Value)>, SecureError> {
        for f in self.needed(p) {
            if !f.is_file() {
                let file = f.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
                return Err(SecureError::Missing { dir: self.0.display().to_string(), file });
            }
        }
        self.check_own(p)?;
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
            s.push(("access_control", access_control("*", &self.clients()?)));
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
    pub puts: Vec<String>,
    /// Wider subscriptions that take what it puts, which it must be told of too: zenoh matches a
    /// rule's key by inclusion, and a publisher that does not hear of a subscriber sends it
    /// nothing (a monitor's `metrics/**` is not within `metrics/actor/*`).
    pub heard: Vec<String>,
    /// Keys it subscribes to (it receives what is put there).
    pub subscribes: Vec<String>,
    /// Queryables it asks (it receives their replies).
    pub queries: Vec<String>,
    /// Wider queryables that answer what it asks, which it must be told of too (the learner's
    /// `hello/**` is not within one actor's `hello/actor/3`).
    pub heard_queryables: Vec<String>,
    /// Queryables it declares and answers.
    pub answers: Vec<String>,
    /// Liveliness tokens it declares.
    pub tokens: Vec<String>,
    /// Liveliness tokens it watches or asks about.
    pub watches: Vec<String>,
}

fn keys(k: &[&str]) -> Vec<String> {
    k.iter().map(|k| k.to_string()).collect()
}

impl Grants {
    /// What each principal's role needs, and nothing more. The router itself is not a client.
    pub fn of(p: Principal) -> Grants {
        match p {
            Principal::Actor => Grants::actor("*"),
            Principal::ActorId(id) => Grants::actor(&id.to_string()),
            Principal::Learner => Grants {
                puts: keys(&["policy", "credit/*", "control", "metrics/learner/*"]),
                heard: keys(&["metrics/**"]),
                subscribes: keys(&["traj/*", "ledger/*"]),
                queries: keys(&["disc/score"]),
                answers: keys(&["hello/**", "policy/latest"]),
                tokens: keys(&["member/learner/**"]),
                watches: keys(&["member/**"]),
                ..Grants::default()
            },
            Principal::Discriminator => Grants {
                puts: keys(&["metrics/discriminator/*"]),
                heard: keys(&["metrics/**"]),
                subscribes: keys(&["control"]),
                queries: keys(&["hello/discriminator/*"]),
                heard_queryables: keys(&["hello/**"]),
                answers: keys(&["disc/score"]),
                tokens: keys(&["member/discriminator/**"]),
                watches: keys(&["member/learner/**"]),
            },
            Principal::Monitor => Grants {
                subscribes: keys(&["metrics/**"]),
                watches: keys(&["member/**"]),
                ..Grants::default()
            },
            Principal::Vehicle => Grants {
                puts: keys(&["vehicle/*/observation", "vehicle/*/reset"]),
                subscribes: keys(&["vehicle/*/command"]),
                ..Grants::default()
            },
            Principal::Controller => Grants {
                puts: keys(&["vehicle/*/command", "metrics/controller/*"]),
                heard: keys(&["metrics/**"]),
                subscribes: keys(&["vehicle/*/observation", "vehicle/*/reset"]),
                ..Grants::default()
            },
            Principal::Router => Grants::default(),
        }
    }

    /// An actor's: on the keys of actor `id` (`*`: of every actor).
    fn actor(id: &str) -> Grants {
        Grants {
            puts: vec![format!("traj/{id}"), format!("ledger/{id}"), format!("metrics/actor/{id}")],
            // The learner subscribes to every actor's trajectories and ledgers at once.
            heard: keys(&["metrics/**", "traj/*", "ledger/*"]),
            subscribes: vec!["policy".into(), format!("credit/{id}"), "control".into()],
            queries: vec![format!("hello/actor/{id}"), "policy/latest".into()],
            heard_queryables: keys(&["hello/**"]),
            tokens: vec![format!("member/actor/{id}/**")],
            // An actor told to stop leaves after the learner.
            watches: keys(&["member/learner/**"]),
            ..Grants::default()
        }
    }
}

/// The router's `access_control` section for a run named `run` (`*`: any run) and its
/// `clients`: default deny; one subject per principal (certificate common name and user name
/// both its name), and the rules of its [`Grants`]. Ingress is what a client sends the router,
/// egress what the router sends it; declarations are granted in the direction that lets the
/// other side's matching work (a publisher hears of subscribers, a querier of queryables).
pub fn access_control(run: &str, clients: &[Principal]) -> Value {
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for &p in clients {
        let g = Grants::of(p);
        let mut ids = Vec::new();
        let mut rule = |what: &str, keys: &[String], flow: &str, messages: &[&str]| {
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
        rule("puts", &g.puts, "ingress", &["put"]);
        rule("puts", &[&g.puts[..], &g.heard].concat(), "egress", &["declare_subscriber"]);
        rule("subscribes", &g.subscribes, "ingress", &["declare_subscriber"]);
        rule("subscribes", &g.subscribes, "egress", &["put"]);
        rule("queries", &g.queries, "ingress", &["query"]);
        rule("queries", &g.queries, "egress", &["reply"]);
        rule("queryables", &[&g.queries[..], &g.heard_queryables].concat(), "egress", &["declare_queryable"]);
        rule("answers", &g.answers, "ingress", &["declare_queryable", "reply"]);
        rule("answers", &g.answers, "egress", &["query"]);
        rule("tokens", &g.tokens, "ingress", &["liveliness_token"]);
        rule("watches", &g.watches, "ingress", &["declare_liveliness_subscriber", "liveliness_query"]);
        rule("watches", &g.watches, "egress", &["liveliness_token", "reply"]);
        if ids.is_empty() {
            continue;
        }
        let name = p.name();
        subjects.push(json!({ "id": name, "cert_common_names": [name], "usernames": [name] }));
        policies.push(json!({ "id": name, "rules": ids, "subjects": [name] }));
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
        let acl = access_control("r", &Principal::ALL);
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
        // Zenoh refuses rules that share an id when it enables them, not when it reads them.
        let acl = access_control("*", &Principal::ALL);
        let ids: Vec<&Value> = acl["rules"].as_array().unwrap().iter().map(|r| &r["id"]).collect();
        let unique: std::collections::HashSet<String> = ids.iter().map(|i| i.to_string()).collect();
        assert_eq!(unique.len(), ids.len(), "{ids:?}");
        let mut c = zenoh::Config::default();
        let clients = [&Principal::ALL[..], &[Principal::ActorId(0), Principal::ActorId(7)]].concat();
        c.insert_json5("access_control", &access_control("*", &clients).to_string()).expect("zenoh's schema");
    }

    #[test]
    fn an_actor_with_its_own_identity_may_put_and_declare_only_on_its_own_keys() {
        let acl = access_control("r", &[Principal::Learner, Principal::ActorId(3)]);
        let actor = Principal::ActorId(3);
        assert_eq!(
            allowed(&acl, actor, "put", "ingress"),
            ["mag/r/traj/3", "mag/r/ledger/3", "mag/r/metrics/actor/3"]
        );
        assert_eq!(allowed(&acl, actor, "query", "ingress"), ["mag/r/hello/actor/3", "mag/r/policy/latest"]);
        assert_eq!(allowed(&acl, actor, "liveliness_token", "ingress"), ["mag/r/member/actor/3/**"]);
        assert_eq!(
            allowed(&acl, actor, "declare_subscriber", "ingress"),
            ["mag/r/policy", "mag/r/credit/3", "mag/r/control"]
        );
        // It hears of the learner's wider declarations, which is all they give it.
        assert!(allowed(&acl, actor, "declare_queryable", "egress").contains(&"mag/r/hello/**".into()));
        assert!(allowed(&acl, actor, "declare_subscriber", "egress").contains(&"mag/r/traj/*".into()));
        assert_eq!(Principal::parse("actor-3"), Some(actor));
        assert_eq!(Principal::parse("actor-03"), None);
        assert_eq!(Principal::parse("monitor"), Some(Principal::Monitor));
    }

    #[test]
    fn a_folder_with_the_authoritys_or_another_principals_secret_is_refused_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("mag-secure-own-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["ca.pem", "actor-1.pem", "actor-1.key", "actor-1.password", "actor-1.json5"] {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        let d = SecureDir::new(&dir);
        assert_eq!(d.actor(1), Principal::ActorId(1));
        assert_eq!(d.actor(2), Principal::Actor);
        d.check_own(Principal::ActorId(1)).unwrap();
        for (file, what) in [
            ("ca.key", "the authority's key"),
            ("learner.key", "another principal's secret"),
            ("actor-0.password", "another principal's secret"),
            ("passwords", "the router's password dictionary"),
        ] {
            std::fs::write(dir.join(file), "x").unwrap();
            let err = d.check_own(Principal::ActorId(1)).unwrap_err().to_string();
            assert!(err.contains(&format!("holds {file}, {what}")), "{err}");
            std::fs::remove_file(dir.join(file)).unwrap();
        }
        let _ = std::fs::remove_dir_all(&dir);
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
