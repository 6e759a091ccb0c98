//! Where the sweep checkout is: its Python workers, their lock file and the
//! catalog of environments and methods they implement.

use std::path::{Path, PathBuf};

use crate::catalog::Catalog;

/// A sweep checkout (the folder holding `python_workers/`).
#[derive(Debug, Clone)]
pub struct Project {
    pub root: PathBuf,
}

const MARKER: &str = "python_workers/sweep_workers/catalog.json";

impl Project {
    /// Finds the checkout: `$SWEEP_HOME`, else the nearest ancestor of the
    /// experiment file or of the working directory that holds the workers,
    /// else the checkout this binary was built from.
    pub fn locate(experiment: Option<&Path>) -> Option<Project> {
        if let Some(home) = std::env::var_os("SWEEP_HOME") {
            let root = PathBuf::from(home);
            return root.join(MARKER).is_file().then_some(Project { root });
        }
        let mut starts: Vec<PathBuf> = Vec::new();
        if let Some(file) = experiment
            && let Ok(abs) = std::path::absolute(file)
        {
            starts.extend(abs.parent().map(Path::to_path_buf));
        }
        starts.extend(std::env::current_dir().ok());
        starts.push(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
        starts.iter().find_map(|start| {
            start
                .ancestors()
                .find(|dir| dir.join(MARKER).is_file())
                .map(|dir| Project {
                    root: dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf()),
                })
        })
    }

    pub fn python_dir(&self) -> PathBuf {
        self.root.join("python_workers")
    }

    pub fn lock_file(&self) -> PathBuf {
        self.python_dir().join("requirements.lock")
    }

    pub fn catalog(&self) -> Result<Catalog, String> {
        Catalog::read(&self.root.join(MARKER))
    }
}
