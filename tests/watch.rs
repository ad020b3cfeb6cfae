//! The watch-folder daemon on real files and the real watcher: through the library (most tests)
//! and the binary (`--once` exit codes, headless JSON lines, kill -9, the lock, signals).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use unblock::detail::{DetailRequest, Report};
use unblock::model::method::Method;
use unblock::watch::{content_hash, Daemon, Event, EventKind, JobSnapshot, JobState, WatchConfig, WatchError};

/// Quiet period of the library tests (the CLI default is 300 ms).
const QUIET_MS: u64 = 100;
/// Longest wait for any one thing (a busy two-core machine).
const PATIENCE: Duration = Duration::from_secs(60);
/// A sidecar making kick.bvh slow to detail (~1 s), so a test can act mid-run.
const SLOW: &str = "\n[sampler]\nkind = \"ddim\"\nsteps = 400\nrefine_every = 40\n";

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples").join(name)
}

fn read(p: impl AsRef<Path>) -> Vec<u8> {
    std::fs::read(p.as_ref()).unwrap_or_else(|e| panic!("{}: {e}", p.as_ref().display()))
}

/// A watched folder in a temporary directory.
struct Shots {
    _tmp: tempfile::TempDir,
    dir: PathBuf,
}

impl Shots {
    fn new() -> Shots {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().canonicalize().unwrap().join("shots");
        std::fs::create_dir(&dir).unwrap();
        Shots { _tmp: tmp, dir }
    }

    fn path(&self, rel: &str) -> PathBuf {
        self.dir.join(rel)
    }

    fn out(&self, rel: &str) -> PathBuf {
        self.dir.join("detailed").join(rel)
    }

    /// Copies samples/NAME.bvh (and NAME.toml, plus `extra_toml`) to `rel` (a .bvh path).
    fn add(&self, name: &str, rel: &str, extra_toml: &str) -> PathBuf {
        let dst = self.path(rel);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        let mut toml = String::from_utf8(std::fs::read(sample(&format!("{name}.toml"))).unwrap_or_default()).unwrap();
        toml.push_str(extra_toml);
        std::fs::write(dst.with_extension("toml"), toml).unwrap();
        std::fs::write(&dst, read(sample(&format!("{name}.bvh")))).unwrap();
        dst
    }

    fn config(&self) -> WatchConfig {
        WatchConfig { quiet_ms: QUIET_MS, ..WatchConfig::new(&self.dir) }
    }

    fn start(&self) -> (Daemon, Events) {
        start(self.config())
    }
}

fn start(config: WatchConfig) -> (Daemon, Events) {
    let d = Daemon::start(config).expect("daemon starts");
    let rx = d.events();
    (d, Events { rx, seen: Vec::new() })
}

/// A daemon's events, with what was seen so far for failure messages.
struct Events {
    rx: Receiver<Event>,
    seen: Vec<Event>,
}

impl Events {
    /// The next event matching `want` (panics with the log after [`PATIENCE`]).
    fn until(&mut self, what: &str, want: impl Fn(&Event) -> bool) -> Event {
        let deadline = Instant::now() + PATIENCE;
        loop {
            match self.rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
                Ok(e) => {
                    self.seen.push(e.clone());
                    if want(&e) {
                        return e;
                    }
                }
                Err(_) => panic!("no {what}; events:\n{}", self.log()),
            }
        }
    }

    fn done(&mut self, file: &str) -> Event {
        self.until(&format!("done of {file}"), |e| is(e, "done", file))
    }

    /// As [`Events::until`], unless a matching event was seen already.
    fn seen_or_until(&mut self, what: &str, want: impl Fn(&Event) -> bool) {
        if !self.seen.iter().any(&want) {
            self.until(what, want);
        }
    }

    fn idle(&mut self) {
        self.until("idle", |e| matches!(e.kind, EventKind::Idle));
    }

    /// Everything that arrives within `d`.
    fn drain_for(&mut self, d: Duration) -> Vec<Event> {
        let deadline = Instant::now() + d;
        let mut got = Vec::new();
        while let Ok(e) = self.rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            self.seen.push(e.clone());
            got.push(e);
        }
        got
    }

    fn log(&self) -> String {
        self.seen.iter().map(|e| e.to_json_line().chars().take(220).collect::<String>() + "\n").collect()
    }
}

/// `e` is a `kind` event ("done", "failed", ...) of job `file` (relative path).
fn is(e: &Event, kind: &str, file: &str) -> bool {
    e.file.as_deref() == Some(Path::new(file)) && e.to_json_line().starts_with(&format!("{{\"event\":\"{kind}\""))
}

fn job(d: &Daemon, file: &str) -> JobSnapshot {
    d.job(Path::new(file)).unwrap_or_else(|| panic!("no job for {file}: {:?}", d.jobs().iter().map(|j| &j.file).collect::<Vec<_>>()))
}

fn report(path: &Path) -> Report {
    serde_json::from_slice(&read(path)).unwrap()
}

/// The hash the daemon records for `bvh` with its sidecar under the default request.
fn expected_hash(d: &Daemon, bvh: &Path) -> String {
    let side = std::fs::read(bvh.with_extension("toml")).ok();
    content_hash(&read(bvh), side.as_deref(), d.model_fingerprint(), &DetailRequest::default())
}

#[test]
fn create_then_sidecar_edit_reruns_with_the_new_tolerances() {
    let s = Shots::new();
    let (d, mut ev) = s.start();
    ev.idle();
    let input = s.add("kick", "a/kick.bvh", "");
    let done = ev.done("a/kick.bvh");
    let out = s.out("a/kick.bvh");
    assert!(matches!(&done.kind, EventKind::Done { output, keys, .. } if *output == out && !keys.is_empty()));
    let r = report(&s.out("a/kick.report.json"));
    assert_eq!(r.content_hash.as_deref(), Some(expected_hash(&d, &input).as_str()));
    assert!(!r.keys[0].tolerance_by_joint.values().any(|&c| (c - 0.3).abs() < 1e-6));
    let first_bvh = read(&out);

    // The sidecar saved with new tolerances: the job runs again and the report shows them.
    let toml = String::from_utf8(read(input.with_extension("toml"))).unwrap().replace("unposed = 0.5", "unposed = 0.3");
    std::fs::write(input.with_extension("toml"), toml).unwrap();
    ev.done("a/kick.bvh");
    let r = report(&s.out("a/kick.report.json"));
    assert!(r.keys[0].tolerance_by_joint.values().any(|&c| (c - 0.3).abs() < 1e-6), "{:?}", r.keys[0].tolerance_by_joint);
    assert_eq!(r.content_hash.as_deref(), Some(expected_hash(&d, &input).as_str()));
    assert_ne!(read(&out), first_bvh);
    let j = job(&d, "a/kick.bvh");
    assert_eq!((j.state, j.runs, j.method), (JobState::Done, 2, Some(Method::Refine)));
    // (Compared by hash: floats read back from JSON may differ in the last digit.)
    assert_eq!(j.report.and_then(|r| r.content_hash), r.content_hash);
    assert_eq!(j.content_hash, r.content_hash);
    assert!(j.started_at.is_some() && j.finished_at >= j.started_at && j.duration_s.unwrap() > 0.0);
    // Inputs are never written.
    assert_eq!(read(&input), read(sample("kick.bvh")));
}

#[test]
fn rapid_partial_writes_end_in_the_final_content_after_few_runs() {
    let s = Shots::new();
    let (d, mut ev) = s.start();
    ev.idle();
    let input = s.path("kick.bvh");
    let bytes = read(sample("kick.bvh"));
    // 100 writes, each a longer prefix (a DCC exporter writing in steps), then the whole file.
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&input).unwrap();
        let step = bytes.len().div_ceil(100);
        for chunk in bytes.chunks(step) {
            f.write_all(chunk).unwrap();
            f.flush().unwrap();
            std::thread::sleep(Duration::from_millis(3));
        }
    }
    ev.done("kick.bvh");
    ev.idle();
    let j = job(&d, "kick.bvh");
    assert_eq!(j.state, JobState::Done);
    assert!(j.runs <= 3, "{} runs for one save", j.runs);
    let r = report(&s.out("kick.report.json"));
    assert_eq!(r.content_hash.as_deref(), Some(expected_hash(&d, &input).as_str()));
    assert_eq!(r.frames, 60);
    assert!(!s.out("kick.error.txt").exists());
}

#[test]
fn garbage_gets_an_error_file_the_next_file_is_served_and_a_fix_removes_it() {
    let s = Shots::new();
    let (d, mut ev) = s.start();
    ev.idle();
    std::fs::write(s.path("bad.bvh"), "HIERARCHY\nROOT hip\n{\n  OFFSET 0 0 zero\n").unwrap();
    let failed = ev.until("failed", |e| is(e, "failed", "bad.bvh"));
    let EventKind::Failed { error, error_file } = &failed.kind else { unreachable!() };
    assert_eq!(error.file.as_deref(), Some(s.path("bad.bvh").as_path()));
    assert!(error.line.is_some() && !error.message.is_empty(), "{error:?}");
    let text = String::from_utf8(read(error_file)).unwrap();
    assert!(text.starts_with(&format!("{}:", s.path("bad.bvh").display())), "{text}");
    assert!(text.contains(&error.message));
    assert_eq!(job(&d, "bad.bvh").error.as_ref(), Some(error));

    // The daemon goes on: the next good file is served.
    s.add("jump", "jump.bvh", "");
    ev.done("jump.bvh");

    // Fixing the file removes its error file.
    std::fs::write(s.path("bad.bvh"), read(sample("kick.bvh"))).unwrap();
    ev.done("bad.bvh");
    assert!(!error_file.exists());
    assert!(s.out("bad.bvh").is_file());
    assert_eq!(job(&d, "bad.bvh").error, None);
}

#[test]
fn a_save_during_a_run_supersedes_it_and_the_stale_result_is_never_published() {
    let s = Shots::new();
    let (d, mut ev) = s.start();
    ev.idle();
    let input = s.add("kick", "kick.bvh", SLOW);
    ev.until("progress", |e| is(e, "progress", "kick.bvh"));
    // Saved again (back to the 50-step sidecar) while the 400-step run is going.
    std::fs::copy(sample("kick.toml"), input.with_extension("toml")).unwrap();
    let sup = ev.until("superseded", |e| is(e, "superseded", "kick.bvh"));
    assert!(matches!(sup.kind, EventKind::Superseded { run: 1 }));
    let done = ev.done("kick.bvh");
    assert!(matches!(done.kind, EventKind::Done { run: 2, .. }), "{}", ev.log());
    ev.idle();
    let r = report(&s.out("kick.report.json"));
    assert_eq!(r.sampler.steps, 50);
    assert_eq!(r.content_hash.as_deref(), Some(expected_hash(&d, &input).as_str()));
    assert_eq!(ev.seen.iter().filter(|e| is(e, "done", "kick.bvh")).count(), 1, "the cancelled run published:\n{}", ev.log());
    assert_eq!(job(&d, "kick.bvh").runs, 2);
}

#[test]
fn delete_or_rename_mid_job_does_not_crash_and_removes_nothing() {
    let s = Shots::new();
    let (d, mut ev) = s.start();
    ev.idle();
    let a = s.add("kick", "a.bvh", SLOW);
    ev.until("progress", |e| is(e, "progress", "a.bvh"));
    std::fs::remove_file(&a).unwrap();
    ev.done("a.bvh"); // the run had the bytes already: its output is kept
    ev.seen_or_until("removed", |e| is(e, "removed", "a.bvh"));
    assert!(s.out("a.bvh").is_file());
    assert!(!job(&d, "a.bvh").input_present);

    // A rename mid-job: a delete of the old name plus a create of the new one.
    let b = s.add("kick", "b.bvh", SLOW);
    ev.until("progress", |e| is(e, "progress", "b.bvh"));
    std::fs::rename(&b, s.path("c.bvh")).unwrap();
    std::fs::rename(b.with_extension("toml"), s.path("c.toml")).unwrap();
    ev.done("c.bvh");
    ev.idle();
    assert!(s.out("c.bvh").is_file());
    assert!(!job(&d, "b.bvh").input_present);
    // Still serving.
    s.add("jump", "d.bvh", "");
    ev.done("d.bvh");
}

#[test]
fn a_restart_processes_exactly_what_is_missing_or_stale() {
    let s = Shots::new();
    s.add("kick", "kick.bvh", "");
    s.add("jump", "sub/jump.bvh", "");
    s.add("turn", "sub/deeper/turn.bvh", "");
    let once = WatchConfig { once: true, ..s.config() };
    let runs = |d: &Daemon| d.jobs().iter().map(|j| (j.file.display().to_string(), j.runs, j.state)).collect::<Vec<_>>();

    // First run on two workers.
    let (mut d, _ev) = start(WatchConfig { jobs: 2, ..once.clone() });
    d.wait().unwrap();
    assert!(d.jobs().iter().all(|j| j.state == JobState::Done && j.runs == 1), "{:?}", runs(&d));
    drop(d);

    // Restarted with nothing changed: zero runs.
    let (mut d, _ev) = start(once.clone());
    d.wait().unwrap();
    assert_eq!(d.jobs().len(), 3);
    assert!(d.jobs().iter().all(|j| j.state == JobState::Unchanged && j.runs == 0), "{:?}", runs(&d));
    drop(d);

    // As if killed mid-job (the report not yet renamed into place), and an output lost: exactly those run.
    std::fs::remove_file(s.out("sub/jump.report.json")).unwrap();
    std::fs::remove_file(s.out("sub/deeper/turn.bvh")).unwrap();
    let (mut d, _ev) = start(once);
    d.wait().unwrap();
    let ran: Vec<String> = d.jobs().iter().filter(|j| j.runs > 0).map(|j| j.file.display().to_string()).collect();
    assert_eq!(ran, ["sub/deeper/turn.bvh", "sub/jump.bvh"], "{:?}", runs(&d));
    assert!(d.jobs().iter().all(|j| j.state.succeeded()));
}

#[test]
fn a_sidecar_saved_alone_waits_for_its_bvh() {
    let s = Shots::new();
    let (d, mut ev) = s.start();
    ev.idle();
    std::fs::write(s.path("later.toml"), "seed = 5\n").unwrap();
    let got = ev.drain_for(Duration::from_millis(3 * QUIET_MS));
    // (The daemon goes busy while the sidecar settles, then idle again: nothing else.)
    let jobs_events = got.iter().filter(|e| e.job.is_some()).count();
    assert!(jobs_events == 0 && d.jobs().is_empty(), "{}", ev.log());
    std::fs::write(s.path("later.bvh"), read(sample("kick.bvh"))).unwrap();
    ev.done("later.bvh");
    assert_eq!(report(&s.out("later.report.json")).seed, 5);
}

#[test]
fn writes_into_the_output_folder_and_non_inputs_never_trigger_jobs() {
    let s = Shots::new();
    s.add("kick", "kick.bvh", "");
    let (d, mut ev) = s.start();
    ev.done("kick.bvh");
    ev.idle();
    let kick = read(sample("kick.bvh"));
    std::fs::create_dir_all(s.out("sub")).unwrap();
    for p in [s.out("x.bvh"), s.out("sub/y.bvh"), s.path(".hidden.bvh"), s.path("kick.detailed.bvh"), s.path(".unblock-1-1.tmp")] {
        std::fs::write(&p, &kick).unwrap();
    }
    std::fs::write(s.out("x.toml"), "seed = 1\n").unwrap();
    std::fs::write(s.path("notes.txt"), "x").unwrap();
    std::fs::create_dir_all(s.path(".git")).unwrap();
    std::fs::write(s.path(".git/z.bvh"), &kick).unwrap();
    let got = ev.drain_for(Duration::from_millis(4 * QUIET_MS));
    assert!(got.is_empty(), "events for non-inputs:\n{}", ev.log());
    assert_eq!(d.jobs().len(), 1);
}

#[test]
fn an_output_folder_deep_inside_is_not_watched_but_its_neighbours_are() {
    let s = Shots::new();
    let out = s.path("a/b/out");
    let (d, mut ev) = start(WatchConfig { out: Some(out.clone()), ..s.config() });
    ev.idle();
    std::fs::write(out.join("x.bvh"), read(sample("kick.bvh"))).unwrap();
    s.add("kick", "a/k1.bvh", ""); // beside the output's ancestors
    ev.done("a/k1.bvh");
    s.add("jump", "a/new/deeper/k2.bvh", ""); // a folder made after the start
    ev.done("a/new/deeper/k2.bvh");
    assert!(out.join("a/new/deeper/k2.bvh").is_file());
    assert_eq!(d.jobs().len(), 2, "{:?}", d.jobs().iter().map(|j| &j.file).collect::<Vec<_>>());
}

#[test]
fn an_unreadable_input_is_an_error_entry_and_the_daemon_goes_on() {
    let s = Shots::new();
    let (d, mut ev) = s.start();
    ev.idle();
    // Not a regular file (a FIFO would block a reader forever): refused, as root too.
    let fifo = s.path("pipe.bvh");
    let made = Command::new("mkfifo").arg(&fifo).status().map(|st| st.success()).unwrap_or(false);
    if made {
        let e = ev.until("failed pipe", |e| is(e, "failed", "pipe.bvh"));
        assert!(matches!(&e.kind, EventKind::Failed { error, .. } if error.message.contains("not a regular file")));
        assert!(s.out("pipe.error.txt").is_file());
    } else {
        eprintln!("skipped the FIFO case: mkfifo unavailable");
    }
    // Permissions: skipped where the file stays readable (root).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let locked = s.path("locked.bvh");
        std::fs::write(&locked, read(sample("kick.bvh"))).unwrap();
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o000)).unwrap();
        if std::fs::read(&locked).is_ok() {
            eprintln!("skipped the chmod 000 case: running as root, the file stays readable");
            std::fs::remove_file(&locked).unwrap();
        } else {
            let e = ev.until("failed locked", |e| is(e, "failed", "locked.bvh"));
            assert!(matches!(&e.kind, EventKind::Failed { error, .. } if error.message.contains("cannot read")));
            std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o644)).unwrap();
            ev.done("locked.bvh");
            assert!(!s.out("locked.error.txt").exists());
        }
    }
    s.add("kick", "good.bvh", "");
    ev.done("good.bvh");
    assert_eq!(job(&d, "good.bvh").state, JobState::Done);
}

#[test]
fn a_second_daemon_on_the_same_output_refuses_naming_the_pid() {
    let s = Shots::new();
    let (_d, mut ev) = s.start();
    ev.idle();
    match Daemon::start(s.config()) {
        Err(e @ WatchError::Locked { pid: Some(pid), .. }) => {
            assert_eq!(pid, std::process::id());
            assert!(e.to_string().contains(&format!("pid {pid}")), "{e}");
        }
        Err(e) => panic!("refused for another reason: {e}"),
        Ok(_) => panic!("a second daemon started on the same output folder"),
    }
}

#[test]
fn rerun_overrides_the_method_and_an_unchanged_save_does_not_run() {
    let s = Shots::new();
    let input = s.add("kick", "kick.bvh", "");
    let (d, mut ev) = s.start();
    ev.done("kick.bvh");
    // Saved with the same bytes: unchanged, no run.
    std::fs::write(&input, read(&input)).unwrap();
    ev.until("unchanged", |e| is(e, "unchanged", "kick.bvh"));
    assert_eq!(job(&d, "kick.bvh").runs, 1);
    // The dashboard's "cycle the method".
    let blend = DetailRequest { method: Some(Method::Blend), ..Default::default() };
    d.rerun(Path::new("kick.bvh"), blend.clone()).unwrap();
    let done = ev.done("kick.bvh");
    assert!(matches!(done.kind, EventKind::Done { method: Method::Blend, .. }));
    let j = job(&d, "kick.bvh");
    assert_eq!((j.runs, j.method, &j.request), (2, Some(Method::Blend), &blend));
    assert_eq!(report(&s.out("kick.report.json")).method, "blend");
    assert!(matches!(d.rerun(Path::new("nope.bvh"), DetailRequest::default()), Err(WatchError::NotAnInput { .. })));
}

// The binary.

fn unblock() -> Command {
    Command::new(env!("CARGO_BIN_EXE_unblock"))
}

/// Parses every stdout line as an event (each must be one JSON object).
fn json_events(stdout: &[u8]) -> Vec<Event> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str::<Event>(l).unwrap_or_else(|e| panic!("not an event line ({e}): {l}")))
        .collect()
}

/// A headless daemon child and its stdout lines.
struct WatchChild {
    child: Child,
    lines: Receiver<String>,
}

fn spawn_watch(dir: &Path) -> WatchChild {
    let mut child = unblock()
        .args(["watch", dir.to_str().unwrap(), "--headless", "--quiet-ms", "100"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    WatchChild { child, lines }
}

impl WatchChild {
    fn until(&self, what: &str, want: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + PATIENCE;
        loop {
            match self.lines.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
                Ok(l) if want(&l) => return l,
                Ok(_) => {}
                Err(_) => panic!("the child never printed {what}"),
            }
        }
    }
}

#[test]
fn once_exit_codes_and_headless_json_lines() {
    let s = Shots::new();
    s.add("kick", "kick.bvh", "");
    std::fs::write(s.path("bad.bvh"), "not a bvh\n").unwrap();
    let o = unblock().args(["watch", s.dir.to_str().unwrap(), "--once", "--quiet-ms", "50"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a failed file must fail --once");
    assert!(stderr.contains("bad.bvh") && stderr.contains("1 of 2 files failed"), "{stderr}");
    let events = json_events(&o.stdout);
    let done = events.iter().find(|e| is(e, "done", "kick.bvh")).expect("a done line");
    let line: serde_json::Value = serde_json::from_str(&done.to_json_line()).unwrap();
    for field in ["event", "job", "file", "t", "keys", "metrics", "output", "report", "duration_s", "method"] {
        assert!(line.get(field).is_some(), "done line lacks {field}: {line}");
    }
    assert!(line["keys"][0].get("shift_frames").is_some() && line["metrics"].get("foot_skate").is_some());
    assert!(events.iter().any(|e| is(e, "failed", "bad.bvh")));
    assert!(matches!(events.last().map(|e| &e.kind), Some(EventKind::Stopped)));

    // Fixed: every file succeeds, nothing done twice, exit 0, the error file gone.
    std::fs::write(s.path("bad.bvh"), read(sample("jump.bvh"))).unwrap();
    let o = unblock().args(["watch", s.dir.to_str().unwrap(), "--once", "--headless", "--quiet-ms", "50"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let events = json_events(&o.stdout);
    assert!(events.iter().any(|e| is(e, "unchanged", "kick.bvh")));
    assert!(events.iter().any(|e| is(e, "done", "bad.bvh")));
    assert!(!s.out("bad.error.txt").exists());
}

#[test]
fn killed_mid_job_a_restart_runs_only_that_file() {
    let s = Shots::new();
    s.add("jump", "jump.bvh", "");
    let mut c = spawn_watch(&s.dir);
    c.until("done of jump", |l| l.contains("\"done\"") && l.contains("jump.bvh"));
    s.add("kick", "kick.bvh", SLOW);
    c.until("progress of kick", |l| l.contains("\"progress\"") && l.contains("kick.bvh"));
    c.child.kill().unwrap(); // SIGKILL, mid-job
    c.child.wait().unwrap();
    assert!(!s.out("kick.report.json").exists());

    // The lock died with the process; only the killed job runs again.
    let o = unblock().args(["watch", s.dir.to_str().unwrap(), "--once", "--quiet-ms", "50"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let events = json_events(&o.stdout);
    assert!(events.iter().any(|e| is(e, "unchanged", "jump.bvh")));
    assert!(events.iter().any(|e| is(e, "done", "kick.bvh")));
    assert_eq!(events.iter().filter(|e| is(e, "started", "jump.bvh")).count(), 0);
    assert!(s.out("kick.report.json").is_file());
}

#[test]
fn a_second_binary_daemon_is_refused_with_the_pid_and_sigterm_stops_the_first_cleanly() {
    let s = Shots::new();
    let mut c = spawn_watch(&s.dir);
    c.until("ready", |l| l.contains("\"ready\""));
    let o = unblock().args(["watch", s.dir.to_str().unwrap(), "--once"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains(&format!("pid {}", c.child.id())), "{stderr}");

    let st = Command::new("kill").args(["-TERM", &c.child.id().to_string()]).status().unwrap();
    assert!(st.success());
    c.until("stopped", |l| l.contains("\"stopped\""));
    let status = c.child.wait().unwrap();
    assert!(status.success(), "SIGTERM exit: {status:?}");
}
