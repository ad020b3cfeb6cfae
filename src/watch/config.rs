//! Owns: the daemon's configuration as given ([`WatchConfig`], with its defaults and
//! `validate`), and its resolved form ([`Roots`]: the watched and output folders, canonical).

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::detail::DetailRequest;

/// Output folder inside the watched folder when none is given.
pub const DEFAULT_OUT_DIR: &str = "detailed";

/// Quiet period (ms) a file must be still for before it is read. DCC exporters write a BVH in
/// several writes (header, then frames, sometimes a rename) well inside this; with a 0.1–0.3 s
/// detail of a 2 s shot it keeps save -> output under 1 s (measured by `unblock watch-bench`).
pub const DEFAULT_QUIET_MS: u64 = 300;

/// How to run a watch-folder daemon, as the caller gives it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WatchConfig {
    /// Folder watched recursively for `*.bvh` and their `*.toml` sidecars.
    pub dir: PathBuf,
    /// Output folder (default: `dir/detailed`); subfolders of `dir` are mirrored in it.
    pub out: Option<PathBuf>,
    /// Worker threads detailing side by side (default 1).
    pub jobs: usize,
    /// Quiet period in milliseconds (default [`DEFAULT_QUIET_MS`]).
    pub quiet_ms: u64,
    /// Process what is missing or stale, then stop (no watcher).
    pub once: bool,
    /// Model folder (default: `$UNBLOCK_MODEL`, else the built-in model).
    pub model: Option<PathBuf>,
    /// Overrides applied to every job (a re-run command replaces them for its job).
    pub request: DetailRequest,
}

impl WatchConfig {
    /// Watch `dir` with every default: output `dir/detailed`, 1 worker, 300 ms quiet period.
    pub fn new(dir: impl Into<PathBuf>) -> WatchConfig {
        WatchConfig {
            dir: dir.into(),
            out: None,
            jobs: 1,
            quiet_ms: DEFAULT_QUIET_MS,
            once: false,
            model: None,
            request: DetailRequest::default(),
        }
    }

    /// Refuses settings no daemon can run with, naming the value.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=64).contains(&self.jobs) {
            return Err(format!("worker count must be in 1..=64, got {}", self.jobs));
        }
        if self.quiet_ms > 60_000 {
            return Err(format!("quiet period must be at most 60000 ms, got {}", self.quiet_ms));
        }
        self.request.validate().map_err(|e| e.to_string())
    }

    /// The quiet period.
    pub fn quiet(&self) -> Duration {
        Duration::from_millis(self.quiet_ms)
    }

    /// The output folder as given (not yet created or canonical).
    pub fn out_dir(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(|| self.dir.join(DEFAULT_OUT_DIR))
    }

    /// Canonical watched and output folders; creates the output folder. Refuses an output folder
    /// that is the watched folder or holds it.
    pub(crate) fn roots(&self) -> Result<Roots, String> {
        let dir = std::fs::canonicalize(&self.dir).map_err(|e| format!("{}: cannot watch: {e}", self.dir.display()))?;
        if !dir.is_dir() {
            return Err(format!("{}: not a folder", self.dir.display()));
        }
        let out = self.out_dir();
        std::fs::create_dir_all(&out).map_err(|e| format!("{}: cannot create: {e}", out.display()))?;
        let out = std::fs::canonicalize(&out).map_err(|e| format!("{}: {e}", out.display()))?;
        if dir.starts_with(&out) {
            return Err(format!("output folder {} holds the watched folder {}", out.display(), dir.display()));
        }
        Ok(Roots { dir, out })
    }
}

/// The two folders the daemon works in, canonical.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Roots {
    /// The watched folder.
    pub dir: PathBuf,
    /// The output folder (never an input, never watched).
    pub out: PathBuf,
}

impl Roots {
    /// `path` relative to the watched folder, if it is inside it.
    pub fn relative<'a>(&self, path: &'a Path) -> Option<&'a Path> {
        path.strip_prefix(&self.dir).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_an_output_folder_holding_the_input() {
        let tmp = tempfile::tempdir().unwrap();
        let mut c = WatchConfig::new(tmp.path().join("a"));
        std::fs::create_dir(tmp.path().join("a")).unwrap();
        c.out = Some(tmp.path().to_path_buf());
        assert!(c.roots().unwrap_err().contains("holds the watched folder"));
        c.out = Some(tmp.path().join("a"));
        assert!(c.roots().is_err());
        c.out = None;
        let r = c.roots().unwrap();
        assert_eq!(r.out, r.dir.join(DEFAULT_OUT_DIR));
        c.jobs = 0;
        assert!(c.validate().is_err());
    }
}
