//! Owns: the terminal while the dashboard has it: raw mode and the alternate screen on
//! [`enter`], the cursor and the user's screen back when the [`Session`] drops (also on an
//! error return) and from a panic hook, before the panic message prints, while a session is on.

use std::io::{self, Stdout};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

use crossterm::cursor::Show;
use crossterm::execute;
use crossterm::terminal::{disable_raw_mode, enable_raw_mode, EnterAlternateScreen, LeaveAlternateScreen};
use ratatui::backend::CrosstermBackend;
use ratatui::Terminal;

/// A session holds the terminal now (the panic hook restores it only then).
static ACTIVE: AtomicBool = AtomicBool::new(false);

/// The dashboard's terminal; restores the user's terminal when dropped.
pub struct Session {
    pub terminal: Terminal<CrosstermBackend<Stdout>>,
}

/// Raw mode, alternate screen, a panic hook that restores both.
pub fn enter() -> io::Result<Session> {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if ACTIVE.swap(false, Ordering::SeqCst) {
                restore();
            }
            previous(info);
        }));
    });
    enable_raw_mode()?;
    ACTIVE.store(true, Ordering::SeqCst);
    match execute!(io::stdout(), EnterAlternateScreen).and_then(|_| Terminal::new(CrosstermBackend::new(io::stdout()))) {
        Ok(terminal) => Ok(Session { terminal }),
        Err(e) => {
            ACTIVE.store(false, Ordering::SeqCst);
            restore();
            Err(e)
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        if ACTIVE.swap(false, Ordering::SeqCst) {
            restore();
        }
    }
}

/// Best effort: there is nowhere to report a terminal that cannot be restored.
fn restore() {
    let _ = disable_raw_mode();
    let _ = execute!(io::stdout(), LeaveAlternateScreen, Show);
}
