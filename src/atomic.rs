//! Atomic file writes: everything this tool writes (BVH, reports, weights, checkpoints, caches)
//! goes to a temporary file in the destination folder first and is then renamed into place, so a
//! reader (a DCC tool, a resumed training run) never sees a half-written file.

use std::path::Path;

use anyhow::{Context, Result};

/// Writes `path` by letting `write` fill a temporary file beside it, then renaming it over `path`.
/// On failure the temporary file is removed and `path` is left as it was.
pub fn write_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    path.file_name().context("path has no file name")?;
    // Short and unique (a 250-byte output name must still fit; threads write side by side).
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".unblock-{}-{n}.tmp", std::process::id()));
    let result = write(&tmp)
        .with_context(|| format!("writing {}", tmp.display()))
        .and_then(|_| std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display())));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |tmp| Ok(std::fs::write(tmp, bytes)?))
}
