//! Owns: which paths are inputs, and when an input may be read. [`input_key`] maps a changed
//! path to the BVH whose job it belongs to (a sidecar `x.toml` to `x.bvh`) and ignores the output
//! folder, hidden files, our temporary files and `unblock detail`'s outputs; [`walk`] lists the
//! inputs at start-up; [`watch_plan`] watches the folder without the output folder in it; and
//! [`Settler`] debounces: an input is ready once its BVH and sidecar have kept their size and
//! modification time for the quiet period.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use crate::detail::is_detail_output;
use crate::detail::sidecar::Sidecar;
use crate::watch::config::Roots;

/// The job key (the input BVH) a changed `path` belongs to, or None if it is no input.
pub(crate) fn input_key(roots: &Roots, path: &Path) -> Option<PathBuf> {
    let rel = roots.relative(path)?;
    if path.starts_with(&roots.out)
        || rel.as_os_str().is_empty()
        || rel.components().any(|c| c.as_os_str().to_string_lossy().starts_with('.'))
    {
        return None;
    }
    let ext = path.extension()?.to_string_lossy().to_ascii_lowercase();
    let bvh = match ext.as_str() {
        "bvh" => path.to_path_buf(),
        "toml" => {
            let lower = path.with_extension("bvh");
            let upper = path.with_extension("BVH");
            if !lower.exists() && upper.exists() {
                upper
            } else {
                lower
            }
        }
        _ => return None,
    };
    (!is_detail_output(&bvh)).then_some(bvh)
}

/// The sidecar of job key `bvh`.
pub(crate) fn sidecar_of(bvh: &Path) -> PathBuf {
    Sidecar::path_for(bvh)
}

/// Every input BVH under `dir` (not following folder links, skipping hidden folders and the
/// output folder), sorted.
pub(crate) fn walk(roots: &Roots, dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            let Ok(kind) = entry.file_type() else {
                continue;
            };
            if kind.is_dir() {
                if path != roots.out && !entry.file_name().to_string_lossy().starts_with('.') {
                    stack.push(path);
                }
            } else if let Some(key) = input_key(roots, &path).filter(|k| *k == path) {
                found.push(key);
            }
        }
    }
    found.sort();
    found
}

/// What to watch so the output folder is not watched: a folder that holds the output folder is
/// watched alone (non-recursively) and its other subfolders recursively. `true`: recursive.
pub(crate) fn watch_plan(roots: &Roots) -> Vec<(PathBuf, bool)> {
    let mut plan = Vec::new();
    let mut stack = vec![roots.dir.clone()];
    while let Some(d) = stack.pop() {
        if !roots.out.starts_with(&d) {
            plan.push((d, true));
            continue;
        }
        plan.push((d.clone(), false));
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path != roots.out && entry.file_type().map(|k| k.is_dir()).unwrap_or(false) && !is_hidden(&path) {
                stack.push(path);
            }
        }
    }
    plan
}

/// A folder a non-recursive watch of its parent reported: does it need a recursive watch of its
/// own (it is inside the watched folder, not hidden, and neither is nor holds the output)?
pub(crate) fn needs_own_watch(roots: &Roots, dir: &Path) -> bool {
    roots.relative(dir).is_some_and(|r| !r.as_os_str().is_empty())
        && !is_hidden(dir)
        && !roots.out.starts_with(dir)
        && !dir.starts_with(&roots.out)
}

fn is_hidden(path: &Path) -> bool {
    path.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.'))
}

/// Size and modification time of one file, or its absence.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Stamp {
    pub len: u64,
    pub modified: Option<SystemTime>,
    pub regular: bool,
}

/// The stamps of an input's BVH and sidecar.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Stamps {
    pub bvh: Option<Stamp>,
    pub sidecar: Option<Stamp>,
}

fn stamp(path: &Path) -> Option<Stamp> {
    let m = std::fs::metadata(path).ok()?;
    Some(Stamp { len: m.len(), modified: m.modified().ok(), regular: m.is_file() })
}

impl Stamps {
    /// Stats job key `bvh` and its sidecar now.
    pub fn of(bvh: &Path) -> Stamps {
        Stamps { bvh: stamp(bvh), sidecar: stamp(&sidecar_of(bvh)) }
    }

    /// The newest modification time of the two.
    fn newest(&self) -> Option<SystemTime> {
        [self.bvh, self.sidecar].iter().flatten().filter_map(|s| s.modified).max()
    }
}

struct Pending {
    seen: Stamps,
    since: Instant,
}

/// The debouncer: inputs that changed, each waiting for its quiet period.
pub(crate) struct Settler {
    quiet: Duration,
    pending: HashMap<PathBuf, Pending>,
}

impl Settler {
    pub fn new(quiet: Duration) -> Settler {
        Settler { quiet, pending: HashMap::new() }
    }

    /// `key` (or its sidecar) just changed: its quiet period starts again.
    pub fn touch(&mut self, key: &Path, now: Instant) {
        self.pending.insert(key.to_path_buf(), Pending { seen: Stamps::of(key), since: now });
    }

    /// `key` exists but no change was seen (start-up, a re-run): ready at once if its files were
    /// last modified more than a quiet period ago, else after one.
    pub fn touch_existing(&mut self, key: &Path, now: Instant) {
        let seen = Stamps::of(key);
        let old = seen.newest().and_then(|m| m.elapsed().ok()).is_some_and(|age| age >= self.quiet);
        let since = if old { now.checked_sub(self.quiet).unwrap_or(now) } else { now };
        self.pending.entry(key.to_path_buf()).or_insert(Pending { seen, since });
    }

    /// When the next input's quiet period ends.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.pending.values().map(|p| p.since + self.quiet).min()
    }

    /// Inputs whose quiet period is over and whose stamps still match, with those stamps. An
    /// input whose stamps moved without an event waits another quiet period.
    pub fn take_settled(&mut self, now: Instant) -> Vec<(PathBuf, Stamps)> {
        let quiet = self.quiet;
        let due: Vec<PathBuf> = self.pending.iter().filter(|(_, p)| p.since + quiet <= now).map(|(k, _)| k.clone()).collect();
        let mut settled = Vec::new();
        for key in due {
            let current = Stamps::of(&key);
            let p = self.pending.get_mut(&key).expect("due key is pending");
            if current == p.seen {
                self.pending.remove(&key);
                settled.push((key, current));
            } else {
                *p = Pending { seen: current, since: now };
            }
        }
        settled.sort_by(|a, b| a.0.cmp(&b.0));
        settled
    }

    /// Nothing is waiting.
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// `key` is waiting for its quiet period.
    pub fn is_pending(&self, key: &Path) -> bool {
        self.pending.contains_key(key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roots(tmp: &Path) -> Roots {
        let dir = tmp.canonicalize().unwrap();
        Roots { out: dir.join("detailed"), dir }
    }

    #[test]
    fn only_inputs_are_keys() {
        let tmp = tempfile::tempdir().unwrap();
        let r = roots(tmp.path());
        let d = &r.dir;
        assert_eq!(input_key(&r, &d.join("a/kick.bvh")), Some(d.join("a/kick.bvh")));
        assert_eq!(input_key(&r, &d.join("a/kick.toml")), Some(d.join("a/kick.bvh")));
        assert_eq!(input_key(&r, &d.join("detailed/kick.bvh")), None);
        assert_eq!(input_key(&r, &d.join("detailed/a/kick.toml")), None);
        assert_eq!(input_key(&r, &d.join(".unblock-1-2.tmp")), None);
        assert_eq!(input_key(&r, &d.join(".hidden/kick.bvh")), None);
        assert_eq!(input_key(&r, &d.join(".kick.bvh")), None);
        assert_eq!(input_key(&r, &d.join("kick.detailed.bvh")), None);
        assert_eq!(input_key(&r, &d.join("kick.report.json")), None);
        assert_eq!(input_key(&r, Path::new("/elsewhere/kick.bvh")), None);
    }

    #[test]
    fn plan_leaves_the_output_folder_out() {
        let tmp = tempfile::tempdir().unwrap();
        let r = roots(tmp.path());
        for d in ["a/b", "detailed/a", ".git"] {
            std::fs::create_dir_all(r.dir.join(d)).unwrap();
        }
        let mut plan = watch_plan(&r);
        plan.sort();
        assert_eq!(plan, vec![(r.dir.clone(), false), (r.dir.join("a"), true)]);
        assert!(needs_own_watch(&r, &r.dir.join("new")));
        assert!(!needs_own_watch(&r, &r.dir.join("detailed")));
        assert!(!needs_own_watch(&r, &r.dir.join(".cache")));
    }

    #[test]
    fn settles_after_the_quiet_period_and_restarts_on_change() {
        let tmp = tempfile::tempdir().unwrap();
        let key = tmp.path().join("k.bvh");
        std::fs::write(&key, b"one").unwrap();
        let q = Duration::from_millis(100);
        let mut s = Settler::new(q);
        let t0 = Instant::now();
        s.touch(&key, t0);
        assert_eq!(s.next_deadline(), Some(t0 + q));
        assert!(s.take_settled(t0 + q / 2).is_empty());
        // Changed without an event: waits again.
        std::fs::write(&key, b"longer").unwrap();
        assert!(s.take_settled(t0 + q).is_empty());
        assert!(s.is_pending(&key));
        let settled = s.take_settled(t0 + 2 * q);
        assert_eq!(settled.len(), 1);
        assert_eq!(settled[0].1.bvh.unwrap().len, 6);
        assert!(s.is_empty());
    }
}
