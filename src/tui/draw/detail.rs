//! Owns: the selected job's pane: for a failed job its error in full (file, line, message);
//! otherwise a gauge while it runs, the per-key retiming table (authored and detailed frame,
//! signed shift, tolerance with unsaved edits, key error), the clip's quality metrics beside
//! the real-mocap reference, the joint-speed [`chart`](super::chart) and the stick
//! [`figure`](super::figure) of the selected key.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Cell, Gauge, Paragraph, Row, Table, TableState, Wrap};
use ratatui::Frame;

use crate::detail::Report;
use crate::tui::app::{App, Focus};
use crate::tui::draw::{chart, figure, pane, state_look};
use crate::tui::reference::Reference;
use crate::watch::{JobSnapshot, JobState};

/// Width of the left column (keys and quality) when the pane is wide enough for both columns.
const LEFT: u16 = 41;

pub(super) fn draw(app: &App, frame: &mut Frame, area: Rect) {
    let Some(j) = app.selected_job() else {
        let text = format!("No blocking files in {} yet: save a .bvh there (a .toml sidecar beside it is optional).", app.dir.display());
        frame.render_widget(Paragraph::new(text).wrap(Wrap { trim: true }).block(pane(" Job ")), area);
        return;
    };
    let block = pane(title(app, j, area.width));
    let inner = block.inner(area);
    frame.render_widget(block, area);
    if j.state == JobState::Failed {
        return error_view(j, frame, inner);
    }
    let mut body = inner;
    if matches!(j.state, JobState::Running | JobState::Superseded | JobState::Queued) && body.height > 2 {
        let [g, rest] = Layout::vertical([Constraint::Length(1), Constraint::Min(0)]).areas(body);
        progress(j, frame, g);
        body = rest;
    }
    let Some(report) = &j.report else {
        let (_, word, _) = state_look(j.state);
        let text = format!("{word}: no output yet. It appears here when the run is done.");
        frame.render_widget(Paragraph::new(text).fg(Color::Gray), body);
        return;
    };
    let (left, right) = if body.width >= LEFT + 30 {
        let [l, r] = Layout::horizontal([Constraint::Length(LEFT), Constraint::Min(0)]).spacing(1).areas(body);
        (l, Some(r))
    } else {
        (body, None)
    };
    let [keys_area, quality_area] = Layout::vertical([Constraint::Min(3), Constraint::Length(4)]).areas(left);
    keys_table(app, j, report, frame, keys_area);
    quality(report, &Reference::bench(), frame, quality_area);
    let Some(right) = right else { return };
    let key = report.keys.get(app.selected_key());
    match app.clip() {
        Some(clip) => {
            let chart_h = (right.height * 2 / 5).max(5).min(right.height);
            let [c, f] = Layout::vertical([Constraint::Length(chart_h), Constraint::Min(0)]).areas(right);
            chart::draw(clip, report, app.selected_key(), frame, c);
            if let Some(key) = key {
                figure::draw(clip, key, app.selected_key(), frame, f);
            }
        }
        None => {
            let why = app.clip_error().unwrap_or("the output is not readable yet");
            let text = format!("Motion not shown: {why}");
            frame.render_widget(Paragraph::new(text).wrap(Wrap { trim: true }).fg(Color::Yellow), right);
        }
    }
}

/// The pane's title: file, state, method, time, clip length, and what is pending (the clip
/// length left out when it does not fit in `width`).
fn title<'a>(app: &App, j: &'a JobSnapshot, width: u16) -> Line<'a> {
    let (symbol, word, style) = state_look(j.state);
    let mut spans = vec![Span::raw(format!(" {} ", j.file.display())).bold(), Span::styled(format!("{symbol} {word}"), style)];
    if let Some(l) = j.method_label.as_deref().or(j.method.map(|m| m.name())) {
        spans.push(Span::raw(format!(" · {l}")));
    }
    if let Some(s) = j.duration_s {
        spans.push(Span::raw(format!(" · {s:.2} s")));
    }
    // The output's length (reports from before `--fps` have only the input's, the same).
    let length = j.report.as_ref().map(|r| {
        let (frames, fps) = if r.output_frames > 0 { (r.output_frames, r.output_fps) } else { (r.frames, r.fps) };
        Span::raw(format!(" · {frames} frames @ {fps} fps")).fg(Color::Gray)
    });
    let mut pending = Vec::new();
    if let Some(m) = app.rerun_method(j.id) {
        pending.push(Span::raw(format!(" · r runs {m}")).fg(Color::Yellow));
    }
    if let Some(e) = app.edits(j.id) {
        let n = e.len();
        pending.push(Span::raw(format!(" · {n} unsaved edit{}", if n == 1 { "" } else { "s" })).fg(Color::Yellow).bold());
    }
    pending.push(Span::raw(" "));
    let used: usize = spans.iter().chain(&pending).map(Span::width).sum();
    if let Some(length) = length.filter(|l| used + l.width() <= width as usize) {
        spans.push(length);
    }
    spans.extend(pending);
    Line::from(spans)
}

fn progress(j: &JobSnapshot, frame: &mut Frame, area: Rect) {
    let (ratio, label) = match (j.state, j.progress) {
        (JobState::Running, Some(p)) if p.total > 0 => (p.done as f64 / p.total as f64, format!("running: step {} of {}", p.done, p.total)),
        (JobState::Running, _) => (0.0, "running: starting".to_string()),
        (JobState::Superseded, _) => (0.0, "superseded: a newer save runs next".to_string()),
        _ => (0.0, "queued: waiting for a worker".to_string()),
    };
    let gauge = Gauge::default()
        .gauge_style(Style::new().fg(Color::Cyan).bg(Color::Black))
        .ratio(ratio.clamp(0.0, 1.0))
        .label(label)
        .use_unicode(true);
    frame.render_widget(gauge, area);
}

fn error_view(j: &JobSnapshot, frame: &mut Frame, area: Rect) {
    let Some(e) = &j.error else {
        frame.render_widget(Paragraph::new("failed (no error recorded)").fg(Color::Red), area);
        return;
    };
    let label = |s: &'static str| Span::raw(format!("{s:<9}")).fg(Color::DarkGray);
    let file = e.file.as_ref().map_or("–".to_string(), |f| f.display().to_string());
    let line = e.line.map_or("–".to_string(), |l| l.to_string());
    let mut lines = vec![
        Line::from(Span::raw("✗ This input cannot be detailed; fix it and save again.").fg(Color::Red).bold()),
        Line::default(),
        Line::from(vec![label("File"), Span::raw(file).bold()]),
        Line::from(vec![label("Line"), Span::raw(line).bold()]),
        Line::from(vec![label("Message"), Span::raw(e.message.clone()).fg(Color::Red)]),
        Line::default(),
        Line::from(vec![label("Also in"), Span::raw(j.error_path.display().to_string()).fg(Color::Gray)]),
    ];
    if j.report.is_some() {
        lines.push(Line::from(vec![label(""), Span::raw("the last good output stays in the output folder").fg(Color::Gray)]));
    }
    frame.render_widget(Paragraph::new(lines).wrap(Wrap { trim: false }), area);
}

fn keys_table(app: &App, j: &JobSnapshot, report: &Report, frame: &mut Frame, area: Rect) {
    let edits = app.edits(j.id);
    let header =
        Row::new(["Key", "Auth", "Det", "Shift", "Tol", "KE m"]).style(Style::new().fg(Color::DarkGray).add_modifier(Modifier::BOLD));
    let rows = report.keys.iter().enumerate().map(|(i, k)| {
        let shift = match k.shift_frames {
            0 => Span::raw("· 0").fg(Color::Gray),
            s if s > 0 => Span::raw(format!("→ +{s}")).fg(Color::Yellow),
            s => Span::raw(format!("← −{}", -s)).fg(Color::Yellow),
        };
        let tol = match edits.and_then(|e| e.get(&k.authored_frame)) {
            Some(c) => Span::raw(format!("{c:.2}*")).fg(Color::Yellow).bold(),
            None => Span::raw(format!("{:.2}", k.tolerance)),
        };
        Row::new([
            Cell::from(format!("{}", i + 1)),
            Cell::from(Line::from(format!("{}", k.authored_frame)).right_aligned()),
            Cell::from(Line::from(format!("{}", k.detailed_frame)).right_aligned()),
            Cell::from(shift),
            Cell::from(tol),
            Cell::from(Line::from(format!("{:.3}", k.key_error_m)).right_aligned()),
        ])
    });
    let highlight = match app.focus() {
        Focus::Keys => Style::new().add_modifier(Modifier::REVERSED),
        Focus::Jobs => Style::new().add_modifier(Modifier::BOLD),
    };
    let widths = [
        Constraint::Length(3),
        Constraint::Length(5),
        Constraint::Length(5),
        Constraint::Length(6),
        Constraint::Length(5),
        Constraint::Length(6),
    ];
    let title = Line::from(vec![
        Span::raw("Retiming ").bold(),
        Span::raw(format!("({} keys, {})", report.keys.len(), if report.keys_from.is_empty() { "keys" } else { &report.keys_from }))
            .fg(Color::DarkGray),
    ]);
    let table = Table::new(rows, widths)
        .header(header)
        .block(ratatui::widgets::Block::new().title(title))
        .row_highlight_style(highlight)
        .highlight_symbol("›");
    let mut state = TableState::default().with_selected(Some(app.selected_key()));
    frame.render_stateful_widget(table, area, &mut state);
}

fn quality(report: &Report, real: &Reference, frame: &mut Frame, area: Rect) {
    let n = report.keys.len();
    let ke = (n > 0).then(|| report.keys.iter().map(|k| k.key_error_m).sum::<f64>() / n as f64);
    let show = |v: Option<f64>, digits: usize| v.filter(|v| v.is_finite()).map_or("–".to_string(), |v| format!("{v:.digits$}"));
    let row = |name: &'static str, clip: Option<f64>, reference: Option<f64>, digits: usize, unit: &'static str| {
        Line::from(vec![
            Span::raw(format!("{name:<10}")),
            Span::raw(format!("{:>8}", show(clip, digits))).bold(),
            Span::raw(format!("{:>11}", show(reference, digits))).fg(Color::Gray),
            Span::raw(format!(" {unit}")).fg(Color::DarkGray),
        ])
    };
    let lines = vec![
        Line::from(vec![
            Span::raw("Quality   ").bold(),
            Span::raw("    clip").fg(Color::DarkGray),
            Span::raw(" real mocap").fg(Color::DarkGray),
        ]),
        row("FootSkate", Some(report.metrics.foot_skate), real.foot_skate, 3, ""),
        row("Jitter", Some(report.metrics.jitter), real.jitter, 1, "m/s³"),
        row("KE", ke, real.key_error_m, 3, "m"),
    ];
    frame.render_widget(Paragraph::new(lines), area);
}
