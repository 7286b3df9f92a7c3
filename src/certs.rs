//! `mag certs`: a secure run's folders (see `mag_protocol::secure`): its own certificate
//! authority apart, and per principal a folder with only its certificate, key and password (the
//! router's: its dictionary), the authority's certificate, and its Zenoh config file.

use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use mag_protocol::secure::{Principal, RunCerts};
use rand::Rng;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

#[derive(Args, Debug)]
pub struct CertsArgs {
    /// The folder to write (created; files already there are not overwritten without --force).
    #[arg(long)]
    pub out: PathBuf,
    /// Names and addresses the router is reached by, e.g. `10.0.0.1 router.lab` (its
    /// certificate names them; clients check the name they connect to). `localhost` and
    /// `127.0.0.1` are always named.
    #[arg(long, num_args = 1..)]
    pub hosts: Vec<String>,
    /// One identity per actor id 0..N (`actor-<id>`), each allowed to put only on its own keys,
    /// instead of the one `actor` certificate every actor shares (which any actor id may use).
    #[arg(long, value_name = "N")]
    pub actors: Option<u32>,
    /// Replace the files of an earlier `mag certs` in the folder (every process then needs the new ones).
    #[arg(long)]
    pub force: bool,
}

/// One file to write, and whether it is secret (mode 0600, else 0644).
struct File {
    path: PathBuf,
    text: String,
    secret: bool,
}

pub fn run(a: CertsArgs) -> anyhow::Result<()> {
    let certs = make(&a.out, &a.hosts, a.actors, a.force)?;
    let names: Vec<String> = principals(a.actors).into_iter().map(|p| p.name()).collect();
    println!(
        "wrote a secure run's authority and a folder per principal to {}: {}; the router is named {}",
        a.out.display(),
        names.join(", "),
        router_names(&a.hosts).join(", ")
    );
    println!(
        "give each process only its own folder; keep {} off the run's hosts: it makes certificates",
        certs.authority().display()
    );
    Ok(())
}

/// Every principal of a run: one shared actor identity, or `actors` own ones.
pub fn principals(actors: Option<u32>) -> Vec<Principal> {
    let mut all: Vec<Principal> = Principal::ALL.into_iter().filter(|p| *p != Principal::Actor).collect();
    match actors {
        None => all.push(Principal::Actor),
        Some(n) => all.extend((0..n).map(Principal::ActorId)),
    }
    all
}

/// Writes a secure run's folders at `out` (see the module's doc); refuses to replace an earlier
/// one's files unless `force`.
pub fn make(out: &Path, hosts: &[String], actors: Option<u32>, force: bool) -> anyhow::Result<RunCerts> {
    let certs = RunCerts::new(out);
    let principals = principals(actors);
    let files = material(&certs, &principals, hosts)?;
    if !force && let Some(f) = files.iter().find(|f| f.path.exists()) {
        anyhow::bail!(
            "{} exists: {} already holds a secure run's files (pass --force to replace them)",
            f.path.display(),
            out.display()
        );
    }
    for f in &files {
        let dir = f.path.parent().expect("a file in a folder");
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        write(&f.path, &f.text, f.secret)?;
    }
    // The config files name the folder's files by their absolute paths (they are read from
    // anywhere), written once they are all there; a client's holds its password.
    let abs =
        RunCerts::new(std::fs::canonicalize(out).with_context(|| format!("resolving {}", out.display()))?);
    for &p in &principals {
        let doc = abs.of(p).config_document(p)?;
        let text = format!("{}\n", serde_json::to_string_pretty(&doc)?);
        write(&certs.of(p).config(p), &text, p != Principal::Router)?;
    }
    Ok(certs)
}

fn router_names(hosts: &[String]) -> Vec<String> {
    let mut names = vec!["localhost".to_owned(), "127.0.0.1".to_owned()];
    for h in hosts {
        if !names.contains(h) {
            names.push(h.clone());
        }
    }
    names
}

/// Every file but the config files, made in memory first so that a bad host name fails before
/// anything is written.
fn material(certs: &RunCerts, principals: &[Principal], hosts: &[String]) -> anyhow::Result<Vec<File>> {
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.distinguished_name.push(DnType::CommonName, "mag run authority");
    ca.key_usages =
        vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    let ca_key = KeyPair::generate()?;
    let ca_cert = ca.self_signed(&ca_key)?;
    let authority = certs.authority();
    let mut files = vec![
        File { path: authority.join("ca.pem"), text: ca_cert.pem(), secret: false },
        File { path: certs.ca_key(), text: ca_key.serialize_pem(), secret: true },
    ];
    let issuer = Issuer::new(ca, ca_key);
    let mut dictionary = String::new();
    for &p in principals {
        let dir = certs.of(p);
        let name = p.name();
        let names = if p == Principal::Router { router_names(hosts) } else { vec![name.clone()] };
        let mut params = CertificateParams::new(names.clone()).with_context(|| {
            format!("--hosts: a name or address of {names:?} is not valid in a certificate")
        })?;
        // The common name is what the router's access rules know the principal by.
        params.distinguished_name.push(DnType::CommonName, name.as_str());
        params.extended_key_usages =
            vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
        let key = KeyPair::generate()?;
        let cert = params.signed_by(&key, &issuer)?;
        files.push(File { path: dir.ca_cert(), text: ca_cert.pem(), secret: false });
        files.push(File { path: dir.cert(p), text: cert.pem(), secret: false });
        files.push(File { path: dir.key(p), text: key.serialize_pem(), secret: true });
        if p != Principal::Router {
            let password = password();
            dictionary.push_str(&format!("{name}:{password}\n"));
            files.push(File { path: dir.password(p), text: format!("{password}\n"), secret: true });
        }
    }
    files.push(File { path: certs.of(Principal::Router).dictionary(), text: dictionary, secret: true });
    Ok(files)
}

/// 32 hex digits (128 bits) from the thread's cryptographically secure generator.
fn password() -> String {
    let bytes: [u8; 16] = rand::rng().random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn write(path: &Path, text: &str, secret: bool) -> anyhow::Result<()> {
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(if secret { 0o600 } else { 0o644 })
        .open(path)
        .with_context(|| format!("writing {}", path.display()))?;
    f.write_all(text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    f.sync_all().with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
