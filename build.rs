//! Records which commit the binary was built from (`UNBLOCK_COMMIT`, with `-dirty` when tracked
//! files differ from it), so a report names the build that made it and the watcher re-details
//! outputs an older build made.

use std::path::Path;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok().filter(|o| o.status.success())?;
    Some(String::from_utf8(out.stdout).ok()?.trim().to_string())
}

fn main() {
    let commit = git(&["rev-parse", "--short=12", "HEAD"]).filter(|s| !s.is_empty());
    // No optional locks: a plain `git status` refreshes .git/index, and a rewritten index would
    // make the next build compile everything again.
    let dirty = git(&["--no-optional-locks", "status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    let version = match commit {
        Some(c) if dirty => format!("{c}-dirty"),
        Some(c) => c,
        None => "unknown".into(),
    };
    println!("cargo:rustc-env=UNBLOCK_COMMIT={version}");
    println!("cargo:rerun-if-changed=build.rs");
    // A new commit moves HEAD or the branch it names, an edit to the sources can make the build
    // dirty; outside a git checkout there is nothing to watch.
    for path in [".git/HEAD", ".git/refs/heads", ".git/packed-refs", "src", "Cargo.toml"] {
        if Path::new(path).exists() {
            println!("cargo:rerun-if-changed={path}");
        }
    }
}
