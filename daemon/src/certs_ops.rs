//! `vinescan certs`: a test CA and certificates for a lab, with no system dependency
//! (`rcgen`): `ca.pem`/`ca-key.pem`, `daemon.pem`/`daemon-key.pem` (names `localhost`,
//! `127.0.0.1`, `::1` and every `--host`), one `NAME.pem`/`NAME-key.pem` per operator
//! and viewer (the certificate's common name is NAME, which `[zenoh.roles]` names), and
//! `zenoh-tls.toml`, a `[zenoh]` snippet using them. Keys are written 0600; an existing
//! file is never overwritten (nothing is written when any exists).

use crate::cli::CliError;
use clap::Args;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Longest validity, days.
pub const MAX_DAYS: u32 = 3650;
/// Most operators plus viewers.
pub const MAX_CLIENTS: usize = 64;

/// `vinescan certs`.
#[derive(Debug, Args, Clone)]
pub struct CertsArgs {
    /// Directory to write into (created if missing; existing files are never overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// A client certificate for an operator (may control the rig); repeatable.
    #[arg(long, value_name = "NAME")]
    pub operator: Vec<String>,
    /// A client certificate for a viewer (live data only); repeatable.
    #[arg(long, value_name = "NAME")]
    pub viewer: Vec<String>,
    /// Another host name or IP address of the daemon for its certificate; repeatable.
    #[arg(long, value_name = "HOST")]
    pub host: Vec<String>,
    /// Validity in days (1 to 3650).
    #[arg(long, default_value_t = 365)]
    pub days: u32,
}

/// A file name for a client: letters, digits, `.`, `_`, `-`; not `ca` or `daemon`.
fn check_client_name(name: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if !ok {
        return Err(format!(
            "`{}` must be 1 to 64 letters, digits, `.`, `_` or `-` (it names the files)",
            name.escape_debug()
        ));
    }
    if matches!(name, "ca" | "daemon") || name.ends_with("-key") {
        return Err(format!(
            "`{name}` is reserved for the CA's or daemon's files"
        ));
    }
    Ok(())
}

fn input(e: impl std::fmt::Display) -> CliError {
    CliError::Input(format!("vinescan certs: {e}"))
}

/// One file to write.
struct Output {
    name: String,
    text: String,
    secret: bool,
}

/// Runs `vinescan certs`.
pub fn run(args: CertsArgs) -> Result<ExitCode, CliError> {
    let written = generate(&args)?;
    for p in &written {
        println!("{}", p.display());
    }
    eprintln!(
        "vinescan certs: wrote {} files to {} (keys 0600); see zenoh-tls.toml",
        written.len(),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Generates and writes the files; returns their paths.
pub fn generate(args: &CertsArgs) -> Result<Vec<PathBuf>, CliError> {
    if args.days == 0 || args.days > MAX_DAYS {
        return Err(input(format!(
            "--days must be 1 to {MAX_DAYS} (got {})",
            args.days
        )));
    }
    let clients: Vec<&String> = args.operator.iter().chain(&args.viewer).collect();
    if clients.is_empty() {
        return Err(input("name at least one --operator or --viewer"));
    }
    if clients.len() > MAX_CLIENTS {
        return Err(input(format!(
            "at most {MAX_CLIENTS} operators and viewers (got {})",
            clients.len()
        )));
    }
    for (i, n) in clients.iter().enumerate() {
        check_client_name(n).map_err(|e| input(format!("--operator/--viewer: {e}")))?;
        if clients[..i].contains(n) {
            return Err(input(format!("`{n}` is named twice")));
        }
    }
    for h in &args.host {
        if h.is_empty() || h.len() > 253 || h.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(input(format!(
                "--host `{}` is not a host name",
                h.escape_debug()
            )));
        }
    }
    let now = time::OffsetDateTime::now_utc();
    let until = now + time::Duration::days(i64::from(args.days));
    let rc = |e: rcgen::Error| input(format!("generating a certificate: {e}"));

    let ca_key = KeyPair::generate().map_err(rc)?;
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(rc)?;
    ca.distinguished_name
        .push(DnType::CommonName, "vinescan lab CA");
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    ca.not_before = now;
    ca.not_after = until;
    let ca_cert = ca.self_signed(&ca_key).map_err(rc)?;
    let issuer = Issuer::new(ca, &ca_key);

    let mut files = vec![
        Output {
            name: "ca.pem".into(),
            text: ca_cert.pem(),
            secret: false,
        },
        Output {
            name: "ca-key.pem".into(),
            text: ca_key.serialize_pem(),
            secret: true,
        },
    ];
    let mut hosts = vec!["localhost".to_string(), "127.0.0.1".into(), "::1".into()];
    hosts.extend(args.host.iter().cloned());
    let leaf =
        |file: &str, common_name: &str, names: Vec<String>| -> Result<[Output; 2], CliError> {
            let key = KeyPair::generate().map_err(rc)?;
            let mut p = CertificateParams::new(names).map_err(rc)?;
            p.distinguished_name.push(DnType::CommonName, common_name);
            p.is_ca = IsCa::ExplicitNoCa;
            p.key_usages = vec![
                KeyUsagePurpose::DigitalSignature,
                KeyUsagePurpose::KeyEncipherment,
            ];
            // Peers both listen and connect: each certificate serves both ends of a link.
            p.extended_key_usages = vec![
                ExtendedKeyUsagePurpose::ServerAuth,
                ExtendedKeyUsagePurpose::ClientAuth,
            ];
            p.not_before = now;
            p.not_after = until;
            let cert = p.signed_by(&key, &issuer).map_err(rc)?;
            Ok([
                Output {
                    name: format!("{file}.pem"),
                    text: cert.pem(),
                    secret: false,
                },
                Output {
                    name: format!("{file}-key.pem"),
                    text: key.serialize_pem(),
                    secret: true,
                },
            ])
        };
    files.extend(leaf("daemon", "vinescan daemon", hosts)?);
    for n in &clients {
        files.extend(leaf(n, n, Vec::new())?);
    }
    files.push(Output {
        name: "zenoh-tls.toml".into(),
        text: snippet(&args.out, &args.operator, &args.viewer),
        secret: false,
    });

    std::fs::create_dir_all(&args.out)
        .map_err(|e| input(format!("creating {}: {e}", args.out.display())))?;
    if let Some(f) = files.iter().find(|f| args.out.join(&f.name).exists()) {
        return Err(input(format!(
            "{} exists; nothing written (existing files are never overwritten)",
            args.out.join(&f.name).display()
        )));
    }
    let mut written = Vec::new();
    for f in &files {
        let path = args.out.join(&f.name);
        write_new(&path, &f.text, f.secret)
            .map_err(|e| input(format!("writing {}: {e}", path.display())))?;
        written.push(path);
    }
    Ok(written)
}

/// Writes a file that must not exist yet; 0600 when `secret`, else 0644.
fn write_new(path: &Path, text: &str, secret: bool) -> std::io::Result<()> {
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.mode(if secret { 0o600 } else { 0o644 });
    }
    let mut f = o.open(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}

fn toml_list(names: &[String]) -> String {
    let quoted: Vec<String> = names.iter().map(|n| format!("\"{n}\"")).collect();
    format!("[{}]", quoted.join(", "))
}

/// The `[zenoh]` snippet using the files written to `dir`.
fn snippet(dir: &Path, operators: &[String], viewers: &[String]) -> String {
    let at = |f: &str| {
        let p = dir.join(f).display().to_string();
        p.replace('\\', "\\\\").replace('"', "\\\"")
    };
    format!(
        r#"# Written by `vinescan certs`: paste into the daemon's config (replacing its [zenoh]).
# Clients: vinescan ctl --connect tls/127.0.0.1:7447 --tls-ca {ca} --tls-cert DIR/NAME.pem --tls-key DIR/NAME-key.pem status
[zenoh]
control = "authorised"
listen = ["tls/127.0.0.1:7447"]

[zenoh.tls]
ca = "{ca}"
cert = "{cert}"
key = "{key}"
require_client_certs = true

[zenoh.roles]
operators = {ops}
viewers = {views}
"#,
        ca = at("ca.pem"),
        cert = at("daemon.pem"),
        key = at("daemon-key.pem"),
        ops = toml_list(operators),
        views = toml_list(viewers),
    )
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn args(out: &Path) -> CertsArgs {
        CertsArgs {
            out: out.to_owned(),
            operator: vec!["alice".into()],
            viewer: vec!["bob".into()],
            host: vec!["rig-1.lab".into()],
            days: 30,
        }
    }

    #[test]
    fn writes_every_file_keys_private_and_never_overwrites() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("certs");
        let written = generate(&args(&out)).unwrap();
        let names: Vec<String> = written
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        for n in [
            "ca.pem",
            "ca-key.pem",
            "daemon.pem",
            "daemon-key.pem",
            "alice.pem",
            "alice-key.pem",
            "bob.pem",
            "bob-key.pem",
            "zenoh-tls.toml",
        ] {
            assert!(names.iter().any(|w| w == n), "{n} in {names:?}");
        }
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            for p in &written {
                let mode = std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
                let key = p.to_string_lossy().ends_with("-key.pem");
                assert_eq!(mode, if key { 0o600 } else { 0o644 }, "{}", p.display());
            }
        }
        let ca = std::fs::read_to_string(out.join("ca.pem")).unwrap();
        assert!(ca.starts_with("-----BEGIN CERTIFICATE-----"), "{ca}");
        let snippet = std::fs::read_to_string(out.join("zenoh-tls.toml")).unwrap();
        let parsed: toml::Table = toml::from_str(&snippet).unwrap();
        assert_eq!(
            parsed["zenoh"]["roles"]["operators"].as_array().unwrap()[0].as_str(),
            Some("alice")
        );
        // A second run writes nothing and says which file exists.
        let before = std::fs::read(out.join("alice-key.pem")).unwrap();
        let e = generate(&args(&out)).unwrap_err().to_string();
        assert!(
            e.contains("exists") && e.contains("never overwritten"),
            "{e}"
        );
        assert_eq!(std::fs::read(out.join("alice-key.pem")).unwrap(), before);
    }

    #[test]
    fn bad_names_are_refused_before_anything_is_written() {
        let dir = tempfile::tempdir().unwrap();
        for (op, what) in [("../x", "letters"), ("ca", "reserved"), ("", "letters")] {
            let mut a = args(dir.path());
            a.operator = vec![op.into()];
            let e = generate(&a).unwrap_err().to_string();
            assert!(e.contains(what), "{op}: {e}");
        }
        let mut a = args(dir.path());
        a.days = 0;
        assert!(generate(&a).unwrap_err().to_string().contains("--days"));
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
