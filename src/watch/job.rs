//! Owns: a job as the daemon's clients see it: its [`JobState`], the [`JobSnapshot`] a dashboard
//! lists, the [`JobError`] of a bad input, and the [`Event`]s sent when a job (or the daemon)
//! moves. Everything here is serde data; the daemon's private bookkeeping lives in `daemon`.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::detail::{ClipMetrics, DetailError, DetailRequest, KeyReport, Report};
use crate::model::method::Method;

/// A job's number, stable for one input file over the daemon's life (1, 2, ... in discovery order).
pub type JobId = u64;

/// Where a job stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    /// Waiting for a worker.
    Queued,
    /// Being detailed ([`JobSnapshot::progress`] says how far).
    Running,
    /// The output on disk is of the current input.
    Done,
    /// The current input cannot be detailed ([`JobSnapshot::error`] says why; `NAME.error.txt`).
    Failed,
    /// A newer save arrived while running; the run is being cancelled and the newer one queued.
    Superseded,
    /// The input was saved but its content (and sidecar, model, options) did not change.
    Unchanged,
    /// Stopped by the daemon shutting down; a restart runs it again.
    Cancelled,
}

impl JobState {
    /// The output folder holds this input's output: done or unchanged.
    pub fn succeeded(self) -> bool {
        matches!(self, JobState::Done | JobState::Unchanged)
    }

    /// Finished one way or another (nothing queued or running for it).
    pub fn is_final(self) -> bool {
        matches!(self, JobState::Done | JobState::Unchanged | JobState::Failed | JobState::Cancelled)
    }
}

/// Denoising steps done of the steps of the whole shot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepProgress {
    pub done: usize,
    pub total: usize,
}

/// Why an input cannot be detailed: the file and line to fix.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobError {
    /// The file at fault (the BVH or its sidecar), when the error is about one.
    pub file: Option<PathBuf>,
    /// 1-based line in `file`, where known.
    pub line: Option<usize>,
    /// What is wrong, without the file and line.
    pub message: String,
}

impl JobError {
    /// From a detail error, splitting its "file:line: message" text.
    pub fn from_detail(e: &DetailError) -> JobError {
        let file = e.file().map(Path::to_path_buf);
        let text = e.to_string();
        let message = match &file {
            Some(f) => strip_location(&text, f),
            None => text,
        };
        JobError { file, line: e.line(), message }
    }

    /// An error about `file` with no line (unreadable, not a regular file).
    pub fn about(file: &Path, message: impl Into<String>) -> JobError {
        JobError { file: Some(file.to_path_buf()), line: None, message: message.into() }
    }
}

impl std::fmt::Display for JobError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (&self.file, self.line) {
            (Some(file), Some(line)) => write!(f, "{}:{line}: {}", file.display(), self.message),
            (Some(file), None) => write!(f, "{}: {}", file.display(), self.message),
            _ => f.write_str(&self.message),
        }
    }
}

/// "f:12:3: msg" -> "msg" (also "f:12: msg" and "f: msg").
fn strip_location(text: &str, file: &Path) -> String {
    let Some(mut rest) = text.strip_prefix(&*file.display().to_string()) else {
        return text.to_string();
    };
    for _ in 0..2 {
        let Some(after) = rest.strip_prefix(':') else {
            break;
        };
        let digits = after.len() - after.trim_start_matches(|c: char| c.is_ascii_digit()).len();
        if digits == 0 {
            break;
        }
        rest = &after[digits..];
    }
    rest.strip_prefix(':').unwrap_or(rest).trim().to_string()
}

/// How one key was retimed (from the report), for a dashboard's per-key column.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyRetiming {
    /// 0-based frame of the input where the key was authored.
    pub authored_frame: usize,
    /// Frame of the output that best matches the key.
    pub detailed_frame: usize,
    /// `detailed_frame - authored_frame`.
    pub shift_frames: i64,
    /// Mean tolerance over the key's posed joints.
    pub tolerance: f32,
    /// Key error (metres) over the key's posed joints at the authored frame.
    pub key_error_m: f64,
}

impl From<&KeyReport> for KeyRetiming {
    fn from(k: &KeyReport) -> KeyRetiming {
        KeyRetiming {
            authored_frame: k.authored_frame,
            detailed_frame: k.detailed_frame,
            shift_frames: k.shift_frames,
            tolerance: k.tolerance,
            key_error_m: k.key_error_m,
        }
    }
}

/// One input file's job as a dashboard lists it (pull with `Daemon::jobs`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobSnapshot {
    pub id: JobId,
    /// The input BVH, relative to the watched folder.
    pub file: PathBuf,
    /// The input BVH, absolute.
    pub input: PathBuf,
    /// The detailed BVH in the output folder (its report beside it as `NAME.report.json`).
    pub output: PathBuf,
    pub report_path: PathBuf,
    /// `NAME.error.txt` in the output folder, present while the input fails.
    pub error_path: PathBuf,
    pub state: JobState,
    /// Steps of the current run, while running.
    pub progress: Option<StepProgress>,
    /// Method of the current or last run (or of the report found at start-up).
    pub method: Option<Method>,
    /// Method with its parameters, e.g. `refine c=0.5`.
    pub method_label: Option<String>,
    /// Overrides this job runs with (the daemon's, or the last re-run command's).
    pub request: DetailRequest,
    /// Detail runs this daemon started for the job (cancelled ones included).
    pub runs: u32,
    /// Last change of the input or its sidecar seen (Unix seconds).
    pub changed_at: Option<f64>,
    /// When the current or last run was queued, started and finished (Unix seconds).
    pub queued_at: Option<f64>,
    pub started_at: Option<f64>,
    pub finished_at: Option<f64>,
    /// Wall time of the last finished run (seconds).
    pub duration_s: Option<f64>,
    /// Hash of the content the state is about (BVH + sidecar + model + options).
    pub content_hash: Option<String>,
    /// The report of the output on disk, if any.
    pub report: Option<Report>,
    /// Why the input fails, while it does.
    pub error: Option<JobError>,
    /// The input file exists (a deleted input keeps its job and its outputs).
    pub input_present: bool,
}

impl JobSnapshot {
    /// A queued job that has not run: `file` relative to the watched folder, `input` and `output`
    /// its paths (the report and error file sit beside the output).
    pub fn new(id: JobId, file: PathBuf, input: PathBuf, output: PathBuf, request: DetailRequest) -> JobSnapshot {
        JobSnapshot {
            id,
            file,
            input,
            report_path: crate::detail::report_path(&output),
            error_path: crate::watch::error_path(&output),
            output,
            state: JobState::Queued,
            progress: None,
            method: None,
            method_label: None,
            request,
            runs: 0,
            changed_at: None,
            queued_at: None,
            started_at: None,
            finished_at: None,
            duration_s: None,
            content_hash: None,
            report: None,
            error: None,
            input_present: true,
        }
    }
}

/// Why a job was queued.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QueueReason {
    /// Found at start-up with its output missing or stale.
    Startup,
    /// The input or its sidecar was saved.
    Changed,
    /// A re-run command.
    Rerun,
}

/// Something that happened to a job or to the daemon. In headless mode each is one JSON line on
/// stdout, its fields flattened, `event` naming the kind:
///
/// ```text
/// {"event":"ready","inputs":3,"out":"/shots/detailed","pid":4242,"t":1734537600.01}
/// {"event":"queued","reason":"startup"|"changed"|"rerun","job":1,"file":"a/kick.bvh","t":...}
/// {"event":"started","run":1,"method":"refine","label":"refine","job":1,"file":"a/kick.bvh","t":...}
/// {"event":"progress","done":25,"total":50,"job":1,"file":"a/kick.bvh","t":...}
/// {"event":"done","run":1,"method":"refine","duration_s":0.21,"output":"/shots/detailed/a/kick.bvh",
///  "report":"/shots/detailed/a/kick.report.json",
///  "keys":[{"authored_frame":20,"detailed_frame":23,"shift_frames":3,"tolerance":0.85,"key_error_m":0.06}],
///  "metrics":{"foot_skate":0.02,"jitter":35.1,"seam_jitter_ratio":null},"job":1,"file":"a/kick.bvh","t":...}
/// {"event":"failed","error":{"file":"/shots/bad.bvh","line":3,"message":"..."},"error_file":"/shots/detailed/bad.error.txt",...}
/// {"event":"superseded","run":1,...}      a newer save cancels run 1; the newer content is queued next
/// {"event":"unchanged","output":"...",...} saved without a change, or already done at start-up
/// {"event":"cancelled","run":2,...}       stopped by shutdown ("run":null: it was only queued)
/// {"event":"removed",...}                 the input was deleted (its outputs are kept)
/// {"event":"warning","message":"...","t":...}
/// {"event":"idle","t":...}                nothing settling, queued or running
/// {"event":"stopped","t":...}             the last event
/// ```
///
/// `t` is Unix time in seconds; `job` and `file` (relative to the watched folder) are on every
/// job event and absent on daemon events (ready, warning, idle, stopped). Progress events come at
/// most every 100 ms per run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    #[serde(flatten)]
    pub kind: EventKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub job: Option<JobId>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Unix time (seconds).
    pub t: f64,
}

/// What happened (see [`Event`] for the JSON form).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EventKind {
    /// The start-up scan found `inputs` blocking files; the daemon now watches (or, with `once`,
    /// works through them).
    Ready {
        inputs: usize,
        out: PathBuf,
        pid: u32,
    },
    Queued {
        reason: QueueReason,
    },
    Started {
        run: u32,
        method: Method,
        label: String,
    },
    Progress {
        done: usize,
        total: usize,
    },
    Done {
        run: u32,
        method: Method,
        duration_s: f64,
        output: PathBuf,
        report: PathBuf,
        keys: Vec<KeyRetiming>,
        metrics: ClipMetrics,
    },
    Failed {
        error: JobError,
        error_file: PathBuf,
    },
    Superseded {
        run: u32,
    },
    Unchanged {
        output: PathBuf,
    },
    /// `run`: the run stopped, or none if the job was only queued.
    Cancelled {
        run: Option<u32>,
    },
    Removed,
    Warning {
        message: String,
    },
    Idle,
    Stopped,
}

impl Event {
    /// A daemon event (no job), now.
    pub(crate) fn daemon(kind: EventKind) -> Event {
        Event { kind, job: None, file: None, t: now_unix() }
    }

    /// One JSON object on one line.
    pub fn to_json_line(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|e| format!("{{\"event\":\"warning\",\"message\":\"unserialisable event: {e}\"}}"))
    }
}

/// Seconds since the Unix epoch.
pub(crate) fn now_unix() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn location_is_split_off_the_message() {
        let f = Path::new("/a/b.bvh");
        assert_eq!(strip_location("/a/b.bvh:12:3: bad value", f), "bad value");
        assert_eq!(strip_location("/a/b.bvh:12: bad", f), "bad");
        assert_eq!(strip_location("/a/b.bvh: cannot read: denied", f), "cannot read: denied");
        assert_eq!(strip_location("other: x", f), "other: x");
    }

    #[test]
    fn events_are_flat_json_lines_and_read_back() {
        let e = Event { kind: EventKind::Progress { done: 3, total: 50 }, job: Some(2), file: Some("k.bvh".into()), t: 1.5 };
        let line = e.to_json_line();
        assert_eq!(line, r#"{"event":"progress","done":3,"total":50,"job":2,"file":"k.bvh","t":1.5}"#);
        assert_eq!(serde_json::from_str::<Event>(&line).unwrap(), e);
        let idle = Event { kind: EventKind::Idle, job: None, file: None, t: 2.0 };
        assert_eq!(idle.to_json_line(), r#"{"event":"idle","t":2.0}"#);
        assert_eq!(serde_json::from_str::<Event>(&idle.to_json_line()).unwrap(), idle);
    }
}
