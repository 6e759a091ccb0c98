//! Finding or creating the Python environment the workers run in.
//!
//! `SWEEP_PYTHON` names an interpreter to use as it is. Otherwise sweep uses
//! a virtual environment built from the workers' lock file, at `SWEEP_VENV`
//! or under the user's cache directory, keyed by the lock file's hash and the
//! Python version so that a changed lock file gets a fresh environment. A
//! half-built environment (a killed install) lacks the ready marker and is
//! rebuilt; a file lock keeps two sweeps from building it at once.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::project::Project;
use crate::provenance::sha256_hex;

#[derive(Debug, thiserror::Error)]
pub enum PythonError {
    #[error(
        "no `{0}` found to create the workers' environment\n  hint: install Python 3.11 or newer, or set SWEEP_PYTHON to an interpreter that has the packages of python_workers/requirements.lock"
    )]
    NoPython(String),
    #[error("SWEEP_PYTHON={0} does not run: {1}")]
    BadPython(String, String),
    #[error("cannot read the lock file {0}: {1}")]
    Lock(PathBuf, std::io::Error),
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
    #[error(
        "installing the workers' environment failed ({step}); see the output above\n  hint: fix the cause and run again; the half-built environment at {dir} will be rebuilt"
    )]
    Install { step: String, dir: PathBuf },
}

const READY: &str = ".sweep-ready";

/// The interpreter to start workers with.
pub fn interpreter(project: &Project) -> Result<PathBuf, PythonError> {
    if let Some(python) = std::env::var_os("SWEEP_PYTHON") {
        let python = PathBuf::from(python);
        check_runs(&python).map_err(|e| PythonError::BadPython(python.display().to_string(), e))?;
        return Ok(python);
    }
    let lock = project.lock_file();
    let lock_bytes = std::fs::read(&lock).map_err(|e| PythonError::Lock(lock.clone(), e))?;
    let bootstrap = std::env::var("SWEEP_BOOTSTRAP_PYTHON").unwrap_or_else(|_| "python3".into());
    let version =
        python_version(&bootstrap).ok_or_else(|| PythonError::NoPython(bootstrap.clone()))?;
    let dir = match std::env::var_os("SWEEP_VENV") {
        Some(d) => PathBuf::from(d),
        None => cache_dir()
            .join("venvs")
            .join(format!("py{version}-{}", &sha256_hex(&lock_bytes)[..12])),
    };
    let python = dir.join("bin").join("python");
    let lock_hash = sha256_hex(&lock_bytes);
    if is_ready(&dir, &lock_hash) {
        return Ok(python);
    }
    let parent = dir.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| PythonError::Io(parent.to_path_buf(), e))?;
    let lock_path = dir.with_extension("lock");
    let guard =
        std::fs::File::create(&lock_path).map_err(|e| PythonError::Io(lock_path.clone(), e))?;
    if guard.try_lock().is_err() {
        eprintln!(
            "sweep: waiting for another sweep to finish building {}",
            dir.display()
        );
        guard
            .lock()
            .map_err(|e| PythonError::Io(lock_path.clone(), e))?;
    }
    if is_ready(&dir, &lock_hash) {
        return Ok(python);
    }
    build(&bootstrap, &dir, &lock)?;
    std::fs::write(dir.join(READY), &lock_hash).map_err(|e| PythonError::Io(dir.clone(), e))?;
    Ok(python)
}

fn is_ready(dir: &Path, lock_hash: &str) -> bool {
    std::fs::read_to_string(dir.join(READY)).is_ok_and(|h| h.trim() == lock_hash)
}

/// `$XDG_CACHE_HOME/sweep`, else `~/.cache/sweep`.
pub fn cache_dir() -> PathBuf {
    if let Some(xdg) = std::env::var_os("XDG_CACHE_HOME").filter(|v| !v.is_empty()) {
        return PathBuf::from(xdg).join("sweep");
    }
    let home = std::env::var_os("HOME")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    home.join(".cache").join("sweep")
}

fn python_version(python: &str) -> Option<String> {
    let out = Command::new(python)
        .args([
            "-c",
            "import sys; print(f'{sys.version_info[0]}.{sys.version_info[1]}')",
        ])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn check_runs(python: &Path) -> Result<(), String> {
    let out = Command::new(python)
        .args(["-c", "import sys"])
        .output()
        .map_err(|e| e.to_string())?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
    }
}

fn build(bootstrap: &str, dir: &Path, lock: &Path) -> Result<(), PythonError> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| PythonError::Io(dir.to_path_buf(), e))?;
    }
    eprintln!(
        "sweep: creating the workers' Python environment at {} (once per lock file)",
        dir.display()
    );
    let step = |name: &str, cmd: &mut Command| -> Result<(), PythonError> {
        eprintln!("sweep: {name}");
        let ok = cmd
            .stdin(Stdio::null())
            .stdout(std::io::stderr())
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            Ok(())
        } else {
            Err(PythonError::Install {
                step: name.to_string(),
                dir: dir.to_path_buf(),
            })
        }
    };
    step(
        "python3 -m venv",
        Command::new(bootstrap).arg("-m").arg("venv").arg(dir),
    )?;
    let python = dir.join("bin").join("python");
    // Pip's own output is the progress: which package, how far along.
    step(
        "pip install -r requirements.lock (about 6 GB with torch's CUDA wheels; a few minutes)",
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--disable-pip-version-check",
                "--progress-bar",
                "on",
                "--require-hashes",
                "--no-deps",
                "-r",
            ])
            .arg(lock),
    )?;
    Ok(())
}
