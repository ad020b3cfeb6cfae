//! Owns: the daemon's threads and its job table. [`Daemon::start`] locks the output folder, loads
//! the model once, and starts the watcher, one coordinator and the workers. The coordinator turns
//! settled saves into runs: it reads and hashes the input, decides "unchanged" against the
//! output folder, queues, supersedes (a newer save cancels the older run through its cancel flag,
//! and the newer content waits until that run has returned, so results of one input are written
//! in save order and a stale one never lands over a newer one), writes error files, and publishes
//! snapshots and events. [`Control`] sends it commands from any thread.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Instant;

use notify::event::{AccessKind, AccessMode, ModifyKind};
use notify::{RecommendedWatcher, RecursiveMode, Watcher};

use crate::detail::{DetailError, DetailRequest};
use crate::model::Prior;
use crate::watch::config::{Roots, WatchConfig};
use crate::watch::job::{now_unix, Event, EventKind, JobError, JobId, JobSnapshot, JobState, KeyRetiming, QueueReason, StepProgress};
use crate::watch::output::{self, content_hash, error_path, output_for, LockFailure, OutputLock, Recorded};
use crate::watch::scan::{self, input_key, sidecar_of, Settler, Stamps};
use crate::watch::worker::{self, Outcome, Task, WorkerMsg};

/// Why a daemon could not start or a command was refused.
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    /// A setting is out of range, or a folder cannot be used.
    #[error("{0}")]
    Config(String),
    /// Another live daemon owns the output folder.
    #[error("{} is in use by another watch daemon (pid {}, lock file {})", out.display(), pid.map_or("unknown".to_string(), |p| p.to_string()), lock.display())]
    Locked { out: PathBuf, lock: PathBuf, pid: Option<u32> },
    #[error("{}: cannot lock: {source}", path.display())]
    Lock { path: PathBuf, source: std::io::Error },
    #[error("loading the model: {0:#}")]
    Model(anyhow::Error),
    #[error("{}: cannot watch: {source}", path.display())]
    Watch { path: PathBuf, source: notify::Error },
    /// A re-run named a file that is no input of the watched folder.
    #[error("{}: not a blocking file of {}", path.display(), dir.display())]
    NotAnInput { path: PathBuf, dir: PathBuf },
    #[error(transparent)]
    Request(Box<DetailError>),
    /// The daemon has stopped; commands go nowhere.
    #[error("the watch daemon has stopped")]
    Stopped,
    /// The coordinator thread panicked.
    #[error("the watch daemon crashed: {0}")]
    Crashed(String),
}

/// What the coordinator hears.
pub(crate) enum Msg {
    Fs(notify::Result<notify::Event>),
    Cmd(Command),
    Worker(WorkerMsg),
}

pub(crate) enum Command {
    Rerun { key: PathBuf, request: DetailRequest },
    Shutdown,
}

/// State the coordinator publishes and clients read.
struct Shared {
    jobs: Mutex<BTreeMap<JobId, JobSnapshot>>,
    subscribers: Mutex<Vec<Sender<Event>>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Sends commands to a running daemon; cheap to clone, usable from any thread (a signal
/// handler's, a dashboard's).
#[derive(Clone)]
pub struct Control {
    tx: Sender<Msg>,
    roots: Arc<Roots>,
}

impl Control {
    /// Runs `path`'s job again with `request` (e.g. a method override from the dashboard), even
    /// if nothing changed; the job keeps `request` for its later saves. `path`: absolute, or
    /// relative to the watched folder; a sidecar stands for its BVH.
    pub fn rerun(&self, path: &Path, request: DetailRequest) -> Result<(), WatchError> {
        request.validate().map_err(|e| WatchError::Request(Box::new(e)))?;
        let key = self.resolve(path)?;
        self.tx.send(Msg::Cmd(Command::Rerun { key, request })).map_err(|_| WatchError::Stopped)
    }

    /// Asks the daemon to stop: running jobs are cancelled, queued ones dropped. Returns at once.
    pub fn shutdown(&self) {
        let _ = self.tx.send(Msg::Cmd(Command::Shutdown));
    }

    fn resolve(&self, path: &Path) -> Result<PathBuf, WatchError> {
        let abs = if path.is_absolute() { path.to_path_buf() } else { self.roots.dir.join(path) };
        let not_input = || WatchError::NotAnInput { path: path.to_path_buf(), dir: self.roots.dir.clone() };
        let parent = abs.parent().and_then(|p| std::fs::canonicalize(p).ok()).ok_or_else(not_input)?;
        let abs = parent.join(abs.file_name().ok_or_else(not_input)?);
        input_key(&self.roots, &abs).filter(|k| k.exists()).ok_or_else(not_input)
    }
}

/// A running watch-folder daemon. Dropping it shuts it down.
pub struct Daemon {
    control: Control,
    first_events: Mutex<Option<Receiver<Event>>>,
    shared: Arc<Shared>,
    coordinator: Option<JoinHandle<()>>,
    fingerprint: String,
    model_source: String,
}

impl Daemon {
    /// Locks the output folder, loads the model, starts watching (unless `config.once`) and
    /// starts the start-up scan; returns at once. Refuses when another live daemon holds the
    /// output folder, naming its pid.
    pub fn start(config: WatchConfig) -> Result<Daemon, WatchError> {
        config.validate().map_err(WatchError::Config)?;
        let roots = config.roots().map_err(WatchError::Config)?;
        let lock_path = roots.out.join(output::LOCK_FILE);
        let lock = OutputLock::acquire(&roots.out).map_err(|e| match e {
            LockFailure::Held(pid) => WatchError::Locked { out: roots.out.clone(), lock: lock_path.clone(), pid },
            LockFailure::Io(source) => WatchError::Lock { path: lock_path.clone(), source },
        })?;
        output::clean_stale_temps(&roots.out);
        let prior = Arc::new(Prior::load_or_default(config.model.as_deref()).map_err(WatchError::Model)?);
        let fingerprint = prior.fingerprint();
        let model_source = prior.source.clone();

        let (tx, rx) = mpsc::channel();
        let mut flat_watched = HashSet::new();
        let watcher = if config.once {
            None
        } else {
            let fs_tx = tx.clone();
            let mut w = notify::recommended_watcher(move |res| {
                let _ = fs_tx.send(Msg::Fs(res));
            })
            .map_err(|source| WatchError::Watch { path: roots.dir.clone(), source })?;
            for (dir, recursive) in scan::watch_plan(&roots) {
                let mode = if recursive { RecursiveMode::Recursive } else { RecursiveMode::NonRecursive };
                w.watch(&dir, mode).map_err(|source| WatchError::Watch { path: dir.clone(), source })?;
                if !recursive {
                    flat_watched.insert(dir);
                }
            }
            Some(w)
        };

        let mut workers = Vec::new();
        let mut worker_handles = Vec::new();
        for i in 0..config.jobs {
            let (task_tx, task_rx) = mpsc::channel();
            let (prior, to_coordinator) = (prior.clone(), tx.clone());
            let handle = std::thread::Builder::new()
                .name(format!("unblock-watch-worker-{i}"))
                .spawn(move || worker::work(i, prior, task_rx, to_coordinator))
                .map_err(|e| WatchError::Config(format!("cannot start a worker thread: {e}")))?;
            workers.push(task_tx);
            worker_handles.push(handle);
        }

        let (event_tx, event_rx) = mpsc::channel();
        let shared = Arc::new(Shared { jobs: Mutex::new(BTreeMap::new()), subscribers: Mutex::new(vec![event_tx]) });
        let roots = Arc::new(roots);
        let coordinator = Coordinator {
            roots: (*roots).clone(),
            request: config.request.clone(),
            once: config.once,
            fingerprint: fingerprint.clone(),
            shared: shared.clone(),
            rx,
            _lock: lock,
            watcher,
            flat_watched,
            settler: Settler::new(config.quiet()),
            jobs: HashMap::new(),
            by_key: HashMap::new(),
            startup: HashSet::new(),
            queue: VecDeque::new(),
            idle_workers: (0..workers.len()).rev().collect(),
            workers,
            worker_handles,
            next_id: 1,
            idle_reported: false,
            stopping: false,
        };
        let handle = std::thread::Builder::new()
            .name("unblock-watch".into())
            .spawn(move || coordinator.run())
            .map_err(|e| WatchError::Config(format!("cannot start the coordinator thread: {e}")))?;
        Ok(Daemon {
            control: Control { tx, roots },
            first_events: Mutex::new(Some(event_rx)),
            shared,
            coordinator: Some(handle),
            fingerprint,
            model_source,
        })
    }

    /// The events: the first call gets every event since the start (they queue up until it is
    /// made); later calls subscribe from now on. The channel closes when the daemon stops.
    pub fn events(&self) -> Receiver<Event> {
        if let Some(rx) = lock(&self.first_events).take() {
            return rx;
        }
        let (tx, rx) = mpsc::channel();
        lock(&self.shared.subscribers).push(tx);
        rx
    }

    /// Every job, in discovery order.
    pub fn jobs(&self) -> Vec<JobSnapshot> {
        lock(&self.shared.jobs).values().cloned().collect()
    }

    /// The job of `file` (absolute, or relative to the watched folder).
    pub fn job(&self, file: &Path) -> Option<JobSnapshot> {
        lock(&self.shared.jobs).values().find(|j| j.file == file || j.input == file).cloned()
    }

    /// A handle for commands from other threads.
    pub fn control(&self) -> Control {
        self.control.clone()
    }

    /// See [`Control::rerun`].
    pub fn rerun(&self, path: &Path, request: DetailRequest) -> Result<(), WatchError> {
        self.control.rerun(path, request)
    }

    /// The watched folder (canonical).
    pub fn dir(&self) -> &Path {
        &self.control.roots.dir
    }

    /// The output folder (canonical).
    pub fn out_dir(&self) -> &Path {
        &self.control.roots.out
    }

    /// Fingerprint of the loaded model (part of every content hash).
    pub fn model_fingerprint(&self) -> &str {
        &self.fingerprint
    }

    /// Where the model came from (a folder, or "built-in").
    pub fn model_source(&self) -> &str {
        &self.model_source
    }

    /// Blocks until the daemon stops: with `once`, when everything is processed; else after a
    /// [`Control::shutdown`].
    /// Fails only if the coordinator panicked (a bug; the output folder is unlocked either way).
    pub fn wait(&mut self) -> Result<(), WatchError> {
        match self.coordinator.take().map(JoinHandle::join) {
            Some(Err(p)) => Err(WatchError::Crashed(crate::watch::worker::panic_text(&p))),
            _ => Ok(()),
        }
    }

    /// Cancels running jobs and waits for the daemon to stop (the output folder is unlocked).
    pub fn shutdown(&mut self) -> Result<(), WatchError> {
        self.control.shutdown();
        self.wait()
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// A run handed to a worker.
struct Running {
    run: u32,
    hash: String,
    stamps: Stamps,
    cancel: Arc<AtomicBool>,
    /// A newer save (or shutdown) cancelled it; its outcome is not the job's.
    superseded: bool,
}

/// An input as read when it settled, waiting to run.
struct Content {
    bvh: Vec<u8>,
    sidecar: Option<Vec<u8>>,
    hash: String,
    stamps: Stamps,
    reason: QueueReason,
    force: bool,
}

/// The coordinator's private record of one job (its public face is the snapshot in `Shared`).
struct Job {
    key: PathBuf,
    rel: PathBuf,
    output: PathBuf,
    request: DetailRequest,
    recorded: Recorded,
    running: Option<Running>,
    pending: Option<Content>,
    /// The next settle runs even if unchanged, for this reason (a re-run command).
    force: Option<QueueReason>,
    present: bool,
    runs: u32,
}

struct Coordinator {
    roots: Roots,
    request: DetailRequest,
    once: bool,
    fingerprint: String,
    shared: Arc<Shared>,
    rx: Receiver<Msg>,
    _lock: OutputLock,
    watcher: Option<RecommendedWatcher>,
    /// Folders watched non-recursively (they hold the output folder).
    flat_watched: HashSet<PathBuf>,
    settler: Settler,
    jobs: HashMap<JobId, Job>,
    by_key: HashMap<PathBuf, JobId>,
    /// Inputs found by the start-up scan and not yet settled.
    startup: HashSet<PathBuf>,
    queue: VecDeque<JobId>,
    workers: Vec<Sender<Task>>,
    idle_workers: Vec<usize>,
    worker_handles: Vec<JoinHandle<()>>,
    next_id: JobId,
    idle_reported: bool,
    stopping: bool,
}

impl Coordinator {
    fn run(mut self) {
        let now = Instant::now();
        let found = scan::walk(&self.roots, &self.roots.dir.clone());
        for key in &found {
            self.settler.touch_existing(key, now);
            self.startup.insert(key.clone());
        }
        self.broadcast(Event::daemon(EventKind::Ready { inputs: found.len(), out: self.roots.out.clone(), pid: std::process::id() }));
        loop {
            if self.stopping && self.running_count() == 0 {
                break;
            }
            let deadline = if self.stopping { None } else { self.settler.next_deadline() };
            let msg = match deadline {
                Some(d) => match self.rx.recv_timeout(d.saturating_duration_since(Instant::now())) {
                    Ok(m) => Some(m),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => break,
                },
                None => match self.rx.recv() {
                    Ok(m) => Some(m),
                    Err(_) => break,
                },
            };
            if let Some(m) = msg {
                self.handle(m);
            }
            if !self.stopping {
                for (key, stamps) in self.settler.take_settled(Instant::now()) {
                    self.settled(&key, stamps);
                }
                self.dispatch();
            }
            let idle = self.is_idle();
            if idle && !self.idle_reported {
                self.broadcast(Event::daemon(EventKind::Idle));
            }
            self.idle_reported = idle;
            if self.once && idle {
                self.stopping = true;
            }
        }
        self.workers.clear();
        for h in self.worker_handles.drain(..) {
            let _ = h.join();
        }
        self.watcher = None;
        self.broadcast(Event::daemon(EventKind::Stopped));
        lock(&self.shared.subscribers).clear();
    }

    fn handle(&mut self, msg: Msg) {
        match msg {
            Msg::Fs(res) => self.on_fs(res),
            Msg::Cmd(Command::Shutdown) => self.stop(),
            Msg::Cmd(Command::Rerun { key, request }) => {
                if self.stopping {
                    return;
                }
                let id = self.job_for(&key);
                let job = self.jobs.get_mut(&id).expect("job exists");
                job.request = request.clone();
                job.force = Some(QueueReason::Rerun);
                self.snap(id, |s| s.request = request);
                self.settler.touch_existing(&key, Instant::now());
            }
            Msg::Worker(WorkerMsg::Started { job, run, method, label }) => {
                if self.is_current(job, run) {
                    self.snap(job, |s| {
                        s.method = Some(method);
                        s.method_label = Some(label.clone());
                    });
                    self.emit(job, EventKind::Started { run, method, label });
                }
            }
            Msg::Worker(WorkerMsg::Progress { job, run, done, total }) => {
                if self.is_current(job, run) {
                    self.snap(job, |s| s.progress = Some(StepProgress { done, total }));
                    self.emit(job, EventKind::Progress { done, total });
                }
            }
            Msg::Worker(WorkerMsg::Finished { worker, job, run, outcome, duration_s }) => {
                self.finished(worker, job, run, outcome, duration_s)
            }
        }
    }

    /// A watcher event: every input it names starts its quiet period again.
    fn on_fs(&mut self, res: notify::Result<notify::Event>) {
        let ev = match res {
            Ok(ev) => ev,
            Err(e) => return self.warn(format!("watcher: {e}")),
        };
        let now = Instant::now();
        if ev.need_rescan() {
            // The kernel queue overflowed: look at everything again.
            for key in scan::walk(&self.roots, &self.roots.dir.clone()) {
                self.changed(&key, now);
            }
            return;
        }
        // Opening and reading (ours included) change nothing.
        if matches!(ev.kind, notify::EventKind::Access(a) if a != AccessKind::Close(AccessMode::Write)) {
            return;
        }
        for path in &ev.paths {
            if let Some(key) = input_key(&self.roots, path) {
                self.changed(&key, now);
            } else if path.starts_with(&self.roots.out) || self.roots.relative(path).is_none() {
                continue;
            } else if matches!(
                ev.kind,
                notify::EventKind::Create(_)
                    | notify::EventKind::Modify(ModifyKind::Name(_))
                    | notify::EventKind::Any
                    | notify::EventKind::Other
            ) && path.is_dir()
            {
                // A folder created or moved in: its files may predate any watch on it.
                if path.parent().is_some_and(|p| self.flat_watched.contains(p)) && scan::needs_own_watch(&self.roots, path) {
                    if let Some(w) = self.watcher.as_mut() {
                        if let Err(e) = w.watch(path, RecursiveMode::Recursive) {
                            self.warn(format!("{}: cannot watch: {e}", path.display()));
                        }
                    }
                }
                for key in scan::walk(&self.roots, path) {
                    self.changed(&key, now);
                }
            } else if !path.exists() {
                // A folder deleted or moved away: its inputs are gone too.
                let gone: Vec<PathBuf> = self.by_key.keys().filter(|k| k.starts_with(path)).cloned().collect();
                for key in gone {
                    self.changed(&key, now);
                }
            }
        }
    }

    fn changed(&mut self, key: &Path, now: Instant) {
        self.settler.touch(key, now);
        if let Some(&id) = self.by_key.get(key) {
            self.snap(id, |s| s.changed_at = Some(now_unix()));
        }
    }

    /// `key`'s files have been still for the quiet period: read, hash, decide.
    fn settled(&mut self, key: &Path, stamps: Stamps) {
        let startup = self.startup.remove(key);
        let Some(bvh_stamp) = stamps.bvh else {
            // No BVH: a sidecar alone waits for it; a deleted input keeps its outputs.
            if let Some(&id) = self.by_key.get(key) {
                let job = self.jobs.get_mut(&id).expect("job exists");
                if job.present {
                    job.present = false;
                    self.snap(id, |s| s.input_present = false);
                    self.emit(id, EventKind::Removed);
                }
            }
            return;
        };
        let id = self.job_for(key);
        let job = self.jobs.get_mut(&id).expect("job exists");
        if !job.present {
            job.present = true;
            self.snap(id, |s| s.input_present = true);
        }
        let job = self.jobs.get_mut(&id).expect("job exists");
        let forced = job.force.take();
        let reason = forced.unwrap_or(if startup { QueueReason::Startup } else { QueueReason::Changed });
        if !bvh_stamp.regular {
            return self.fail_now(id, JobError::about(key, "not a regular file"));
        }
        let bvh = match std::fs::read(key) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return self.settler.touch(key, Instant::now()),
            Err(e) => return self.fail_now(id, JobError::about(key, format!("cannot read: {e}"))),
        };
        let sidecar_path = sidecar_of(key);
        let sidecar = match stamps.sidecar {
            None => None,
            Some(s) if !s.regular => return self.fail_now(id, JobError::about(&sidecar_path, "not a regular file")),
            Some(_) => match std::fs::read(&sidecar_path) {
                Ok(b) => Some(b),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
                Err(e) => return self.fail_now(id, JobError::about(&sidecar_path, format!("cannot read sidecar: {e}"))),
            },
        };
        let request = &self.jobs[&id].request;
        let hash = content_hash(&bvh, sidecar.as_deref(), &self.fingerprint, request);
        self.offer(id, Content { bvh, sidecar, hash, stamps, reason, force: forced.is_some() });
    }

    /// New content for job `id`: nothing to do, unchanged, queued, or superseding the run in flight.
    fn offer(&mut self, id: JobId, content: Content) {
        let job = self.jobs.get_mut(&id).expect("job exists");
        if !content.force {
            if job.running.as_ref().is_some_and(|r| !r.superseded && r.hash == content.hash) {
                job.pending = None; // the run in flight is of this very content
                return;
            }
            if job.pending.as_ref().is_some_and(|p| p.hash == content.hash) {
                return; // already queued
            }
        }
        match job.running.as_mut() {
            None => {
                if content.force || !self.settle_from_record(id, &content.hash) {
                    let reason = content.reason;
                    self.jobs.get_mut(&id).expect("job exists").pending = Some(content);
                    self.enqueue(id, reason);
                }
            }
            Some(r) => {
                // Queued behind the run, which is told to stop: it returns within a step.
                job.pending = Some(content);
                if !r.superseded {
                    r.superseded = true;
                    r.cancel.store(true, Ordering::Relaxed);
                    let run = r.run;
                    self.snap(id, |s| {
                        s.state = JobState::Superseded;
                        s.progress = None;
                    });
                    self.emit(id, EventKind::Superseded { run });
                }
            }
        }
    }

    /// The output folder already answers for `hash`: done (unchanged) or failed. True if so.
    fn settle_from_record(&mut self, id: JobId, hash: &str) -> bool {
        let job = self.jobs.get_mut(&id).expect("job exists");
        if job.recorded.done_hash() == Some(hash) {
            let stale_error = job.recorded.error.take().is_some();
            let output = job.output.clone();
            if stale_error {
                if let Err(e) = output::remove_if_present(&error_path(&output)) {
                    self.warn(format!("{e:#}"));
                }
            }
            let report = self.jobs[&id].recorded.report.clone();
            self.snap(id, |s| {
                s.state = JobState::Unchanged;
                s.progress = None;
                s.error = None;
                s.content_hash = Some(hash.to_string());
                s.report = report;
            });
            self.emit(id, EventKind::Unchanged { output });
            return true;
        }
        if job.recorded.failed_hash() == Some(hash) {
            let (error, _) = job.recorded.error.clone().expect("failed hash has an error");
            let error_file = error_path(&job.output);
            self.snap(id, |s| {
                s.state = JobState::Failed;
                s.progress = None;
                s.error = Some(error.clone());
                s.content_hash = Some(hash.to_string());
            });
            self.emit(id, EventKind::Failed { error, error_file });
            return true;
        }
        false
    }

    fn enqueue(&mut self, id: JobId, reason: QueueReason) {
        if !self.queue.contains(&id) {
            self.queue.push_back(id);
        }
        self.snap(id, |s| {
            s.state = JobState::Queued;
            s.progress = None;
            s.queued_at = Some(now_unix());
        });
        self.emit(id, EventKind::Queued { reason });
    }

    /// Hands queued jobs to idle workers.
    fn dispatch(&mut self) {
        while !self.idle_workers.is_empty() {
            let Some(id) = self.queue.pop_front() else {
                break;
            };
            let job = self.jobs.get_mut(&id).expect("job exists");
            if job.running.is_some() {
                continue; // requeued when its run returns
            }
            let Some(content) = job.pending.take() else {
                continue;
            };
            // A superseded run may have written the output this content asks for.
            if !content.force && self.settle_from_record(id, &content.hash) {
                continue;
            }
            let job = self.jobs.get_mut(&id).expect("job exists");
            job.runs += 1;
            let run = job.runs;
            let cancel = Arc::new(AtomicBool::new(false));
            job.running =
                Some(Running { run, hash: content.hash.clone(), stamps: content.stamps, cancel: cancel.clone(), superseded: false });
            let task = Task {
                job: id,
                run,
                input: job.key.clone(),
                output: job.output.clone(),
                bvh: content.bvh,
                sidecar: content.sidecar,
                hash: content.hash.clone(),
                request: job.request.clone(),
                cancel,
            };
            let worker = self.idle_workers.pop().expect("an idle worker");
            if self.workers[worker].send(task).is_err() {
                self.warn(format!("worker {worker} has stopped"));
                self.jobs.get_mut(&id).expect("job exists").running = None;
                continue;
            }
            let hash = content.hash;
            self.snap(id, |s| {
                s.state = JobState::Running;
                s.runs = run;
                s.progress = Some(StepProgress { done: 0, total: 0 });
                s.started_at = Some(now_unix());
                s.finished_at = None;
                s.content_hash = Some(hash);
            });
        }
    }

    fn finished(&mut self, worker: usize, id: JobId, run: u32, outcome: Outcome, duration_s: f64) {
        self.idle_workers.push(worker);
        let job = self.jobs.get_mut(&id).expect("job exists");
        let Some(running) = job.running.take().filter(|r| r.run == run) else {
            return;
        };
        self.snap(id, |s| {
            s.finished_at = Some(now_unix());
            s.duration_s = Some(duration_s);
            s.progress = None;
        });
        match outcome {
            Outcome::Written { report, method } => {
                let job = self.jobs.get_mut(&id).expect("job exists");
                job.recorded.report = Some((*report).clone());
                let output = job.output.clone();
                let stale_error = !running.superseded && job.recorded.error.take().is_some();
                if stale_error {
                    if let Err(e) = output::remove_if_present(&error_path(&output)) {
                        self.warn(format!("{e:#}"));
                    }
                }
                let done = !running.superseded;
                let report_file = crate::detail::report_path(&output);
                let event = EventKind::Done {
                    run,
                    method,
                    duration_s,
                    output,
                    report: report_file,
                    keys: report.keys.iter().map(KeyRetiming::from).collect(),
                    metrics: report.metrics.clone(),
                };
                self.snap(id, |s| {
                    s.report = Some(*report);
                    if done {
                        s.state = JobState::Done;
                        s.error = None;
                        s.method = Some(method);
                    }
                });
                if done {
                    self.emit(id, event);
                }
            }
            Outcome::Failed(e) if !running.superseded => {
                let job = &self.jobs[&id];
                if e.is_input_error() && Stamps::of(&job.key) != running.stamps {
                    // Read mid-save: the newer save reports, not this one.
                    let key = job.key.clone();
                    if !self.settler.is_pending(&key) {
                        self.settler.touch(&key, Instant::now());
                    }
                    self.snap(id, |s| s.state = JobState::Superseded);
                    self.emit(id, EventKind::Superseded { run });
                } else {
                    // Only an input error is tied to the content; anything else is retried.
                    let hash = e.is_input_error().then_some(running.hash);
                    self.record_failure(id, JobError::from_detail(&e), hash);
                }
            }
            Outcome::Cancelled if !running.superseded || self.stopping => {
                self.snap(id, |s| s.state = JobState::Cancelled);
                self.emit(id, EventKind::Cancelled { run: Some(run) });
            }
            Outcome::Failed(_) | Outcome::Cancelled => {}
        }
        let job = self.jobs.get_mut(&id).expect("job exists");
        if let Some(reason) = job.pending.as_ref().map(|p| p.reason) {
            if !self.stopping {
                self.enqueue(id, reason);
            }
        }
    }

    /// The input cannot even be read: fail now (cancelling a run of older content).
    fn fail_now(&mut self, id: JobId, error: JobError) {
        let job = self.jobs.get_mut(&id).expect("job exists");
        job.pending = None;
        self.queue.retain(|q| *q != id);
        if let Some(r) = job.running.as_mut().filter(|r| !r.superseded) {
            r.superseded = true;
            r.cancel.store(true, Ordering::Relaxed);
            let run = r.run;
            self.emit(id, EventKind::Superseded { run });
        }
        self.record_failure(id, error, None);
    }

    /// Writes the error file and publishes the failure. `hash`: the content it is about (a
    /// restart then does not retry it), None to retry it on restart.
    fn record_failure(&mut self, id: JobId, error: JobError, hash: Option<String>) {
        let job = self.jobs.get_mut(&id).expect("job exists");
        let error_file = error_path(&job.output);
        job.recorded.error = Some((error.clone(), hash.clone()));
        if let Err(e) = output::write_error(&error_file, &error, hash.as_deref()) {
            self.warn(format!("{e:#}"));
        }
        self.snap(id, |s| {
            s.state = JobState::Failed;
            s.progress = None;
            s.error = Some(error.clone());
            s.content_hash = hash;
        });
        self.emit(id, EventKind::Failed { error, error_file });
    }

    /// Stops taking work, cancels runs in flight, drops the queue.
    fn stop(&mut self) {
        self.stopping = true;
        for id in std::mem::take(&mut self.queue) {
            let job = self.jobs.get_mut(&id).expect("job exists");
            if job.pending.take().is_some() && job.running.is_none() {
                self.snap(id, |s| s.state = JobState::Cancelled);
                self.emit(id, EventKind::Cancelled { run: None });
            }
        }
        for job in self.jobs.values_mut() {
            job.pending = None;
            if let Some(r) = &mut job.running {
                r.cancel.store(true, Ordering::Relaxed);
            }
        }
    }

    /// The job of `key`, created (with what the output folder says about it) if new.
    fn job_for(&mut self, key: &Path) -> JobId {
        if let Some(&id) = self.by_key.get(key) {
            return id;
        }
        let id = self.next_id;
        self.next_id += 1;
        let rel = self.roots.relative(key).unwrap_or(key).to_path_buf();
        let output = output_for(&self.roots, key).unwrap_or_else(|| self.roots.out.join(&rel));
        let recorded = Recorded::read(&output);
        let report = recorded.report.clone();
        let snapshot = JobSnapshot {
            method: report.as_ref().and_then(|r| r.method.parse().ok()),
            method_label: report.as_ref().map(|r| r.method_label.clone()),
            report,
            error: recorded.error.as_ref().map(|(e, _)| e.clone()),
            ..JobSnapshot::new(id, rel.clone(), key.to_path_buf(), output.clone(), self.request.clone())
        };
        lock(&self.shared.jobs).insert(id, snapshot);
        let job = Job {
            key: key.to_path_buf(),
            rel,
            output,
            request: self.request.clone(),
            recorded,
            running: None,
            pending: None,
            force: None,
            present: true,
            runs: 0,
        };
        self.jobs.insert(id, job);
        self.by_key.insert(key.to_path_buf(), id);
        id
    }

    fn is_current(&self, id: JobId, run: u32) -> bool {
        self.jobs.get(&id).and_then(|j| j.running.as_ref()).is_some_and(|r| r.run == run && !r.superseded)
    }

    fn running_count(&self) -> usize {
        self.jobs.values().filter(|j| j.running.is_some()).count()
    }

    fn is_idle(&self) -> bool {
        self.settler.is_empty() && self.queue.is_empty() && self.running_count() == 0
    }

    fn snap(&self, id: JobId, f: impl FnOnce(&mut JobSnapshot)) {
        if let Some(s) = lock(&self.shared.jobs).get_mut(&id) {
            f(s);
        }
    }

    fn emit(&self, id: JobId, kind: EventKind) {
        let file = self.jobs.get(&id).map(|j| j.rel.clone());
        self.broadcast(Event { kind, job: Some(id), file, t: now_unix() });
    }

    fn warn(&self, message: String) {
        self.broadcast(Event::daemon(EventKind::Warning { message }));
    }

    fn broadcast(&self, event: Event) {
        lock(&self.shared.subscribers).retain(|s| s.send(event.clone()).is_ok());
    }
}
