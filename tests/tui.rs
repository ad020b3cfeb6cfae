//! The watch dashboard without a terminal: App states built from job snapshots (and, once, from
//! a real daemon on a temporary folder), drawn into ratatui's `TestBackend` and read back from
//! the buffer; key actions; tolerance edits saved into a sidecar that keeps its comments.

use std::path::{Path, PathBuf};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::style::Color;
use ratatui::Terminal;
use unblock::detail::sidecar::Sidecar;
use unblock::detail::sidecar_edit::{save_key_tolerances, set_key_tolerance, SidecarEditError};
use unblock::detail::{DetailRequest, Report};
use unblock::model::method::Method;
use unblock::tui::{action, draw, Action, App, Command, Focus, Reference};
use unblock::watch::{Daemon, Event, EventKind, JobError, JobSnapshot, JobState, StepProgress, WatchConfig};

/// The clock of the constructed states (Unix seconds).
const NOW: f64 = 1_750_000_000.0;

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples").join(name)
}

/// samples/NAME.bvh and NAME.toml copied into `dir`.
fn copy_sample(dir: &Path, name: &str) -> PathBuf {
    let bvh = dir.join(format!("{name}.bvh"));
    std::fs::copy(sample(&format!("{name}.bvh")), &bvh).unwrap();
    std::fs::copy(sample(&format!("{name}.toml")), dir.join(format!("{name}.toml"))).unwrap();
    bvh
}

fn render(app: &App, width: u16, height: u16) -> Buffer {
    let mut terminal = Terminal::new(TestBackend::new(width, height)).unwrap();
    terminal.draw(|f| draw(app, f)).unwrap();
    terminal.backend().buffer().clone()
}

/// The buffer as text, one string per row.
fn rows(buf: &Buffer) -> Vec<String> {
    (0..buf.area.height).map(|y| (0..buf.area.width).map(|x| buf[(x, y)].symbol()).collect()).collect()
}

fn screen(buf: &Buffer) -> String {
    rows(buf).join("\n")
}

/// First row holding `text`.
fn row_of(buf: &Buffer, text: &str) -> usize {
    rows(buf).iter().position(|r| r.contains(text)).unwrap_or_else(|| panic!("no row holds {text:?}:\n{}", screen(buf)))
}

fn is_braille(s: &str) -> bool {
    s.chars().next().is_some_and(|c| ('\u{2801}'..='\u{28ff}').contains(&c))
}

/// Braille cells in rows `rows` (any column), and those of colour `fg`.
fn braille(buf: &Buffer, rows: std::ops::Range<usize>, fg: Option<Color>) -> usize {
    let mut n = 0;
    for y in rows {
        for x in 0..buf.area.width {
            let c = &buf[(x, y as u16)];
            if is_braille(c.symbol()) && fg.is_none_or(|f| c.fg == f) {
                n += 1;
            }
        }
    }
    n
}

fn key(c: char) -> Action {
    action(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE)).unwrap()
}

fn snapshot(id: u64, file: &str, state: JobState, dir: &Path) -> JobSnapshot {
    let out = dir.join("detailed").join(file);
    JobSnapshot { state, ..JobSnapshot::new(id, file.into(), dir.join(file), out, DetailRequest::default()) }
}

/// A report of kick.bvh's five keys (frames 0, 12, 20, 32, 46), as the daemon would write it.
fn kick_report(input: &Path, output: &Path) -> Report {
    let key = |a: usize, d: usize, c: f32, ke: f64| {
        serde_json::json!({"authored_frame": a, "detailed_frame": d, "shift_frames": d as i64 - a as i64, "tolerance": c,
            "tolerance_by_joint": {}, "posed": ["hip"], "key_error_m": ke, "key_error_all_m": ke * 1.4})
    };
    serde_json::from_value(serde_json::json!({
        "schema": 1, "input": input, "output": output, "method": "refine", "method_label": "refine",
        "sampler": {"kind": "ddim", "steps": 50, "refine_every": 5, "ground_fix": true},
        "seed": 0, "model": "built-in", "fps": 30.0, "frames": 60, "windows": 1, "keys_from": "stepped",
        "keys": [key(0, 0, 0.85, 0.012), key(12, 14, 0.85, 0.043), key(20, 23, 0.9, 0.061), key(32, 30, 0.85, 0.052), key(46, 46, 0.85, 0.02)],
        "metrics": {"foot_skate": 0.02, "jitter": 35.1, "seam_jitter_ratio": null},
        "timing": {"sampling_s": 0.2, "total_s": 0.21}
    }))
    .unwrap()
}

/// A done job of kick.bvh in `dir`, its "output" the blocking itself (so the motion loads).
fn done_kick(dir: &Path) -> JobSnapshot {
    let input = copy_sample(dir, "kick");
    let mut j = snapshot(1, "kick.bvh", JobState::Done, dir);
    j.output = input.clone();
    j.report = Some(kick_report(&input, &input));
    j.method = Some(Method::Refine);
    j.method_label = Some("refine".into());
    j.duration_s = Some(0.21);
    j.finished_at = Some(NOW - 5.0);
    j.content_hash = Some("abc".into());
    j
}

/// One job in every state, activities one minute apart (the running one newest).
fn every_state(dir: &Path) -> Vec<JobSnapshot> {
    let states = [
        (JobState::Running, "run.bvh"),
        (JobState::Queued, "queue.bvh"),
        (JobState::Failed, "bad.bvh"),
        (JobState::Superseded, "saved_again.bvh"),
        (JobState::Done, "kick.bvh"),
        (JobState::Unchanged, "same.bvh"),
        (JobState::Cancelled, "stopped.bvh"),
    ];
    states
        .iter()
        .enumerate()
        .map(|(i, (state, file))| {
            let mut j = snapshot(10 - i as u64, file, *state, dir);
            j.changed_at = Some(NOW - 60.0 * i as f64 - 3.0);
            j.method = Some(Method::Refine);
            j.method_label = Some("refine".into());
            match state {
                JobState::Running => j.progress = Some(StepProgress { done: 25, total: 50 }),
                JobState::Failed => {
                    j.error = Some(JobError {
                        file: Some(dir.join("bad.toml")),
                        line: Some(3),
                        message: "unknown field `tolerence`, expected `tolerance`".into(),
                    })
                }
                JobState::Done => j.duration_s = Some(0.21),
                _ => {}
            }
            j
        })
        .collect()
}

#[test]
fn job_list_shows_every_state_newest_first_failed_in_red() {
    let tmp = tempfile::tempdir().unwrap();
    let mut app = App::new("/shots", "/shots/detailed", NOW);
    let mut jobs = every_state(tmp.path());
    jobs.reverse(); // the App sorts by activity, not by the order given
    app.set_jobs(jobs);
    let buf = render(&app, 100, 30);
    let text = screen(&buf);
    for word in ["▶ running", "… queued", "✗ failed", "↻ superseded", "✓ done", "= unchanged", "■ cancelled"] {
        assert!(text.contains(word), "{word} missing:\n{text}");
    }
    assert!(text.contains("7 jobs · 1 running · 1 failed"), "{text}");
    // Newest activity first: running (3 s ago) above queued (1 min) above failed (2 min).
    let (run, queue, bad) = (row_of(&buf, "run.bvh"), row_of(&buf, "queue.bvh"), row_of(&buf, "bad.bvh"));
    assert!(run < queue && queue < bad, "order: {run} {queue} {bad}");
    // The running job's gauge, half done.
    let run_row = &rows(&buf)[run];
    assert!(run_row.contains("▰▰▰▱▱▱  50%"), "{run_row}");
    assert!(run_row.contains("3 s") && rows(&buf)[queue].contains("1 min"), "{run_row}");
    // The failed row is red.
    let x = rows(&buf)[bad].find("bad.bvh").unwrap();
    let x = rows(&buf)[bad][..x].chars().count() as u16;
    assert_eq!(buf[(x, bad as u16)].fg, Color::Red);
    assert_ne!(buf[(x, run as u16)].fg, Color::Red);
    // The selection starts on the newest job, whose gauge the detail pane shows too.
    assert_eq!(app.selected_job().unwrap().file, Path::new("run.bvh"));
    assert!(text.contains("running: step 25 of 50"), "{text}");
}

#[test]
fn job_list_at_80_by_24_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let mut app = App::new("/shots", "/shots/detailed", NOW);
    app.set_jobs(every_state(tmp.path()).into_iter().take(4).collect());
    let buf = render(&app, 80, 24);
    let top: Vec<String> = rows(&buf).into_iter().take(7).collect();
    let want = [
        " unblock watch  /shots -> /shots/detailed         4 jobs · 1 running · 1 failed ",
        " Jobs (4, newest first) ────────────────────────────────────────────────────────",
        " State        File                          Method           Time        Changed",
        "›▶ running    run.bvh                       refine           ▰▰▰▱▱▱  50%     3 s",
        " … queued     queue.bvh                     refine           –             1 min",
        " ✗ failed     bad.bvh                       refine           –             2 min",
        " ↻ superseded saved_again.bvh               refine           –             3 min",
    ];
    assert_eq!(top, want, "\n{}", screen(&buf));
    let last = rows(&buf).pop().unwrap();
    assert!(last.contains("Enter open") && last.contains("q quit"), "{last}");
}

#[test]
fn progress_events_move_the_gauge_and_events_fill_the_log() {
    let tmp = tempfile::tempdir().unwrap();
    let mut app = App::new("/shots", "/shots/detailed", NOW);
    app.set_jobs(every_state(tmp.path()));
    let ev = |kind| Event { kind, job: Some(10), file: Some("run.bvh".into()), t: NOW };
    app.on_event(&ev(EventKind::Progress { done: 40, total: 50 }));
    app.on_event(&ev(EventKind::Superseded { run: 1 }));
    app.on_event(&Event { kind: EventKind::Warning { message: "watcher: overflow".into() }, job: None, file: None, t: NOW });
    let text = screen(&render(&app, 100, 30));
    assert!(text.contains("▰▰▰▰▰▱  80%"), "{text}");
    assert!(text.contains("run.bvh superseded by a newer save"), "{text}");
    assert!(text.contains("warning: watcher: overflow"), "{text}");
    // The loop ticks fast only while something runs, else when an age label would change.
    assert!(app.busy());
    assert_eq!(app.next_tick(), Duration::from_millis(250));
    let mut idle = App::new("/shots", "/shots/detailed", NOW);
    idle.set_jobs(every_state(tmp.path()).into_iter().skip(4).collect());
    assert!(!idle.busy());
    assert_eq!(idle.next_tick(), Duration::from_secs(30));
    idle.tick(NOW - 200.0);
    assert_eq!(idle.next_tick(), Duration::from_secs(1));
}

#[test]
fn selected_job_shows_retiming_quality_chart_and_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let mut app = App::new(tmp.path(), tmp.path().join("detailed"), NOW);
    app.set_jobs(vec![done_kick(tmp.path())]);
    assert!(app.clip().is_some(), "motion not loaded");
    assert_eq!(app.on_action(key('j')), None);
    assert_eq!(app.on_action(Action::Open), None);
    assert_eq!(app.focus(), Focus::Keys);
    app.on_action(Action::Down);
    app.on_action(Action::Down); // key 3: authored 20, landed 23
    let buf = render(&app, 100, 30);
    let text = screen(&buf);
    // The retiming table: key, authored, detailed, signed shift with its arrow, tolerance, KE.
    let header = row_of(&buf, "Key Auth");
    assert!(rows(&buf)[header].contains("Det") && rows(&buf)[header].contains("Shift") && rows(&buf)[header].contains("KE m"));
    let k3 = &rows(&buf)[row_of(&buf, "›3")];
    for cell in ["20", "23", "→ +3", "0.90", "0.061"] {
        assert!(k3.contains(cell), "{cell} missing in {k3}");
    }
    assert!(rows(&buf)[row_of(&buf, " 4 ")].contains("← −2"), "{text}");
    // Quality beside the real-mocap reference.
    let real = Reference::bench();
    assert!(real.foot_skate.is_some() && real.jitter.is_some() && real.key_error_m.is_some(), "{real:?}");
    let skate = &rows(&buf)[row_of(&buf, "FootSkate")];
    assert!(skate.contains("0.020") && skate.contains(&format!("{:.3}", real.foot_skate.unwrap())), "{skate}");
    assert!(rows(&buf)[row_of(&buf, "Jitter ")].contains("35.1"), "{text}");
    assert!(rows(&buf)[row_of(&buf, "KE  ")].contains("0.038"), "{text}"); // mean of the five
                                                                           // The chart, with its curves and key ticks, above the figure.
    let (chart, figure) = (row_of(&buf, "Joint speed"), row_of(&buf, "Key 3 authored f20 → detailed f23"));
    assert!(chart < figure);
    assert!(braille(&buf, chart + 1..figure, Some(Color::Cyan)) > 10, "no detailed curve:\n{text}");
    assert!(braille(&buf, chart + 1..figure, Some(Color::LightYellow)) > 0, "no authored ticks:\n{text}");
    assert!(braille(&buf, chart + 1..figure, Some(Color::LightGreen)) > 0, "no landed ticks:\n{text}");
    // The stick figures: authored (yellow) and detailed (cyan), front and side, on a floor line.
    let log = row_of(&buf, " Log ");
    assert!(rows(&buf)[figure + 1].contains("front") && rows(&buf)[figure + 1].contains("side"), "{text}");
    assert!(braille(&buf, figure + 1..log, Some(Color::Yellow)) + braille(&buf, figure + 1..log, Some(Color::LightYellow)) > 20, "{text}");
    assert!(braille(&buf, figure + 1..log, Some(Color::Cyan)) + braille(&buf, figure + 1..log, Some(Color::LightCyan)) > 20, "{text}");
    assert!(braille(&buf, figure + 1..log, Some(Color::DarkGray)) >= 4, "no floor line:\n{text}");
    // Every size from small to large draws (no panic) and keeps the essentials at 80 x 24.
    for (w, h) in [(80, 24), (120, 40), (60, 16), (20, 6)] {
        let text = screen(&render(&app, w, h));
        if (w, h) == (80, 24) {
            assert!(
                text.contains("Retiming") && text.contains("Speed ━block") && text.contains("Key 3") && text.contains("FootSkate"),
                "{text}"
            );
        }
    }
}

#[test]
fn failed_job_shows_its_error_in_full() {
    let tmp = tempfile::tempdir().unwrap();
    let mut app = App::new("/shots", "/shots/detailed", NOW);
    app.set_jobs(every_state(tmp.path()));
    app.on_action(Action::Down);
    app.on_action(Action::Down);
    assert_eq!(app.selected_job().unwrap().state, JobState::Failed);
    let buf = render(&app, 100, 30);
    let text = screen(&buf);
    assert!(text.contains("This input cannot be detailed"), "{text}");
    let bad_toml = tmp.path().join("bad.toml").display().to_string();
    let file = row_of(&buf, &format!("File     {bad_toml}"));
    assert!(rows(&buf)[file + 1].starts_with("Line     3 "), "{text}");
    let message = row_of(&buf, "Message  unknown field `tolerence`, expected `tolerance`");
    let x = rows(&buf)[message].find("unknown").unwrap() as u16;
    assert_eq!(buf[(x, message as u16)].fg, Color::Red);
}

#[test]
fn keys_map_to_actions_and_commands() {
    let code = |c| action(KeyEvent::new(c, KeyModifiers::NONE));
    assert_eq!(code(KeyCode::Up), Some(Action::Up));
    assert_eq!(code(KeyCode::Char('k')), Some(Action::Up));
    assert_eq!(code(KeyCode::Down), Some(Action::Down));
    assert_eq!(code(KeyCode::Enter), Some(Action::Open));
    assert_eq!(code(KeyCode::Esc), Some(Action::Back));
    assert_eq!(code(KeyCode::Char('x')), None);
    assert_eq!(action(KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)), Some(Action::Quit));
    for (c, a) in [
        ('r', Action::Rerun),
        ('m', Action::CycleMethod),
        ('+', Action::ToleranceUp),
        ('-', Action::ToleranceDown),
        ('s', Action::Save),
        ('o', Action::ShowOutput),
        ('?', Action::Help),
        ('q', Action::Quit),
    ] {
        assert_eq!(key(c), a);
    }

    let tmp = tempfile::tempdir().unwrap();
    let mut app = App::new(tmp.path(), tmp.path().join("detailed"), NOW);
    app.set_jobs(vec![done_kick(tmp.path())]);
    // m cycles the method (refine -> no-tolerance -> blend); r re-runs with it.
    app.on_action(key('m'));
    app.on_action(key('m'));
    assert_eq!(app.rerun_method(1), Some(Method::Blend));
    let text = screen(&render(&app, 100, 30));
    assert!(text.contains("→ blend") && text.contains("r runs blend"), "{text}");
    match app.on_action(key('r')) {
        Some(Command::Rerun { input, request }) => {
            assert_eq!(input, tmp.path().join("kick.bvh"));
            assert_eq!(request.method, Some(Method::Blend));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(app.rerun_method(1), None, "sent with the re-run");
    // o prints the output path in the log.
    app.on_action(key('o'));
    let out = tmp.path().join("kick.bvh").display().to_string();
    assert!(app.log().any(|l| l.text.contains(&out)));
    // ? shows the help page; any key closes it.
    app.on_action(key('?'));
    let text = screen(&render(&app, 80, 24));
    assert!(text.contains(" Keys ") && text.contains("save the tolerance edits"), "{text}");
    assert_eq!(app.on_action(Action::Down), None);
    assert!(!screen(&render(&app, 80, 24)).contains(" Keys "));
    assert_eq!(app.on_action(key('q')), Some(Command::Quit));
    assert!(app.should_quit());
}

#[test]
fn tolerance_edit_is_saved_into_the_sidecar_keeping_its_comments() {
    let tmp = tempfile::tempdir().unwrap();
    let mut app = App::new(tmp.path(), tmp.path().join("detailed"), NOW);
    app.set_jobs(vec![done_kick(tmp.path())]);
    // Outside the open job, +/- only hint.
    app.on_action(key('+'));
    assert!(app.edits(1).is_none());
    app.on_action(Action::Open);
    app.on_action(Action::Down);
    app.on_action(Action::Down); // key frame 20, no [[key]] tolerance yet: starts at tolerance.posed 0.85
    app.on_action(key('+'));
    app.on_action(key('+'));
    app.on_action(key('-'));
    app.on_action(key('+'));
    assert_eq!(app.edits(1).unwrap().get(&20), Some(&0.95));
    let text = screen(&render(&app, 100, 30));
    assert!(text.contains("0.95*") && text.contains("1 unsaved edit"), "{text}");
    app.on_action(key('s'));
    assert!(app.edits(1).is_none(), "{:?}", app.log().last());
    let saved = std::fs::read_to_string(tmp.path().join("kick.toml")).unwrap();
    let want = "# Front kick: keep the kicking leg as authored, let the arms and spine follow the prior.\n[tolerance]\nposed = 0.85\nunposed = 0.5\n\n[[key]]\nframe = 20\ntolerance = 0.95\n[key.joints]\nrThigh = 0.97\nrShin = 0.97\n";
    assert_eq!(saved, want);
    assert!(app.log().last().unwrap().text.contains("saved kick.toml"));
    // s with nothing to save writes nothing.
    app.on_action(key('s'));
    assert_eq!(std::fs::read_to_string(tmp.path().join("kick.toml")).unwrap(), want);
}

#[test]
fn sidecar_edits_keep_layout_and_are_validated() {
    // Update in place: the value's comment stays.
    let text = "seed = 3 # mine\n\n[[key]]\nframe = 24\ntolerance = 0.9   # tight\n";
    assert_eq!(set_key_tolerance(text, 24, 0.75).unwrap(), "seed = 3 # mine\n\n[[key]]\nframe = 24\ntolerance = 0.75   # tight\n");
    // A new key after the existing ones, before later tables.
    let text = "# jump\n[[key]]\nframe = 24\ntolerance = 0.9\n\n[rig]\nup = \"y\"\n";
    assert_eq!(
        set_key_tolerance(text, 14, 0.5).unwrap(),
        "# jump\n[[key]]\nframe = 24\ntolerance = 0.9\n\n[[key]]\nframe = 14\ntolerance = 0.5\n\n[rig]\nup = \"y\"\n"
    );
    // No sidecar text yet; the shortest decimal of the f32.
    assert_eq!(set_key_tolerance("", 12, 0.95).unwrap(), "[[key]]\nframe = 12\ntolerance = 0.95\n");
    // Inline-table form.
    assert_eq!(set_key_tolerance("key = [{ frame = 3, tolerance = 0.2 }]\n", 3, 0.4).unwrap(), "key = [{ frame = 3, tolerance = 0.4 }]\n");
    // Refusals.
    assert!(matches!(set_key_tolerance("", 1, 1.5), Err(SidecarEditError::Tolerance { .. })));
    assert!(matches!(set_key_tolerance("key = 3\n", 1, 0.5), Err(SidecarEditError::Shape { .. })));
    match set_key_tolerance("seed = 1\n[[key]\n", 1, 0.5) {
        Err(SidecarEditError::Syntax { line, .. }) => assert_eq!(line, 2),
        other => panic!("{other:?}"),
    }

    // Saving: validated against the BVH with the sidecar parser; a bad sidecar is left alone.
    let tmp = tempfile::tempdir().unwrap();
    let bvh = copy_sample(tmp.path(), "jump");
    let path = save_key_tolerances(&bvh, &[(24, 0.6), (14, 0.7)]).unwrap();
    let saved = std::fs::read_to_string(&path).unwrap();
    assert!(saved.starts_with("# Standing jump. Keys listed explicitly"), "{saved}");
    let clip = unblock::motion::bvh::Bvh::load(&bvh).unwrap();
    let side = Sidecar::parse(&saved, &path, &clip.joint_names(), clip.num_frames()).unwrap();
    assert_eq!(side.key_override(24).unwrap().tolerance, Some(0.6));
    assert_eq!(side.key_override(14).unwrap().tolerance, Some(0.7));
    let bad = "[tolerance.joints]\nnoSuchJoint = 0.5\n";
    std::fs::write(&path, bad).unwrap();
    let err = save_key_tolerances(&bvh, &[(24, 0.6)]).unwrap_err();
    assert!(matches!(err, SidecarEditError::Invalid(_)), "{err}");
    assert!(err.to_string().contains("jump.toml:2:"), "{err}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), bad);
}

#[test]
fn reference_values_are_read_loosely() {
    let r = Reference::from_json(r#"{"rows": [{"method": "real clips", "footskate": 0.1, "jitter": "n/a"}]}"#);
    assert_eq!(r, Reference { foot_skate: Some(0.1), jitter: None, key_error_m: None });
    assert_eq!(Reference::from_json("[1, 2]"), Reference::default());
    assert_eq!(Reference::from_json("not json"), Reference::default());
}

/// Events until one matching `want` (60 s at most on a busy two-core machine).
fn wait_for(events: &Receiver<Event>, seen: &mut Vec<Event>, want: impl Fn(&Event) -> bool) -> Event {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let e = events.recv_timeout(left).unwrap_or_else(|_| panic!("timed out; seen: {seen:#?}"));
        seen.push(e.clone());
        if want(&e) {
            return e;
        }
    }
}

#[test]
fn real_daemon_end_to_end_edit_save_and_rerun() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().canonicalize().unwrap().join("shots");
    std::fs::create_dir(&dir).unwrap();
    copy_sample(&dir, "kick");
    std::fs::write(dir.join("bad.bvh"), "HIERARCHY\nROOT hip\n{\n  OFFSET 0 0\n").unwrap();
    let daemon = Daemon::start(WatchConfig { quiet_ms: 100, ..WatchConfig::new(&dir) }).unwrap();
    let events = daemon.events();
    let mut seen = Vec::new();
    let now = || std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
    wait_for(&events, &mut seen, |e| matches!(e.kind, EventKind::Idle));
    let mut app = App::new(daemon.dir(), daemon.out_dir(), now());
    for e in &seen {
        app.on_event(e);
    }
    app.set_jobs(daemon.jobs());
    let buf = render(&app, 100, 30);
    let text = screen(&buf);
    assert!(text.contains("✓ done") && text.contains("✗ failed"), "{text}");
    assert!(text.contains("kick.bvh done in") && text.contains("bad.bvh failed"), "{text}");
    // Select kick, open it; its real report's keys are in the table.
    while app.selected_job().unwrap().file != Path::new("kick.bvh") {
        app.on_action(Action::Down);
    }
    let report = app.selected_job().unwrap().report.clone().unwrap();
    assert_eq!(report.keys.iter().map(|k| k.authored_frame).collect::<Vec<_>>(), [0, 12, 20, 32, 46]);
    app.on_action(Action::Open);
    let buf = render(&app, 100, 30);
    let k1 = report.keys[0].detailed_frame.to_string();
    assert!(rows(&buf)[row_of(&buf, "›1")].contains(&k1), "{}", screen(&buf));
    let (chart, figure) = (row_of(&buf, "Joint speed"), row_of(&buf, "Key 1 authored f0"));
    assert!(braille(&buf, chart + 1..figure, Some(Color::Cyan)) > 10, "no detailed curve:\n{}", screen(&buf));
    assert!(braille(&buf, chart + 1..figure, Some(Color::Yellow)) > 10, "no blocking curve:\n{}", screen(&buf));
    assert!(braille(&buf, figure + 1..30, Some(Color::Cyan)) > 10, "no detailed figure:\n{}", screen(&buf));
    // Raise key 3's tolerance (frame 20) and save: the daemon re-runs it from the sidecar change.
    app.on_action(Action::Down);
    app.on_action(Action::Down);
    app.on_action(key('+'));
    app.on_action(key('s'));
    assert!(std::fs::read_to_string(dir.join("kick.toml")).unwrap().contains("frame = 20\ntolerance = 0.9\n[key.joints]"));
    let kick = |e: &Event| e.file.as_deref() == Some(Path::new("kick.bvh"));
    wait_for(&events, &mut seen, |e| kick(e) && matches!(e.kind, EventKind::Queued { reason: unblock::watch::QueueReason::Changed }));
    wait_for(&events, &mut seen, |e| kick(e) && matches!(e.kind, EventKind::Done { .. }));
    app.set_jobs(daemon.jobs());
    let after = app.selected_job().unwrap().report.clone().unwrap();
    assert!(after.keys[2].tolerance > report.keys[2].tolerance, "{} -> {}", report.keys[2].tolerance, after.keys[2].tolerance);
    // m + r: a re-run with the next method, through the job API.
    app.on_action(key('m'));
    let Some(Command::Rerun { input, request }) = app.on_action(key('r')) else { panic!("no re-run") };
    daemon.rerun(&input, request).unwrap();
    let done = wait_for(&events, &mut seen, |e| kick(e) && matches!(e.kind, EventKind::Done { .. }));
    assert!(matches!(done.kind, EventKind::Done { method: Method::NoTolerance, .. }), "{done:?}");
    app.set_jobs(daemon.jobs());
    assert_eq!(app.selected_job().unwrap().method, Some(Method::NoTolerance));
    assert!(screen(&render(&app, 80, 24)).contains("no-tolerance"));
}
