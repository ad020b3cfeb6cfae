//! Owns: drawing the dashboard from an [`App`], and nothing else: [`draw`] is a pure function of
//! the state, laid out as the title line, the job list ([`jobs`]), the selected job
//! ([`detail`], with its [`chart`] and stick [`figure`]), the [`log`], the help line, and the
//! help page over them. ratatui diffs each frame against the last, so only changed cells reach
//! the terminal (no clearing, no flicker).

mod chart;
mod detail;
mod figure;
mod jobs;
mod log;

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Row, Table};
use ratatui::Frame;

use crate::tui::app::{App, Focus};
use crate::tui::input::BINDINGS;
use crate::watch::JobState;

/// Draws the whole dashboard into `frame`.
pub fn draw(app: &App, frame: &mut Frame) {
    let area = frame.area();
    let jobs_h = match app.focus() {
        // An open job gives the detail the room: its own row stays in view.
        Focus::Keys => 3,
        Focus::Jobs => (app.jobs.len() as u16 + 2).clamp(4, (area.height * 3 / 10).max(4)),
    };
    let log_h = if area.height >= 30 { 6 } else { 4 };
    let [title, jobs_area, detail_area, log_area, help] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(jobs_h),
        Constraint::Min(0),
        Constraint::Length(log_h),
        Constraint::Length(1),
    ])
    .areas(area);
    title_line(app, frame, title);
    jobs::draw(app, frame, jobs_area);
    detail::draw(app, frame, detail_area);
    log::draw(app, frame, log_area);
    help_line(app, frame, help);
    if app.help {
        help_page(frame, area);
    }
}

/// A pane: a title in a rule along its top.
pub(crate) fn pane<'a>(title: impl Into<Line<'a>>) -> Block<'a> {
    Block::new().borders(Borders::TOP).border_style(Style::new().fg(Color::DarkGray)).title(title.into())
}

fn title_line(app: &App, frame: &mut Frame, area: Rect) {
    let count = |s: JobState| app.jobs.iter().filter(|j| j.state == s).count();
    let (running, failed) = (count(JobState::Running), count(JobState::Failed));
    let mut right = vec![Span::raw(format!("{} job{}", app.jobs.len(), if app.jobs.len() == 1 { "" } else { "s" }))];
    if running > 0 {
        right.push(Span::raw(format!(" · {running} running")).fg(Color::Cyan));
    }
    if failed > 0 {
        right.push(Span::raw(format!(" · {failed} failed")).fg(Color::Red).bold());
    }
    right.push(Span::raw(" "));
    let right = Line::from(right);
    let [left_area, right_area] = Layout::horizontal([Constraint::Min(0), Constraint::Length(right.width() as u16)]).areas(area);
    let left = Line::from(vec![
        Span::raw(" unblock watch ").bold().reversed(),
        Span::raw(format!(" {} -> {}", app.dir.display(), app.out.display())).fg(Color::Gray),
    ]);
    frame.render_widget(Paragraph::new(left), left_area);
    frame.render_widget(Paragraph::new(right), right_area);
}

fn help_line(app: &App, frame: &mut Frame, area: Rect) {
    let shown: &[&str] = match app.focus() {
        Focus::Jobs => &["↑↓/jk", "Enter", "r", "m", "o", "?", "q"],
        Focus::Keys => &["↑↓/jk", "+/-", "s", "Esc", "r", "m", "?", "q"],
    };
    let mut spans = vec![Span::raw(" ")];
    for b in BINDINGS.iter().filter(|b| shown.contains(&b.keys)) {
        let short = if b.keys == "↑↓/jk" && app.focus() == Focus::Keys { "key" } else { b.short };
        spans.push(Span::raw(b.keys).bold().fg(Color::Yellow));
        spans.push(Span::raw(format!(" {short}  ")).fg(Color::Gray));
    }
    frame.render_widget(Paragraph::new(Line::from(spans)), area);
}

fn help_page(frame: &mut Frame, area: Rect) {
    let w = area.width.saturating_sub(4).min(76);
    let h = (BINDINGS.len() as u16 + 4).min(area.height.saturating_sub(2));
    let popup = Rect { x: area.x + (area.width - w) / 2, y: area.y + (area.height - h) / 2, width: w, height: h };
    let rows = BINDINGS.iter().map(|b| Row::new([Span::raw(b.keys).bold().fg(Color::Yellow), Span::raw(b.what)]));
    let table = Table::new(rows, [Constraint::Length(8), Constraint::Fill(1)])
        .block(
            Block::bordered()
                .title(" Keys ")
                .title_bottom(Line::from(" any key closes ").right_aligned())
                .border_style(Style::new().fg(Color::Yellow)),
        )
        .style(Style::new().remove_modifier(Modifier::all()));
    frame.render_widget(Clear, popup);
    frame.render_widget(table, popup);
}

/// An age as drawn in the job list: "now", "12 s", "3 min", "2 h", "4 d".
pub(crate) fn age(seconds: f64) -> String {
    match seconds {
        s if !s.is_finite() => "–".to_string(),
        s if s < 1.0 => "now".to_string(),
        s if s < 60.0 => format!("{} s", s as u64),
        s if s < 3600.0 => format!("{} min", (s / 60.0) as u64),
        s if s < 86400.0 => format!("{} h", (s / 3600.0) as u64),
        s => format!("{} d", (s / 86400.0) as u64),
    }
}

/// The state's symbol, word and colour.
pub(crate) fn state_look(s: JobState) -> (&'static str, &'static str, Style) {
    match s {
        JobState::Queued => ("…", "queued", Style::new().fg(Color::Blue)),
        JobState::Running => ("▶", "running", Style::new().fg(Color::Cyan).bold()),
        JobState::Done => ("✓", "done", Style::new().fg(Color::Green)),
        JobState::Failed => ("✗", "failed", Style::new().fg(Color::Red).bold()),
        JobState::Superseded => ("↻", "superseded", Style::new().fg(Color::Yellow)),
        JobState::Unchanged => ("=", "unchanged", Style::new().fg(Color::Green).dim()),
        JobState::Cancelled => ("■", "cancelled", Style::new().fg(Color::DarkGray)),
    }
}
