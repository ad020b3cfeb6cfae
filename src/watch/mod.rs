//! Owns: the watch-folder daemon: a folder of blocking files (`*.bvh` and their `*.toml`
//! sidecars) kept detailed into an output folder as the animator saves them.
//!
//! A save is read only once the file has been still for a quiet period (`scan`), hashed with
//! its sidecar, the model and the options, and detailed on a worker thread unless the output
//! folder already holds a report of that hash (`output`). A newer save cancels the run of an
//! older one through the [`Progress`](crate::model::Progress) callback (`daemon`). Clients (the
//! headless logger, the dashboard) read [`Event`]s and pull [`JobSnapshot`]s (`job`), and send
//! commands through a [`Control`].
//!
//! Threads: the file-system watcher (notify's own thread) and every client only send messages
//! to one coordinator thread, which owns the job table and never details; `jobs` worker threads
//! detail. Nothing polls: the coordinator sleeps until a message or the next quiet deadline.
//!
//! ```no_run
//! # fn main() -> anyhow::Result<()> {
//! use unblock::watch::{Daemon, EventKind, WatchConfig};
//! let daemon = Daemon::start(WatchConfig::new("shots"))?;
//! for event in daemon.events() {
//!     if let EventKind::Done { output, .. } = &event.kind {
//!         println!("wrote {}", output.display());
//!     }
//! }
//! # Ok(()) }
//! ```

mod config;
mod daemon;
mod job;
mod output;
mod scan;
mod worker;

pub use config::{WatchConfig, DEFAULT_OUT_DIR, DEFAULT_QUIET_MS};
pub use daemon::{Control, Daemon, WatchError};
pub use job::{Event, EventKind, JobError, JobId, JobSnapshot, JobState, KeyRetiming, QueueReason, StepProgress};
pub use output::{content_hash, error_path, LOCK_FILE};
