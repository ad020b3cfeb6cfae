//! Owns: the job list: one row per input file, newest activity first, with its state (a
//! progress gauge while running), method, time taken and age of its last change. Failed
//! rows are red.

use ratatui::layout::{Constraint, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Cell, Row, Table, TableState};
use ratatui::Frame;

use crate::tui::app::{activity, App, Focus};
use crate::tui::draw::{age, pane, state_look};
use crate::watch::{JobSnapshot, JobState};

/// Width of the progress bar in the time column.
const GAUGE: usize = 6;

pub(super) fn draw(app: &App, frame: &mut Frame, area: Rect) {
    let header =
        Row::new(["State", "File", "Method", "Time", "Changed"]).style(Style::new().fg(Color::DarkGray).add_modifier(Modifier::BOLD));
    let rows = app.jobs.iter().map(|j| row(app, j));
    let highlight = match app.focus() {
        Focus::Jobs => Style::new().add_modifier(Modifier::REVERSED),
        Focus::Keys => Style::new().add_modifier(Modifier::BOLD),
    };
    let widths = [Constraint::Length(12), Constraint::Fill(1), Constraint::Length(16), Constraint::Length(11), Constraint::Length(7)];
    let title = Line::from(vec![Span::raw(" Jobs ").bold(), Span::raw(format!("({}, newest first) ", app.jobs.len())).fg(Color::DarkGray)]);
    let table =
        Table::new(rows, widths).header(header).block(pane(title)).row_highlight_style(highlight).highlight_symbol("›").column_spacing(1);
    let mut state = TableState::default().with_selected(app.jobs.iter().position(|j| Some(j.id) == app.selected));
    frame.render_stateful_widget(table, area, &mut state);
}

fn row<'a>(app: &App, j: &'a JobSnapshot) -> Row<'a> {
    let (symbol, word, style) = state_look(j.state);
    // A method chosen for the next re-run shows instead, after an arrow.
    let method = match (app.rerun_method(j.id), &j.method_label, j.method) {
        (Some(next), _, _) => Line::from(format!("→ {next}")).fg(Color::Yellow),
        (None, Some(l), _) => Line::from(l.clone()),
        (None, None, Some(m)) => Line::from(m.to_string()),
        (None, None, None) => Line::from("–"),
    };
    let time = match (j.state, j.progress) {
        (JobState::Running, Some(p)) => Line::from(gauge(p.done, p.total)).fg(Color::Cyan),
        (JobState::Running, None) => Line::from("starting"),
        _ => Line::from(j.duration_s.map_or("–".to_string(), |s| format!("{s:.2} s"))),
    };
    let mut file = j.file.display().to_string();
    if !j.input_present {
        file.push_str(" (deleted)");
    }
    let row = Row::new([
        Cell::from(format!("{symbol} {word}")).style(style),
        Cell::from(file),
        Cell::from(method),
        Cell::from(time),
        Cell::from(Line::from(age(app.now - activity(j))).right_aligned()),
    ]);
    if j.state == JobState::Failed {
        row.style(Style::new().fg(Color::Red).add_modifier(Modifier::BOLD))
    } else {
        row
    }
}

/// "▰▰▰▱▱▱ 50%" of `done` steps out of `total`.
pub(crate) fn gauge(done: usize, total: usize) -> String {
    let r = if total == 0 { 0.0 } else { (done as f64 / total as f64).clamp(0.0, 1.0) };
    let full = (r * GAUGE as f64).round() as usize;
    format!("{}{} {:>3}%", "▰".repeat(full), "▱".repeat(GAUGE - full), (r * 100.0).round() as u32)
}
