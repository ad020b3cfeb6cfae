//! `unblock watch`: keep a folder of blocking files detailed as they are saved (the daemon is
//! `unblock::watch`), and `unblock watch-bench`: its save-to-output latency, idle CPU and
//! start-up scan, measured.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use unblock::detail::sidecar::Sidecar;
use unblock::watch::{Control, Daemon, Event, EventKind, JobState, WatchConfig, DEFAULT_QUIET_MS};

/// Watch a folder: every saved BVH (and its .toml sidecar) is detailed into the output folder.
///
/// Details what is missing or stale, then again on every save of a BVH or its sidecar (a save
/// during a run cancels it). In a terminal a dashboard shows the jobs; without one, or with
/// --headless, stdout carries one JSON object per event. Exit code 0 when done or stopped by a
/// signal, 1 on an error (with --once: any file failed), 2 for a wrong command line.
#[derive(clap::Args)]
pub struct WatchArgs {
    /// Folder watched recursively for *.bvh and their *.toml sidecars.
    pub dir: PathBuf,
    /// Output folder (default: DIR/detailed), subfolders mirrored.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// One JSON object per event on stdout, diagnostics on stderr (also when stdout is not a terminal).
    #[arg(long)]
    pub headless: bool,
    /// Process what is missing or stale, then exit (non-zero if any file failed).
    #[arg(long)]
    pub once: bool,
    /// Worker threads detailing side by side.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Model folder (default: $UNBLOCK_MODEL, else the model built into the binary).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// How long (ms) a file must be still before it is read.
    #[arg(long, default_value_t = DEFAULT_QUIET_MS)]
    pub quiet_ms: u64,
}

impl WatchArgs {
    fn config(&self) -> WatchConfig {
        WatchConfig {
            out: self.out.clone(),
            jobs: self.jobs,
            quiet_ms: self.quiet_ms,
            once: self.once,
            model: self.model.clone(),
            ..WatchConfig::new(&self.dir)
        }
    }
}

/// Who shows the daemon's events.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frontend {
    /// JSON lines on stdout.
    Headless,
    /// The terminal dashboard (`unblock::tui`) over the same daemon.
    Dashboard,
}

impl Frontend {
    /// Headless when asked for or when stdout is not a terminal, else the dashboard.
    pub fn choose(a: &WatchArgs) -> Frontend {
        if a.headless || !std::io::stdout().is_terminal() {
            Frontend::Headless
        } else {
            Frontend::Dashboard
        }
    }
}

/// Runs the daemon until SIGINT / SIGTERM (or, with --once, until the folder is processed).
pub fn run(a: &WatchArgs) -> Result<()> {
    let mut daemon = Daemon::start(a.config())?;
    let events = daemon.events();
    eprintln!(
        "watching {} -> {} ({} worker{}, model {}, quiet {} ms)",
        daemon.dir().display(),
        daemon.out_dir().display(),
        a.jobs,
        if a.jobs == 1 { "" } else { "s" },
        daemon.model_source(),
        a.quiet_ms
    );
    stop_on_signals(daemon.control())?;
    match Frontend::choose(a) {
        Frontend::Headless => headless(&events),
        // The dashboard plugs in here (it gets the daemon and its events).
        Frontend::Dashboard => unblock::tui::run(&daemon, events)?,
    }
    daemon.wait()?;
    let jobs = daemon.jobs();
    let failed: Vec<_> = jobs.iter().filter(|j| j.input_present && !j.state.succeeded()).collect();
    if a.once && !failed.is_empty() {
        for j in &failed {
            match &j.error {
                Some(e) => eprintln!("failed: {}: {e}", j.file.display()),
                None => eprintln!("not done: {} ({:?})", j.file.display(), j.state),
            }
        }
        bail!("{} of {} files failed", failed.len(), jobs.len());
    }
    Ok(())
}

/// First SIGINT / SIGTERM: stop cleanly (running jobs are cancelled); a second one: exit now.
fn stop_on_signals(control: Control) -> Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]).context("installing signal handlers")?;
    std::thread::Builder::new().name("unblock-watch-signals".into()).spawn(move || {
        for (i, signal) in signals.forever().enumerate() {
            if i > 0 {
                std::process::exit(128 + signal);
            }
            eprintln!("stopping (signal {signal}); a second one exits at once");
            control.shutdown();
        }
    })?;
    Ok(())
}

/// One JSON line per event on stdout until the daemon stops; warnings and failures also as
/// text on stderr.
fn headless(events: &Receiver<Event>) {
    let stdout = std::io::stdout();
    for event in events {
        match &event.kind {
            EventKind::Warning { message } => {
                eprintln!("warning: {message}");
                continue;
            }
            EventKind::Failed { error, .. } => eprintln!("error: {error}"),
            _ => {}
        }
        let mut out = stdout.lock();
        let _ = writeln!(out, "{}", event.to_json_line());
        let _ = out.flush();
    }
}

/// Measure the watch daemon: save -> detailed output on disk, idle CPU, start-up scan.
#[derive(clap::Args)]
pub struct WatchBenchArgs {
    /// Blocking file to save (its sidecar is copied too); cut to --seconds.
    #[arg(long, default_value = "samples/walk.bvh")]
    pub sample: PathBuf,
    /// Length of the shot saved (seconds).
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Saves timed (the median is reported).
    #[arg(long, default_value_t = 20)]
    pub saves: usize,
    /// Seconds of idle watching whose CPU time is measured.
    #[arg(long, default_value_t = 10.0)]
    pub idle_s: f64,
    /// Files in the start-up scan (all already done).
    #[arg(long, default_value_t = 500)]
    pub files: usize,
    #[arg(long, default_value_t = DEFAULT_QUIET_MS)]
    pub quiet_ms: u64,
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Scratch folder (default: a new folder in the system's temporary folder, removed after).
    #[arg(long)]
    pub scratch: Option<PathBuf>,
}

pub fn bench(a: &WatchBenchArgs) -> Result<()> {
    let bvh = std::fs::read_to_string(&a.sample).with_context(|| format!("reading {}", a.sample.display()))?;
    let bvh = cut_bvh(&bvh, a.seconds).with_context(|| format!("cutting {} to {} s", a.sample.display(), a.seconds))?;
    let sidecar = std::fs::read(Sidecar::path_for(&a.sample)).ok();
    let scratch = match &a.scratch {
        Some(s) => s.clone(),
        None => std::env::temp_dir().join(format!("unblock-watch-bench-{}", std::process::id())),
    };
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch)?;
    let result = bench_in(a, &scratch, &bvh, sidecar.as_deref());
    if a.scratch.is_none() {
        let _ = std::fs::remove_dir_all(&scratch);
    }
    result
}

fn bench_in(a: &WatchBenchArgs, scratch: &Path, bvh: &str, sidecar: Option<&[u8]>) -> Result<()> {
    let config = |dir: &Path| WatchConfig { quiet_ms: a.quiet_ms, model: a.model.clone(), ..WatchConfig::new(dir) };

    // 1. Save -> output: each save changes the content (a trailing blank line more).
    let dir = scratch.join("saves");
    std::fs::create_dir_all(&dir)?;
    let shot = dir.join("shot.bvh");
    if let Some(s) = sidecar {
        std::fs::write(Sidecar::path_for(&shot), s)?;
    }
    let t = Instant::now();
    let daemon = Daemon::start(config(&dir))?;
    let start_s = t.elapsed().as_secs_f64();
    let events = daemon.events();
    wait_for(&events, |k| matches!(k, EventKind::Idle))?;
    let mut latencies = Vec::new();
    let mut detail_s = Vec::new();
    for i in 0..a.saves.max(1) {
        let text = format!("{bvh}{}", "\n".repeat(i + 1));
        let t = Instant::now();
        std::fs::write(&shot, text)?;
        let kind = wait_for(&events, |k| matches!(k, EventKind::Done { .. } | EventKind::Failed { .. }))?;
        let latency = t.elapsed().as_secs_f64();
        match kind {
            EventKind::Done { output, duration_s, .. } => {
                anyhow::ensure!(output.is_file(), "{} missing after its done event", output.display());
                latencies.push(latency);
                detail_s.push(duration_s);
            }
            EventKind::Failed { error, .. } => bail!("the benchmark shot failed: {error}"),
            _ => unreachable!(),
        }
        wait_for(&events, |k| matches!(k, EventKind::Idle))?;
    }
    let frames = bvh.lines().find_map(|l| l.trim().strip_prefix("Frames:")).map(|n| n.trim().to_string()).unwrap_or_default();
    println!("## unblock watch-bench\n");
    println!("daemon start (lock, model load, watch): {:.3} s", start_s);
    println!(
        "save -> output ({} saves of a {:.1} s shot, {frames} frames, default sampler, quiet {} ms): median {:.3} s (min {:.3}, max {:.3}); detail alone median {:.3} s",
        latencies.len(),
        a.seconds,
        a.quiet_ms,
        median(&mut latencies.clone()),
        latencies.iter().cloned().fold(f64::INFINITY, f64::min),
        latencies.iter().cloned().fold(0.0, f64::max),
        median(&mut detail_s)
    );

    // 2. Idle CPU of the watching daemon (this process, all threads).
    let cpu0 = process_cpu_s()?;
    let t = Instant::now();
    std::thread::sleep(Duration::from_secs_f64(a.idle_s));
    let (cpu, wall) = (process_cpu_s()? - cpu0, t.elapsed().as_secs_f64());
    let extra: Vec<Event> = events.try_iter().collect();
    println!("idle CPU over {wall:.1} s: {:.0} ms ({:.3} % of one core), {} events", cpu * 1e3, 100.0 * cpu / wall, extra.len());
    drop(daemon);

    // 3. Start-up scan of `files` inputs that are all done already.
    let dir = scratch.join("scan");
    let first = dir.join("s000/c0000.bvh");
    std::fs::create_dir_all(first.parent().unwrap())?;
    std::fs::write(&first, bvh)?;
    if let Some(s) = sidecar {
        std::fs::write(Sidecar::path_for(&first), s)?;
    }
    {
        let d = Daemon::start(WatchConfig { once: true, ..config(&dir) })?;
        let ev = d.events();
        let kind = wait_for(&ev, |k| matches!(k, EventKind::Done { .. } | EventKind::Failed { .. }))?;
        anyhow::ensure!(matches!(kind, EventKind::Done { .. }), "the scan's first file did not detail: {kind:?}");
    }
    let out = dir.join(unblock::watch::DEFAULT_OUT_DIR);
    let (done_bvh, done_report) = (out.join("s000/c0000.bvh"), out.join("s000/c0000.report.json"));
    for i in 1..a.files {
        let rel = PathBuf::from(format!("s{:03}/c{i:04}", i / 100));
        let input = dir.join(&rel).with_extension("bvh");
        std::fs::create_dir_all(input.parent().unwrap())?;
        std::fs::create_dir_all(out.join(&rel).parent().unwrap())?;
        std::fs::copy(&first, &input)?;
        if sidecar.is_some() {
            std::fs::copy(Sidecar::path_for(&first), Sidecar::path_for(&input))?;
        }
        std::fs::copy(&done_bvh, out.join(&rel).with_extension("bvh"))?;
        std::fs::copy(&done_report, out.join(&rel).with_extension("report.json"))?;
    }
    // Let the copies age past the quiet period, as files saved long before the daemon starts.
    std::thread::sleep(Duration::from_millis(a.quiet_ms + 50));
    let t = Instant::now();
    let mut d = Daemon::start(config(&dir))?;
    let started = t.elapsed().as_secs_f64();
    let ev = d.events();
    wait_for(&ev, |k| matches!(k, EventKind::Ready { .. }))?;
    let ready = t.elapsed().as_secs_f64();
    wait_for(&ev, |k| matches!(k, EventKind::Idle))?;
    let idle = t.elapsed().as_secs_f64();
    let jobs = d.jobs();
    let unchanged = jobs.iter().filter(|j| j.state == JobState::Unchanged).count();
    let runs: u32 = jobs.iter().map(|j| j.runs).sum();
    d.shutdown()?;
    println!(
        "start-up scan of {} done files: {:.3} s to decide (start {:.3} s, walk {:.3} s, hash and compare {:.3} s); {unchanged} unchanged, {runs} runs",
        a.files,
        idle,
        started,
        ready - started,
        idle - ready
    );
    Ok(())
}

/// Events until one of the kind `want`, which is returned (30 s at most).
fn wait_for(events: &Receiver<Event>, want: impl Fn(&EventKind) -> bool) -> Result<EventKind> {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let e = events.recv_timeout(left).context("the daemon went quiet or stopped")?;
        if want(&e.kind) {
            return Ok(e.kind);
        }
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

/// User + system CPU seconds of this process (all threads), from /proc/self/stat (ticks of
/// 1/100 s, the Linux USER_HZ).
fn process_cpu_s() -> Result<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").context("reading /proc/self/stat (Linux only)")?;
    let fields: Vec<&str> = stat.rsplit_once(')').context("malformed /proc/self/stat")?.1.split_whitespace().collect();
    // After the command name: state is field 3, utime 14 and stime 15 (1-based over the whole line).
    let ticks = |i: usize| -> Result<f64> { Ok(fields.get(i - 3).context("short /proc/self/stat")?.parse::<f64>()?) };
    Ok((ticks(14)? + ticks(15)?) / 100.0)
}

/// The first `seconds` of a BVH's motion (its header unchanged, `Frames:` rewritten).
fn cut_bvh(text: &str, seconds: f64) -> Result<String> {
    let lines: Vec<&str> = text.lines().collect();
    let fi = lines.iter().position(|l| l.trim_start().starts_with("Frames:")).context("no Frames: line")?;
    let ti = lines.iter().position(|l| l.trim_start().starts_with("Frame Time:")).context("no Frame Time: line")?;
    let frame_time: f64 = lines[ti].trim_start().trim_start_matches("Frame Time:").trim().parse()?;
    let frames: Vec<&str> = lines[ti + 1..].iter().copied().filter(|l| !l.trim().is_empty()).collect();
    let n = ((seconds / frame_time).round() as usize).clamp(2, frames.len());
    let mut out: Vec<String> = lines[..fi].iter().map(|s| s.to_string()).collect();
    out.push(format!("Frames: {n}"));
    out.extend(lines[fi + 1..=ti].iter().map(|s| s.to_string()));
    out.extend(frames[..n].iter().map(|s| s.to_string()));
    Ok(out.join("\n") + "\n")
}
