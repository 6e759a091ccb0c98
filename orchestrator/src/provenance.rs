//! What produced a run: code version, lock file, machine. Gathered once per
//! `sweep run` and written into every run's `manifest.json`.

use std::path::Path;
use std::process::Command;
use std::time::SystemTime;

use serde::Serialize;
use sha2::{Digest, Sha256};

/// An RFC 3339 UTC timestamp with milliseconds.
pub fn now() -> String {
    humantime::format_rfc3339_millis(SystemTime::now()).to_string()
}

pub fn hostname() -> String {
    #[cfg(unix)]
    if let Ok(name) = nix::unistd::gethostname() {
        return name.to_string_lossy().into_owned();
    }
    std::env::var("HOSTNAME").unwrap_or_else(|_| "unknown".into())
}

pub fn cpu_model() -> String {
    #[cfg(target_os = "linux")]
    if let Ok(info) = std::fs::read_to_string("/proc/cpuinfo")
        && let Some(line) = info.lines().find(|l| l.starts_with("model name"))
        && let Some((_, model)) = line.split_once(':')
    {
        return model.trim().to_string();
    }
    #[cfg(target_os = "macos")]
    if let Ok(out) = Command::new("sysctl")
        .args(["-n", "machdep.cpu.brand_string"])
        .output()
    {
        return String::from_utf8_lossy(&out.stdout).trim().to_string();
    }
    std::env::consts::ARCH.to_string()
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// The length and SHA-256 of everything `reader` yields, read in pieces
/// so a large file is never held whole.
pub fn sha256_hex_of(mut reader: impl std::io::Read) -> std::io::Result<(u64, String)> {
    let mut hash = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0;
    loop {
        match reader.read(&mut buf) {
            Ok(0) => return Ok((bytes, hex(&hash.finalize()))),
            Ok(n) => {
                hash.update(&buf[..n]);
                bytes += n as u64;
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
}

fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct GitInfo {
    pub commit: String,
    pub dirty: bool,
    /// SHA-256 of `git diff HEAD` when dirty, so two dirty runs can be told
    /// apart (a dirty flag alone can't).
    pub diff_sha256: Option<String>,
}

/// The checkout's commit and whether it has uncommitted changes; `None`
/// outside a git work tree.
pub fn git_info(dir: &Path) -> Option<GitInfo> {
    let git = |args: &[&str]| -> Option<Vec<u8>> {
        let out = Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .ok()?;
        out.status.success().then_some(out.stdout)
    };
    let commit = String::from_utf8(git(&["rev-parse", "HEAD"])?)
        .ok()?
        .trim()
        .to_string();
    let porcelain = git(&["status", "--porcelain", "--untracked-files=no"])?;
    let dirty = !porcelain.is_empty();
    let diff_sha256 = if dirty {
        git(&["diff", "HEAD"]).map(|d| sha256_hex(&d))
    } else {
        None
    };
    Some(GitInfo {
        commit,
        dirty,
        diff_sha256,
    })
}

/// Facts shared by every run of one `sweep run`.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct SweepProvenance {
    pub sweep_version: String,
    pub command_line: Vec<String>,
    pub sets: Vec<String>,
    pub git: Option<GitInfo>,
    pub lock_file_sha256: Option<String>,
    pub host: String,
    pub cpu: String,
    pub os: String,
}

impl SweepProvenance {
    pub fn gather(
        project_dir: Option<&Path>,
        lock_file: Option<&Path>,
        sets: &[String],
    ) -> SweepProvenance {
        SweepProvenance {
            sweep_version: env!("CARGO_PKG_VERSION").into(),
            command_line: std::env::args().collect(),
            sets: sets.to_vec(),
            git: project_dir.and_then(git_info),
            lock_file_sha256: lock_file
                .and_then(|p| std::fs::read(p).ok())
                .map(|b| sha256_hex(&b)),
            host: hostname(),
            cpu: cpu_model(),
            os: std::env::consts::OS.into(),
        }
    }
}
