//! Owns: the terminal dashboard of `unblock watch` ([`run`]): its event loop, which waits on key
//! presses, the daemon's job events and a tick, updates the [`App`] and draws it. The daemon
//! runs exactly as headless underneath; the dashboard only reads job state and sends commands
//! through the job API ([`Control`](crate::watch::Control)).
//!
//! - `app`: the state, changed by events and key actions; no drawing.
//! - `input`: key presses -> actions, and the bindings the help is drawn from.
//! - `draw`: a pure `draw(&App, &mut Frame)`: jobs, detail (retiming table, quality, chart,
//!   stick figure, errors), log, help.
//! - `clip`: the selected job's motion read from its files, for the chart and figure.
//! - `reference`: the real-mocap reference values of the benchmark.
//! - `terminal`: raw mode, the alternate screen, and restoring both (also on panic).
//!
//! The loop never spins: it blocks until a message comes or the tick is due, every 250 ms
//! while something is queued or running (gauges, clocks), otherwise only when an age in the job
//! list would change its label (each second in the first minute, then every 30 s).

mod app;
mod clip;
mod draw;
mod input;
mod reference;
mod terminal;

use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use crossterm::event::Event as TermEvent;

pub use app::{activity, App, Command, Focus, Level, LogLine, LOG_LINES, TOLERANCE_STEP};
pub use clip::Clip;
pub use draw::draw;
pub use input::{action, Action, Binding, BINDINGS};
pub use reference::Reference;

use crate::watch::{Daemon, Event, EventKind};

/// What wakes the loop.
enum Msg {
    Input(TermEvent),
    Job(Event),
    /// The daemon stopped: its event channel closed.
    JobsClosed,
}

/// Shows the dashboard of `daemon` until the user quits (the daemon is then told to stop,
/// cancelling a running job) or the daemon stops. `events`: the daemon's event stream (its
/// first [`Daemon::events`], so the log starts at the start-up scan). The terminal is restored
/// on return, on error and on panic.
pub fn run(daemon: &Daemon, events: Receiver<Event>) -> Result<()> {
    let (tx, rx) = mpsc::channel();
    let job_tx = tx.clone();
    std::thread::Builder::new()
        .name("unblock-tui-events".into())
        .spawn(move || {
            for e in events {
                if job_tx.send(Msg::Job(e)).is_err() {
                    return;
                }
            }
            let _ = job_tx.send(Msg::JobsClosed);
        })
        .context("starting the dashboard's event thread")?;
    let mut session = terminal::enter().context("setting up the terminal")?;
    // Blocks in read() between key presses; it ends with the process.
    std::thread::Builder::new()
        .name("unblock-tui-input".into())
        .spawn(move || {
            while let Ok(e) = crossterm::event::read() {
                if tx.send(Msg::Input(e)).is_err() {
                    return;
                }
            }
        })
        .context("starting the dashboard's input thread")?;

    let control = daemon.control();
    let mut app = App::new(daemon.dir(), daemon.out_dir(), now());
    app.set_jobs(daemon.jobs());
    loop {
        app.tick(now());
        session.terminal.draw(|f| draw(&app, f))?;
        let mut msgs = match rx.recv_timeout(app.next_tick()) {
            Ok(m) => vec![m],
            Err(RecvTimeoutError::Timeout) => Vec::new(),
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        };
        // A burst (progress of several workers, a folder of saves) draws once.
        msgs.extend(rx.try_iter());
        let mut pull = false;
        for msg in msgs {
            match msg {
                Msg::Input(TermEvent::Key(key)) => {
                    let Some(a) = action(key) else { continue };
                    app.tick(now());
                    match app.on_action(a) {
                        Some(Command::Rerun { input, request }) => {
                            if let Err(e) = control.rerun(&input, request) {
                                app.note(Level::Error, format!("re-run refused: {e}"));
                            }
                        }
                        Some(Command::Quit) => {
                            control.shutdown();
                            return Ok(());
                        }
                        None => {}
                    }
                }
                // A resize needs nothing but the next draw, at the new size.
                Msg::Input(_) => {}
                Msg::Job(e) => {
                    pull |= !matches!(e.kind, EventKind::Progress { .. });
                    app.on_event(&e);
                }
                Msg::JobsClosed => return Ok(()),
            }
        }
        if pull {
            app.set_jobs(daemon.jobs());
        }
    }
}

/// Unix seconds.
fn now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// How long the loop may sleep: see the module doc.
pub(crate) fn tick_for(busy: bool, youngest_age_s: f64) -> Duration {
    match youngest_age_s {
        _ if busy => Duration::from_millis(250),
        a if a < 60.0 => Duration::from_secs(1),
        _ => Duration::from_secs(30),
    }
}
