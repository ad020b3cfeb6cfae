//! Owns: the dashboard's state ([`App`]): the jobs as last pulled from the daemon, newest
//! activity first; the selection (a job, and a key of the open job); the method chosen for a
//! re-run and the unsaved tolerance edits, per job; the log of recent events; the motion of the
//! selected job ([`Clip`]). It changes only through [`App::set_jobs`], [`App::on_event`],
//! [`App::on_action`] and [`App::tick`], and draws nothing (see `draw`).
//!
//! Commands for the daemon come back from [`App::on_action`] as [`Command`]s for the caller to
//! send. A tolerance save writes the sidecar here, and the daemon re-runs the shot because
//! the file changed, exactly as after a save from the DCC.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::PathBuf;
use std::time::Duration;

use crate::detail::sidecar_edit;
use crate::detail::DetailRequest;
use crate::model::method::Method;
use crate::tui::clip::Clip;
use crate::tui::input::Action;
use crate::watch::{Event, EventKind, JobId, JobSnapshot, JobState, QueueReason, StepProgress};

/// Log lines kept.
pub const LOG_LINES: usize = 200;
/// Step of a tolerance edit.
pub const TOLERANCE_STEP: f32 = 0.05;

/// Where the arrow keys go.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Focus {
    /// The job list.
    Jobs,
    /// The keys of the open job.
    Keys,
}

/// How a log line is coloured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info,
    Good,
    Warn,
    Error,
}

/// One line of the log pane.
#[derive(Clone, Debug, PartialEq)]
pub struct LogLine {
    /// Unix seconds.
    pub t: f64,
    pub level: Level,
    pub text: String,
}

/// What the dashboard asks of the daemon.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// Run `input` again with `request`.
    Rerun { input: PathBuf, request: DetailRequest },
    /// Stop the daemon (cancelling a running job) and leave.
    Quit,
}

/// The motion of one job's current output, or why it cannot be shown.
pub(crate) struct LoadedClip {
    /// What the clip was read for: a new output reloads it.
    stamp: ClipStamp,
    pub clip: Result<Clip, String>,
}

#[derive(Clone, Debug, PartialEq)]
struct ClipStamp {
    job: JobId,
    output: PathBuf,
    content_hash: Option<String>,
    finished_at: Option<u64>,
}

/// The dashboard's state.
pub struct App {
    /// The watched folder and the output folder.
    pub(crate) dir: PathBuf,
    pub(crate) out: PathBuf,
    /// Jobs, newest activity first.
    pub(crate) jobs: Vec<JobSnapshot>,
    pub(crate) selected: Option<JobId>,
    /// The selection stays on the newest job until the user moves it.
    pub(crate) follow_newest: bool,
    pub(crate) focus: Focus,
    /// Selected key (index into the open job's report keys).
    pub(crate) key: usize,
    pub(crate) rerun_method: HashMap<JobId, Method>,
    /// Unsaved tolerance edits: job -> key frame -> tolerance.
    pub(crate) edits: HashMap<JobId, BTreeMap<usize, f32>>,
    pub(crate) log: VecDeque<LogLine>,
    pub(crate) help: bool,
    pub(crate) quit: bool,
    pub(crate) clip: Option<LoadedClip>,
    /// Unix seconds, set by [`App::tick`]; ages are drawn against it.
    pub(crate) now: f64,
    pub(crate) started: f64,
}

impl App {
    /// An empty dashboard of the daemon watching `dir` into `out`, at Unix time `now`.
    pub fn new(dir: impl Into<PathBuf>, out: impl Into<PathBuf>, now: f64) -> App {
        App {
            dir: dir.into(),
            out: out.into(),
            jobs: Vec::new(),
            selected: None,
            follow_newest: true,
            focus: Focus::Jobs,
            key: 0,
            rerun_method: HashMap::new(),
            edits: HashMap::new(),
            log: VecDeque::new(),
            help: false,
            quit: false,
            clip: None,
            now,
            started: now,
        }
    }

    /// Sets the clock (Unix seconds).
    pub fn tick(&mut self, now: f64) {
        self.now = now;
    }

    /// The daemon's jobs as just pulled: sorted newest activity first, the selection kept on its
    /// job (on the newest one until the user moves it), and the selected job's motion read
    /// again if its output changed.
    pub fn set_jobs(&mut self, mut jobs: Vec<JobSnapshot>) {
        jobs.sort_by(|a, b| activity(b).total_cmp(&activity(a)).then(a.id.cmp(&b.id)));
        self.jobs = jobs;
        if self.follow_newest && self.focus == Focus::Jobs && self.jobs.first().map(|j| j.id) != self.selected {
            self.selected = self.jobs.first().map(|j| j.id);
            self.key = 0;
        }
        if self.selected_job().is_none() {
            self.selected = self.jobs.first().map(|j| j.id);
            self.focus = Focus::Jobs;
        }
        self.clamp_key();
        self.load_clip();
    }

    /// A daemon event: logged; a progress event also moves its job's gauge (other events are
    /// followed by a [`App::set_jobs`] from the caller).
    pub fn on_event(&mut self, event: &Event) {
        if let (EventKind::Progress { done, total }, Some(id)) = (&event.kind, event.job) {
            if let Some(j) = self.jobs.iter_mut().find(|j| j.id == id) {
                j.progress = Some(StepProgress { done: *done, total: *total });
            }
            return;
        }
        let file = event.file.as_ref().map_or(String::new(), |f| f.display().to_string());
        let (level, text) = match &event.kind {
            EventKind::Ready { inputs, out, .. } => {
                (Level::Info, format!("watching {inputs} blocking file{} -> {}", plural(*inputs), out.display()))
            }
            EventKind::Queued { reason } => {
                let why = match reason {
                    QueueReason::Startup => "output missing or stale",
                    QueueReason::Changed => "saved",
                    QueueReason::Rerun => "re-run",
                };
                (Level::Info, format!("{file} queued ({why})"))
            }
            EventKind::Started { label, .. } => (Level::Info, format!("{file} started ({label})")),
            EventKind::Progress { .. } => return,
            EventKind::Done { method, duration_s, keys, .. } => {
                let shifted = keys.iter().filter(|k| k.shift_frames != 0).count();
                (Level::Good, format!("{file} done in {duration_s:.2} s ({method}): {} keys, {shifted} retimed", keys.len()))
            }
            EventKind::Failed { error, .. } => (Level::Error, format!("{file} failed: {error}")),
            EventKind::Superseded { .. } => (Level::Warn, format!("{file} superseded by a newer save")),
            EventKind::Unchanged { .. } => (Level::Info, format!("{file} unchanged")),
            EventKind::Cancelled { .. } => (Level::Warn, format!("{file} cancelled")),
            EventKind::Removed => (Level::Warn, format!("{file} removed (its outputs are kept)")),
            EventKind::Warning { message } => (Level::Warn, format!("warning: {message}")),
            EventKind::Idle => (Level::Info, "idle: every output is up to date".to_string()),
            EventKind::Stopped => (Level::Info, "the daemon stopped".to_string()),
        };
        self.push_log(event.t, level, text);
    }

    /// A key's action; returns what the daemon must be told, if anything.
    pub fn on_action(&mut self, action: Action) -> Option<Command> {
        if self.help && action != Action::Quit {
            self.help = false; // any key closes the help page
            return None;
        }
        match action {
            Action::Up => self.step(-1),
            Action::Down => self.step(1),
            Action::Open => {
                let keys = self.selected_job().and_then(|j| j.report.as_ref()).map_or(0, |r| r.keys.len());
                if keys > 0 {
                    self.follow_newest = false;
                    self.focus = Focus::Keys;
                    self.clamp_key();
                } else if let Some(j) = self.selected_job() {
                    let text = format!("{} has no output to open yet", j.file.display());
                    self.note(Level::Info, text);
                }
            }
            Action::Back => self.focus = Focus::Jobs,
            Action::Rerun => return self.rerun(),
            Action::CycleMethod => self.cycle_method(),
            Action::ToleranceUp => self.edit_tolerance(TOLERANCE_STEP),
            Action::ToleranceDown => self.edit_tolerance(-TOLERANCE_STEP),
            Action::Save => self.save(),
            Action::ShowOutput => {
                if let Some(j) = self.selected_job() {
                    let text = if j.output.is_file() {
                        format!("output: {} (report {})", j.output.display(), j.report_path.display())
                    } else {
                        format!("output (not written yet): {}", j.output.display())
                    };
                    self.note(Level::Info, text);
                }
            }
            Action::Help => self.help = true,
            Action::Quit => {
                self.quit = true;
                return Some(Command::Quit);
            }
        }
        None
    }

    /// The user asked to leave.
    pub fn should_quit(&self) -> bool {
        self.quit
    }

    /// Something is queued or running: the dashboard ticks to keep the gauge and clock moving.
    pub fn busy(&self) -> bool {
        self.jobs.iter().any(|j| matches!(j.state, JobState::Running | JobState::Queued | JobState::Superseded))
    }

    /// The selected job.
    pub fn selected_job(&self) -> Option<&JobSnapshot> {
        self.selected.and_then(|id| self.jobs.iter().find(|j| j.id == id))
    }

    /// Where the arrow keys go.
    pub fn focus(&self) -> Focus {
        self.focus
    }

    /// Index of the selected key of the selected job's report.
    pub fn selected_key(&self) -> usize {
        self.key
    }

    /// The recent log, oldest first.
    pub fn log(&self) -> impl Iterator<Item = &LogLine> {
        self.log.iter()
    }

    /// Unsaved tolerance edits of job `id`: key frame -> tolerance.
    pub fn edits(&self, id: JobId) -> Option<&BTreeMap<usize, f32>> {
        self.edits.get(&id).filter(|e| !e.is_empty())
    }

    /// The method the next re-run of job `id` uses, when one was chosen with `m`.
    pub fn rerun_method(&self, id: JobId) -> Option<Method> {
        self.rerun_method.get(&id).copied()
    }

    /// The selected job's motion, when its output could be read.
    pub fn clip(&self) -> Option<&Clip> {
        self.clip.as_ref().and_then(|c| c.clip.as_ref().ok())
    }

    /// Why the selected job's motion cannot be shown.
    pub(crate) fn clip_error(&self) -> Option<&str> {
        self.clip.as_ref().and_then(|c| c.clip.as_ref().err()).map(String::as_str)
    }

    fn step(&mut self, by: i64) {
        self.follow_newest = false;
        match self.focus {
            Focus::Jobs => {
                let Some(i) = self.jobs.iter().position(|j| Some(j.id) == self.selected) else {
                    return;
                };
                let n = (i as i64 + by).clamp(0, self.jobs.len() as i64 - 1) as usize;
                if n != i {
                    self.selected = Some(self.jobs[n].id);
                    self.key = 0;
                    self.load_clip();
                }
            }
            Focus::Keys => {
                self.key = (self.key as i64 + by).max(0) as usize;
                self.clamp_key();
            }
        }
    }

    fn clamp_key(&mut self) {
        let n = self.selected_job().and_then(|j| j.report.as_ref()).map_or(0, |r| r.keys.len());
        self.key = self.key.min(n.saturating_sub(1));
        if n == 0 {
            self.focus = Focus::Jobs;
        }
    }

    fn rerun(&mut self) -> Option<Command> {
        // The chosen method goes into the job's request, which the daemon keeps for later saves.
        let chosen = self.rerun_method.remove(&self.selected?);
        let j = self.selected_job()?;
        let mut request = j.request.clone();
        if let Some(m) = chosen {
            request.method = Some(m);
        }
        let method = request.method.or(j.method).unwrap_or_default();
        let (input, text) = (j.input.clone(), format!("re-run of {} asked ({method})", j.file.display()));
        self.note(Level::Info, text);
        Some(Command::Rerun { input, request })
    }

    fn cycle_method(&mut self) {
        let Some(j) = self.selected_job() else { return };
        let current = self.rerun_method.get(&j.id).copied().or(j.request.method).or(j.method).unwrap_or_default();
        let i = Method::ALL.iter().position(|m| *m == current).unwrap_or(0);
        let next = Method::ALL[(i + 1) % Method::ALL.len()];
        let (id, text) = (j.id, format!("next re-run of {}: {next} (r runs it)", j.file.display()));
        self.rerun_method.insert(id, next);
        self.note(Level::Info, text);
    }

    fn edit_tolerance(&mut self, by: f32) {
        if self.focus != Focus::Keys {
            self.note(Level::Info, "open the job (Enter) to edit a key's tolerance".to_string());
            return;
        }
        let Some(j) = self.selected_job() else { return };
        let Some(key) = j.report.as_ref().and_then(|r| r.keys.get(self.key)) else {
            return;
        };
        let (id, frame) = (j.id, key.authored_frame);
        let start = match self.clip() {
            Some(c) => c.key_tolerance(frame),
            None => key.tolerance,
        };
        let old = self.edits.get(&id).and_then(|e| e.get(&frame)).copied().unwrap_or(start);
        let new = ((old + by).clamp(0.0, 1.0) * 100.0).round() / 100.0;
        let sidecar = crate::detail::sidecar::Sidecar::path_for(&j.file);
        let text = format!("key f{frame}: tolerance {old:.2} -> {new:.2} for its posed joints (s saves {})", sidecar.display());
        self.edits.entry(id).or_default().insert(frame, new);
        self.note(Level::Info, text);
    }

    fn save(&mut self) {
        let Some(j) = self.selected_job() else { return };
        let Some(edits) = self.edits.get(&j.id).filter(|e| !e.is_empty()) else {
            self.note(Level::Info, "no tolerance edits to save (+/- on a key of the open job)".to_string());
            return;
        };
        let list: Vec<(usize, f32)> = edits.iter().map(|(f, c)| (*f, *c)).collect();
        let (id, input) = (j.id, j.input.clone());
        match sidecar_edit::save_key_tolerances(&input, &list) {
            Ok(path) => {
                let what: Vec<String> = list.iter().map(|(f, c)| format!("f{f} {c:.2}")).collect();
                let name = path.file_name().map_or(path.clone(), PathBuf::from);
                self.edits.remove(&id);
                self.note(Level::Good, format!("saved {} (key tolerance {}): the daemon re-runs it", name.display(), what.join(", ")));
            }
            Err(e) => self.note(Level::Error, format!("not saved: {e}")),
        }
    }

    /// Reads the selected job's motion again when its output changed since the last read.
    fn load_clip(&mut self) {
        let Some(j) = self.selected_job() else {
            self.clip = None;
            return;
        };
        if j.report.is_none() {
            self.clip = None;
            return;
        }
        let stamp = ClipStamp {
            job: j.id,
            output: j.output.clone(),
            content_hash: j.content_hash.clone().or_else(|| j.report.as_ref().and_then(|r| r.content_hash.clone())),
            finished_at: j.finished_at.map(f64::to_bits),
        };
        if self.clip.as_ref().is_some_and(|c| c.stamp == stamp) {
            return;
        }
        let clip = Clip::load(&j.input, &j.output);
        self.clip = Some(LoadedClip { stamp, clip });
    }

    /// How long the event loop may sleep before the next draw (see `tui`).
    pub fn next_tick(&self) -> Duration {
        let youngest = self.jobs.iter().map(|j| self.now - activity(j)).fold(f64::INFINITY, f64::min);
        crate::tui::tick_for(self.busy(), youngest)
    }

    /// A line in the log, at the current time (a command's result, a hint).
    pub fn note(&mut self, level: Level, text: String) {
        let t = self.now;
        self.push_log(t, level, text);
    }

    fn push_log(&mut self, t: f64, level: Level, text: String) {
        self.log.push_back(LogLine { t, level, text });
        while self.log.len() > LOG_LINES {
            self.log.pop_front();
        }
    }
}

/// The latest time something happened to a job (Unix seconds; -inf if nothing did yet).
pub fn activity(j: &JobSnapshot) -> f64 {
    [j.changed_at, j.queued_at, j.started_at, j.finished_at].into_iter().flatten().fold(f64::NEG_INFINITY, f64::max)
}

fn plural(n: usize) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}
