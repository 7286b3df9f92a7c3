//! `mag certs`: a secure run's folder (see `mag_protocol::secure`): its own certificate
//! authority, a certificate, key and password per principal, the router's password dictionary,
//! and each principal's Zenoh config file.

use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use mag_protocol::secure::{Principal, SecureDir};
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
    let dir = make(&a.out, &a.hosts, a.force)?;
    println!(
        "wrote a secure run's authority, certificates and passwords for {} to {}; the router is named {}",
        Principal::ALL.map(|p| p.name()).join(", "),
        a.out.display(),
        router_names(&a.hosts).join(", ")
    );
    println!("keep {} off the run's hosts: it makes certificates", dir.ca_key().display());
    Ok(())
}

/// Writes a secure run's folder at `out` (see the module's doc); refuses to replace an earlier
/// one's files unless `force`.
pub fn make(out: &Path, hosts: &[String], force: bool) -> anyhow::Result<SecureDir> {
    let dir = SecureDir::new(out);
    let files = material(&dir, hosts)?;
    if !force && let Some(f) = files.iter().find(|f| f.path.exists()) {
        anyhow::bail!(
            "{} exists: {} already holds a secure run's files (pass --force to replace them)",
            f.path.display(),
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    for f in &files {
        write(&f.path, &f.text, f.secret)?;
    }
    // The config files name the folder's files by their absolute paths (they are read from
    // anywhere), written once they are all there; a client's holds its password.
    let abs =
        SecureDir::new(std::fs::canonicalize(out).with_context(|| format!("resolving {}", out.display()))?);
    for p in Principal::ALL {
        let doc = abs.config_document(p)?;
        let text = format!("{}\n", serde_json::to_string_pretty(&doc)?);
        write(&dir.config(p), &text, p != Principal::Router)?;
    }
    Ok(dir)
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
fn material(dir: &SecureDir, hosts: &[String]) -> anyhow::Result<Vec<File>> {
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.distinguished_name.push(DnType::CommonName, "mag run authority");
    ca.key_usages =
        vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    let ca_key = KeyPair::generate()?;
    let ca_cert = ca.self_signed(&ca_key)?;
    let mut files = vec![
        File { path: dir.ca_cert(), text: ca_cert.pem(), secret: false },
        File { path: dir.ca_key(), text: ca_key.serialize_pem(), secret: true },
    ];
    let issuer = Issuer::new(ca, ca_key);
    let mut dictionary = String::new();
    for p in Principal::ALL {
        let names = if p == Principal::Router { router_names(hosts) } else { vec![p.name().to_owned()] };
        let mut params = CertificateParams::new(names.clone()).with_context(|| {
            format!("--hosts: a name or address of {names:?} is not valid in a certificate")
        })?;
        // The common name is what the router's access rules know the principal by.
        params.distinguished_name.push(DnType::CommonName, p.name());
        params.extended_key_usages =
            vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
        let key = KeyPair::generate()?;
        let cert = params.signed_by(&key, &issuer)?;
        files.push(File { path: dir.cert(p), text: cert.pem(), secret: false });
        files.push(File { path: dir.key(p), text: key.serialize_pem(), secret: true });
        if p != Principal::Router {
            let password = password();
            dictionary.push_str(&format!("{}:{password}\n", p.name()));
            files.push(File { path: dir.password(p), text: format!("{password}\n"), secret: true });
        }
    }
    files.push(File { path: dir.dictionary(), text: dictionary, secret: true });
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
