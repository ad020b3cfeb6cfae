//! Owns: the log pane: the most recent events and notes that fit, newest at the bottom, each
//! stamped with the time since the dashboard started and coloured by level.

use ratatui::layout::Rect;
use ratatui::style::{Color, Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::tui::app::{App, Level};
use crate::tui::draw::pane;

pub(super) fn draw(app: &App, frame: &mut Frame, area: Rect) {
    let block = pane(Span::raw(" Log ").bold());
    let rows = block.inner(area).height as usize;
    let lines: Vec<Line> = app
        .log
        .iter()
        .skip(app.log.len().saturating_sub(rows))
        .map(|l| {
            let t = (l.t - app.started).max(0.0) as u64;
            let style = match l.level {
                Level::Info => Style::new(),
                Level::Good => Style::new().fg(Color::Green),
                Level::Warn => Style::new().fg(Color::Yellow),
                Level::Error => Style::new().fg(Color::Red).bold(),
            };
            Line::from(vec![Span::raw(format!("{:02}:{:02} ", t / 60, t % 60)).fg(Color::DarkGray), Span::styled(l.text.as_str(), style)])
        })
        .collect();
    frame.render_widget(Paragraph::new(lines).block(block), area);
}
