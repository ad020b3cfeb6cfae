//! Owns: the joint-speed chart over the shot's timeline: the blocking (its keys interpolated)
//! against the detailed output, each key marked where it was authored (ticks along the
//! bottom) and where it landed (ticks along the top), the selected key's ticks longer.

use ratatui::layout::Rect;
use ratatui::style::{Color, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType};
use ratatui::Frame;

use crate::detail::Report;
use crate::tui::clip::Clip;

const BLOCKING: Color = Color::Yellow;
const DETAILED: Color = Color::Cyan;
const AUTHORED: Color = Color::LightYellow;
const LANDED: Color = Color::LightGreen;

pub(super) fn draw(clip: &Clip, report: &Report, selected: usize, frame: &mut Frame, area: Rect) {
    let points = |v: &[f64]| -> Vec<(f64, f64)> { v.iter().enumerate().map(|(f, s)| (f as f64, *s)).collect() };
    let (blocking, detailed) = (points(&clip.blocking_speed), points(&clip.detailed_speed));
    let frames = clip.blocking.len().max(clip.detailed.len()).max(2) - 1;
    let top = clip.blocking_speed.iter().chain(&clip.detailed_speed).copied().filter(|v| v.is_finite()).fold(0.0, f64::max).max(0.1) * 1.05;
    // Key ticks: authored from the bottom up, landed from the top down.
    let ticks: Vec<[(f64, f64); 2]> = report
        .keys
        .iter()
        .enumerate()
        .flat_map(|(i, k)| {
            let len = if i == selected { 0.45 } else { 0.2 } * top;
            [
                [(k.authored_frame as f64, 0.0), (k.authored_frame as f64, len)],
                [(k.detailed_frame as f64, top), (k.detailed_frame as f64, top - len)],
            ]
        })
        .collect();
    let line =
        |data, color| Dataset::default().marker(Marker::Braille).graph_type(GraphType::Line).style(Style::new().fg(color)).data(data);
    let mut sets = vec![line(&blocking, BLOCKING), line(&detailed, DETAILED)];
    sets.extend(ticks.iter().enumerate().map(|(i, t)| line(t.as_slice(), if i % 2 == 0 { AUTHORED } else { LANDED })));
    // The legend is the title: in full when it fits, else in short words.
    let (name, words) = if area.width >= 54 { ("Joint speed m/s ", ["blocking", "detailed"]) } else { ("Speed ", ["block", "detail"]) };
    let title = Line::from(vec![
        Span::raw(name).bold(),
        Span::raw(format!("━{} ", words[0])).fg(BLOCKING),
        Span::raw(format!("━{} ", words[1])).fg(DETAILED),
        Span::raw("╵authored ").fg(AUTHORED),
        Span::raw("╷landed").fg(LANDED),
    ]);
    let label = |s: String| Span::raw(s).fg(Color::DarkGray);
    let mut x_axis = Axis::default().bounds([0.0, frames as f64]);
    // A short chart keeps its rows for the curves (no frame axis).
    if area.height >= 7 {
        x_axis = x_axis.labels([label("0".into()), label(format!("frame {}", frames / 2)), label(format!("{frames}"))]);
    }
    let chart = Chart::new(sets)
        .block(Block::new().title(title))
        .x_axis(x_axis)
        .y_axis(Axis::default().bounds([0.0, top]).labels([label("0".into()), label(format!("{top:.1}"))]))
        .legend_position(None);
    frame.render_widget(chart, area);
}
