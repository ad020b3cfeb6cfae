//! Owns: what the daemon keeps in the output folder and how it reads it back: the mirrored
//! output paths, the content hash a report records, `NAME.error.txt`, the lock file that keeps a
//! second daemon off the folder, and the clean-up of temporary files a killed process left.
//!
//! A restart trusts only the folder: an input whose report records its current content hash is
//! done, one whose error file records it has failed, anything else (report missing, stale, or a
//! run killed before its report was renamed into place) runs again.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use fs4::fs_std::FileExt;

use crate::detail::{report_path, DetailRequest, Report};
use crate::watch::config::Roots;
use crate::watch::job::JobError;

/// Lock file in the output folder; it holds the pid of the daemon that owns the folder.
pub const LOCK_FILE: &str = ".unblock-watch.lock";

/// Version of what the content hash covers; bump it when that changes.
const HASH_SCHEME: &str = "unblock-watch-hash-2";

/// The hash recorded in a report's `content_hash`: 128-bit FNV-1a over this build
/// ([`crate::TOOL_VERSION`]), the BVH bytes, the sidecar bytes (or their absence), the model
/// fingerprint and the overrides, each length-prefixed. Hex, 32 digits.
pub fn content_hash(bvh: &[u8], sidecar: Option<&[u8]>, model_fingerprint: &str, request: &DetailRequest) -> String {
    const OFFSET: u128 = 0x6c62272e07bb014262b821756295c58d;
    const PRIME: u128 = 0x0000000001000000000000000000013b;
    let mut h = OFFSET;
    let mut eat = |bytes: &[u8]| {
        for b in (bytes.len() as u64).to_le_bytes().iter().chain(bytes) {
            h ^= *b as u128;
            h = h.wrapping_mul(PRIME);
        }
    };
    eat(HASH_SCHEME.as_bytes());
    eat(crate::TOOL_VERSION.as_bytes());
    eat(bvh);
    match sidecar {
        Some(s) => {
            eat(b"sidecar");
            eat(s);
        }
        None => eat(b"no sidecar"),
    }
    eat(model_fingerprint.as_bytes());
    eat(serde_json::to_string(request).unwrap_or_default().as_bytes());
    format!("{h:032x}")
}

/// `OUT/a/kick.bvh` for input `DIR/a/kick.bvh` (the extension written lower-case).
pub(crate) fn output_for(roots: &Roots, input: &Path) -> Option<PathBuf> {
    let rel = roots.relative(input)?;
    Some(roots.out.join(rel).with_extension("bvh"))
}

/// `NAME.error.txt` beside output `NAME.bvh`.
pub fn error_path(output: &Path) -> PathBuf {
    output.with_extension("error.txt")
}

/// What the output folder says about an input.
#[derive(Clone, Debug, Default)]
pub(crate) struct Recorded {
    /// The report of the output on disk.
    pub report: Option<Report>,
    /// The error file's error and the hash of the content that failed (none: always retried).
    pub error: Option<(JobError, Option<String>)>,
}

impl Recorded {
    /// Reads the report and error file of `output`; unreadable ones count as absent.
    pub fn read(output: &Path) -> Recorded {
        let report = std::fs::read(report_path(output)).ok().and_then(|b| serde_json::from_slice::<Report>(&b).ok());
        let report = report.filter(|_| output.is_file());
        let error = std::fs::read_to_string(error_path(output)).ok().map(|t| parse_error_file(&t));
        Recorded { report, error }
    }

    /// Hash of the content the output on disk was made from.
    pub fn done_hash(&self) -> Option<&str> {
        self.report.as_ref().and_then(|r| r.content_hash.as_deref())
    }

    /// Hash of the content the error file is about.
    pub fn failed_hash(&self) -> Option<&str> {
        self.error.as_ref().and_then(|(_, h)| h.as_deref())
    }
}

/// Writes `NAME.error.txt`: the error as "file:line: message" first, then one field a line.
pub(crate) fn write_error(path: &Path, error: &JobError, hash: Option<&str>) -> Result<()> {
    let flat = |s: &str| s.replace(['\r', '\n'], " ");
    let mut text = format!("{}\n\n", flat(&error.to_string()));
    if let Some(f) = &error.file {
        text.push_str(&format!("file: {}\n", flat(&f.display().to_string())));
    }
    if let Some(l) = error.line {
        text.push_str(&format!("line: {l}\n"));
    }
    text.push_str(&format!("message: {}\n", flat(&error.message)));
    if let Some(h) = hash {
        text.push_str(&format!("content-hash: {h}\n"));
    }
    crate::atomic::write(path, text.as_bytes())
}

fn parse_error_file(text: &str) -> (JobError, Option<String>) {
    let mut e = JobError { file: None, line: None, message: text.lines().next().unwrap_or_default().to_string() };
    let mut hash = None;
    for line in text.lines().skip(1) {
        if let Some((k, v)) = line.split_once(": ") {
            match k {
                "file" => e.file = Some(PathBuf::from(v)),
                "line" => e.line = v.parse().ok(),
                "message" => e.message = v.to_string(),
                "content-hash" => hash = Some(v.to_string()),
                _ => {}
            }
        }
    }
    (e, hash)
}

/// Removes `path` if it exists.
pub(crate) fn remove_if_present(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e).with_context(|| format!("removing {}", path.display())),
        _ => Ok(()),
    }
}

/// The output folder's lock, held for the daemon's life. A killed daemon's lock is released by
/// the kernel with its file descriptor, so only a live daemon keeps others out.
#[derive(Debug)]
pub(crate) struct OutputLock {
    _file: File,
}

/// Why the output folder could not be locked.
pub(crate) enum LockFailure {
    /// Another live daemon holds it (its pid, if it had written it yet).
    Held(Option<u32>),
    Io(std::io::Error),
}

impl OutputLock {
    /// Locks `out/LOCK_FILE` and writes this process's pid into it. The pid is written in place,
    /// not by rename: a renamed-in file would be a new, unlocked inode.
    pub fn acquire(out: &Path) -> Result<OutputLock, LockFailure> {
        let path = out.join(LOCK_FILE);
        let mut file =
            std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(LockFailure::Io)?;
        if !FileExt::try_lock_exclusive(&file).map_err(LockFailure::Io)? {
            // The holder truncates then writes its pid: give it a moment if we caught it between.
            for _ in 0..20 {
                let mut text = String::new();
                let _ = file.rewind();
                let _ = file.read_to_string(&mut text);
                if let Ok(pid) = text.trim().parse() {
                    return Err(LockFailure::Held(Some(pid)));
                }
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            return Err(LockFailure::Held(None));
        }
        file.set_len(0).map_err(LockFailure::Io)?;
        file.rewind().map_err(LockFailure::Io)?;
        file.write_all(format!("{}\n", std::process::id()).as_bytes()).map_err(LockFailure::Io)?;
        file.flush().map_err(LockFailure::Io)?;
        Ok(OutputLock { _file: file })
    }
}

/// Removes `.unblock-PID-N.tmp` files under `out` whose process is gone (a daemon or `unblock
/// detail` killed mid-write); a live process's temporary files are left alone.
pub(crate) fn clean_stale_temps(out: &Path) {
    let Ok(entries) = std::fs::read_dir(out) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        let name = entry.file_name().to_string_lossy().into_owned();
        if kind.is_dir() {
            clean_stale_temps(&path);
        } else if let Some(pid) = name.strip_prefix(".unblock-").and_then(|r| r.strip_suffix(".tmp")).and_then(|r| r.split('-').next()) {
            let alive = pid.parse::<u32>().map(|p| p == std::process::id() || Path::new(&format!("/proc/{p}")).exists());
            if matches!(alive, Ok(false)) && cfg!(target_os = "linux") {
                let _ = std::fs::remove_file(&path);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::method::Method;

    #[test]
    fn hash_covers_every_part() {
        let r = DetailRequest::default();
        let base = content_hash(b"bvh", Some(b"toml"), "m1", &r);
        assert_eq!(base.len(), 32);
        assert_eq!(base, content_hash(b"bvh", Some(b"toml"), "m1", &r));
        assert_ne!(base, content_hash(b"bvh2", Some(b"toml"), "m1", &r));
        assert_ne!(base, content_hash(b"bvh", None, "m1", &r));
        assert_ne!(base, content_hash(b"bvh", Some(b""), "m1", &r));
        assert_ne!(base, content_hash(b"bvh", Some(b"toml"), "m2", &r));
        let blend = DetailRequest { method: Some(Method::Blend), ..r };
        assert_ne!(base, content_hash(b"bvh", Some(b"toml"), "m1", &blend));
        // Length prefixes: moving bytes between the parts changes the hash.
        assert_ne!(content_hash(b"ab", Some(b"c"), "m", &r), content_hash(b"a", Some(b"bc"), "m", &r));
    }

    #[test]
    fn error_file_reads_back() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("x.error.txt");
        let e = JobError { file: Some("/in/x.bvh".into()), line: Some(7), message: "bad\nthing".into() };
        write_error(&p, &e, Some("abc")).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.starts_with("/in/x.bvh:7: bad thing\n"), "{text}");
        let (back, hash) = parse_error_file(&text);
        assert_eq!(back, JobError { message: "bad thing".into(), ..e });
        assert_eq!(hash.as_deref(), Some("abc"));
    }

    #[test]
    fn lock_keeps_a_second_holder_out_and_names_the_pid() {
        let tmp = tempfile::tempdir().unwrap();
        let first = OutputLock::acquire(tmp.path()).ok().unwrap();
        match OutputLock::acquire(tmp.path()) {
            Err(LockFailure::Held(Some(pid))) => assert_eq!(pid, std::process::id()),
            _ => panic!("second lock should be refused"),
        }
        drop(first);
        assert!(OutputLock::acquire(tmp.path()).is_ok());
    }

    #[test]
    fn stale_temps_of_dead_processes_are_removed() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::create_dir(tmp.path().join("a")).unwrap();
        let dead = tmp.path().join("a/.unblock-4000000000-1.tmp");
        let live = tmp.path().join(format!(".unblock-{}-1.tmp", std::process::id()));
        std::fs::write(&dead, b"x").unwrap();
        std::fs::write(&live, b"x").unwrap();
        clean_stale_temps(tmp.path());
        assert!(!dead.exists());
        assert!(live.exists());
    }
}
