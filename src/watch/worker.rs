//! Owns: one detail run on a worker thread: the bytes the coordinator read and hashed are parsed,
//! resolved, detailed and written to the output folder; progress goes back to the coordinator
//! (at most every [`PROGRESS_INTERVAL`]) and a raised cancel flag stops the run between steps.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::detail::{self, DetailError, DetailOptions, DetailRequest, Report, Shot};
use crate::model::method::Method;
use crate::model::Prior;
use crate::watch::daemon::Msg;
use crate::watch::job::JobId;

/// Least time between two progress messages of a run: a 2 s shot takes ~250 steps/s, which
/// would otherwise be 250 events/s for a client to draw.
pub(crate) const PROGRESS_INTERVAL: Duration = Duration::from_millis(100);

/// One run for a worker: the input as read when it settled.
pub(crate) struct Task {
    pub job: JobId,
    pub run: u32,
    pub input: PathBuf,
    pub output: PathBuf,
    pub bvh: Vec<u8>,
    pub sidecar: Option<Vec<u8>>,
    pub hash: String,
    pub request: DetailRequest,
    pub cancel: Arc<AtomicBool>,
}

/// What a worker tells the coordinator.
pub(crate) enum WorkerMsg {
    /// The options are resolved; sampling starts.
    Started {
        job: JobId,
        run: u32,
        method: Method,
        label: String,
    },
    Progress {
        job: JobId,
        run: u32,
        done: usize,
        total: usize,
    },
    /// The run is over (written, failed or cancelled); the worker is free again.
    Finished {
        worker: usize,
        job: JobId,
        run: u32,
        outcome: Outcome,
        duration_s: f64,
    },
}

pub(crate) enum Outcome {
    /// Output and report written.
    Written {
        report: Box<Report>,
        method: Method,
    },
    Failed(DetailError),
    Cancelled,
}

/// Runs tasks from `tasks` until the coordinator drops its end.
pub(crate) fn work(index: usize, prior: Arc<Prior>, tasks: Receiver<Task>, to_coordinator: Sender<Msg>) {
    while let Ok(task) = tasks.recv() {
        let started = Instant::now();
        // A panic in one run fails that job, not the daemon.
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&prior, &task, &to_coordinator)))
            .unwrap_or_else(|p| Outcome::Failed(DetailError::Internal(anyhow::anyhow!("detailing panicked: {}", panic_text(&p)))));
        let msg = WorkerMsg::Finished { worker: index, job: task.job, run: task.run, outcome, duration_s: started.elapsed().as_secs_f64() };
        if to_coordinator.send(Msg::Worker(msg)).is_err() {
            break;
        }
    }
}

pub(crate) fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

fn run(prior: &Prior, task: &Task, tx: &Sender<Msg>) -> Outcome {
    let cancelled = || task.cancel.load(Ordering::Relaxed);
    let shot = match Shot::parse(&task.input, &task.bvh, task.sidecar.as_deref()) {
        Ok(s) => s,
        Err(e) => return Outcome::Failed(e),
    };
    let opts = match DetailOptions::resolve(&shot, &task.request) {
        Ok(o) => o,
        Err(e) => return Outcome::Failed(e),
    };
    let method = opts.method.name().parse::<Method>().unwrap_or_default();
    let label = detail::method_label(&opts.method, opts.tolerance);
    let _ = tx.send(Msg::Worker(WorkerMsg::Started { job: task.job, run: task.run, method, label }));
    let mut last_sent: Option<Instant> = None;
    let mut progress = |done: usize, total: usize| {
        if cancelled() {
            return false;
        }
        if last_sent.is_none_or(|t| t.elapsed() >= PROGRESS_INTERVAL) {
            last_sent = Some(Instant::now());
            let _ = tx.send(Msg::Worker(WorkerMsg::Progress { job: task.job, run: task.run, done, total }));
        }
        true
    };
    let mut done = match detail::detail(prior, &shot, &opts, &mut progress) {
        Ok(d) => d,
        Err(DetailError::Cancelled) => return Outcome::Cancelled,
        Err(e) => return Outcome::Failed(e),
    };
    // A newer save may have arrived during the last steps: do not publish this one.
    if cancelled() {
        return Outcome::Cancelled;
    }
    done.report.content_hash = Some(task.hash.clone());
    match done.write(&task.output) {
        Ok(_) => Outcome::Written { report: Box::new(done.report), method },
        Err(e) => Outcome::Failed(e),
    }
}
