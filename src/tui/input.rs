//! Owns: the dashboard's key bindings: terminal key events -> [`Action`]s, and the one table
//! of bindings the help line and the help page are drawn from.

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

/// What a key asks the dashboard to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    Up,
    Down,
    /// Open the selected job: the selection moves to its keys.
    Open,
    /// Back from the keys to the job list (or close the help page).
    Back,
    /// Run the selected job again (with the method chosen by [`Action::CycleMethod`], if any).
    Rerun,
    /// Choose the next method for the selected job's re-run.
    CycleMethod,
    /// Raise / lower the selected key's tolerance (not saved yet).
    ToleranceUp,
    ToleranceDown,
    /// Write the selected job's tolerance edits into its sidecar.
    Save,
    /// Print the selected job's output path in the log.
    ShowOutput,
    Help,
    Quit,
}

/// One binding as the help page lists it: keys, what they do.
pub struct Binding {
    pub keys: &'static str,
    /// Short form for the help line.
    pub short: &'static str,
    pub what: &'static str,
}

/// Every binding, in the help page's order.
pub const BINDINGS: [Binding; 11] = [
    Binding { keys: "↑↓/jk", short: "select", what: "select a job, or a key of the open job" },
    Binding { keys: "Enter", short: "open", what: "open the job: its keys become selectable" },
    Binding { keys: "Esc", short: "back", what: "back to the job list (or close this page)" },
    Binding { keys: "r", short: "re-run", what: "run the job again (with the method chosen by m)" },
    Binding { keys: "m", short: "method", what: "cycle the method for the next re-run" },
    Binding { keys: "+/-", short: "tolerance", what: "raise / lower the selected key's tolerance by 0.05" },
    Binding { keys: "s", short: "save", what: "save the tolerance edits into the sidecar (the daemon re-runs it)" },
    Binding { keys: "o", short: "output", what: "print the job's output path in the log" },
    Binding { keys: "?", short: "help", what: "show or hide this page" },
    Binding { keys: "q", short: "quit", what: "quit (cancels a running job)" },
    Binding { keys: "Ctrl-C", short: "quit", what: "quit" },
];

/// The action of a key press, if it has one (releases and repeats of other kinds are ignored).
pub fn action(key: KeyEvent) -> Option<Action> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    if key.modifiers.contains(KeyModifiers::CONTROL) {
        return matches!(key.code, KeyCode::Char('c') | KeyCode::Char('C')).then_some(Action::Quit);
    }
    Some(match key.code {
        KeyCode::Up | KeyCode::Char('k') => Action::Up,
        KeyCode::Down | KeyCode::Char('j') => Action::Down,
        KeyCode::Enter | KeyCode::Right | KeyCode::Char('l') => Action::Open,
        KeyCode::Esc | KeyCode::Left | KeyCode::Char('h') | KeyCode::Backspace => Action::Back,
        KeyCode::Char('r') => Action::Rerun,
        KeyCode::Char('m') => Action::CycleMethod,
        KeyCode::Char('+') | KeyCode::Char('=') => Action::ToleranceUp,
        KeyCode::Char('-') | KeyCode::Char('_') => Action::ToleranceDown,
        KeyCode::Char('s') => Action::Save,
        KeyCode::Char('o') => Action::ShowOutput,
        KeyCode::Char('?') => Action::Help,
        KeyCode::Char('q') => Action::Quit,
        _ => return None,
    })
}
