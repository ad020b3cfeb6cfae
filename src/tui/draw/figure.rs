//! Owns: the stick figure of the selected key (braille `Canvas`): the pose as authored beside
//! the output's pose at the frame the key landed on, from the front and from the side, feet on
//! the blocking's floor line, so a floating, sinking or twisted result shows at a glance.
//!
//! Both poses are turned by the authored pose's heading, so "front" faces the viewer and a
//! twist of the output stays visible; each is centred on its own hip horizontally, and heights
//! are absolute (cm above the canonical origin, the floor drawn where the blocking stands).
//! Braille dots are about square (a cell is 2 x 4 dots, about 1 x 2 in size), so one scale, cm
//! per dot, is used on both axes.

use ratatui::layout::Rect;
use ratatui::style::{Color, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Context, Line as Segment};
use ratatui::widgets::Block;
use ratatui::Frame;

use crate::detail::KeyReport;
use crate::motion::kinematics::{mat_vec, Vec3};
use crate::motion::skeleton::{CANONICAL, NUM_JOINTS};
use crate::tui::clip::Clip;

const AUTHORED: (Color, Color) = (Color::Yellow, Color::LightYellow);
const DETAILED: (Color, Color) = (Color::Cyan, Color::LightCyan);
const FLOOR: Color = Color::DarkGray;

/// A pose as drawn: (screen x, height) per point, cm, for one view.
type Flat = Vec<(f64, f64)>;

pub(super) fn draw(clip: &Clip, key: &KeyReport, index: usize, frame: &mut Frame, area: Rect) {
    let title = Line::from(vec![
        Span::raw(format!("Key {} ", index + 1)).bold(),
        Span::raw(format!("authored f{}", key.authored_frame)).fg(AUTHORED.0),
        Span::raw(" → "),
        Span::raw(format!("detailed f{}", key.detailed_frame)).fg(DETAILED.0),
    ]);
    let block = Block::new().title(title);
    let inner = block.inner(area);
    frame.render_widget(block, area);
    if inner.width < 8 || inner.height < 3 {
        return;
    }
    let (authored, detailed) = (clip.authored_pose(key.authored_frame), clip.detailed_pose(key.detailed_frame));
    if authored.len() < NUM_JOINTS || detailed.len() < NUM_JOINTS {
        return;
    }
    let yaw = heading(clip, key.authored_frame);
    let views = [front(&authored, yaw), front(&detailed, yaw), side(&authored, yaw), side(&detailed, yaw)];
    let floor = clip.floor_cm;
    // One scale on both axes: the taller of the poses' height and the widest pose must fit.
    let all = || views.iter().flat_map(|v| v.iter());
    let low = all().map(|p| p.1).fold(floor, f64::min) - 8.0;
    let high = all().map(|p| p.1).fold(floor + 180.0, f64::max) + 8.0;
    let half_width = all().map(|p| p.0.abs()).fold(40.0, f64::max) + 6.0;
    let (dots_x, dots_y) = (2.0 * inner.width as f64, 4.0 * inner.height as f64);
    let cm_per_dot = ((high - low) / dots_y).max(2.0 * half_width / (dots_x / 4.0));
    let (width, height) = (dots_x * cm_per_dot, dots_y * cm_per_dot);
    let panel = width / 4.0;
    let canvas = Canvas::default().marker(Marker::Braille).x_bounds([0.0, width]).y_bounds([low, low + height]).paint(move |ctx| {
        for (i, view) in views.iter().enumerate() {
            let x0 = panel * i as f64;
            ctx.draw(&Segment::new(x0 + panel * 0.08, floor, x0 + panel * 0.92, floor, FLOOR));
            let colors = if i % 2 == 0 { AUTHORED } else { DETAILED };
            bones(ctx, view, x0 + panel / 2.0, colors);
        }
        ctx.print(0.0, low + height, Span::raw("front").fg(Color::DarkGray));
        ctx.print(2.0 * panel, low + height, Span::raw("side").fg(Color::DarkGray));
    });
    frame.render_widget(canvas, inner);
}

/// Draws the bones of one flat pose centred at `cx`; the left side of the body in the lighter colour.
fn bones(ctx: &mut Context, pose: &Flat, cx: f64, (right, left): (Color, Color)) {
    for (parent, child) in bone_list() {
        let (a, b) = (pose[parent], pose[child]);
        let is_left = CANONICAL[if child < NUM_JOINTS { child } else { parent }].name.starts_with('l');
        ctx.draw(&Segment::new(cx + a.0, a.1, cx + b.0, b.1, if is_left { left } else { right }));
    }
}

/// (from, to) point indices of every bone: parent -> joint, then joint -> its End Site (the End
/// Sites follow the 19 joints in `world_points`, in joint order).
fn bone_list() -> impl Iterator<Item = (usize, usize)> {
    let bones = CANONICAL.iter().enumerate().filter_map(|(i, c)| c.parent.map(|p| (p, i)));
    let ends = CANONICAL.iter().enumerate().filter(|(_, c)| c.end_site.is_some()).enumerate().map(|(k, (i, _))| (i, NUM_JOINTS + k));
    bones.chain(ends)
}

/// Heading of the hip at `frame` of the blocking: the yaw (radians about Y) of its forward +Z.
fn heading(clip: &Clip, frame: usize) -> f64 {
    let Some(rot) = clip.blocking.rot.get(frame.min(clip.blocking.len().saturating_sub(1))) else {
        return 0.0;
    };
    let f = mat_vec(&rot[0], [0.0, 0.0, 1.0]);
    if f[0].hypot(f[2]) < 1e-6 {
        0.0
    } else {
        f[0].atan2(f[2])
    }
}

/// Points relative to the hip, turned by -`yaw` about Y: (x, y, z) with the body facing +z.
fn turned(points: &[Vec3], yaw: f64) -> Vec<Vec3> {
    let hip = points[0];
    let (s, c) = (-yaw).sin_cos();
    points
        .iter()
        .map(|p| {
            let (x, z) = (p[0] - hip[0], p[2] - hip[2]);
            [x * c + z * s, p[1], -x * s + z * c]
        })
        .collect()
}

/// Seen from the front: the body's left (+x) on the viewer's right.
fn front(points: &[Vec3], yaw: f64) -> Flat {
    turned(points, yaw).iter().map(|p| (p[0], p[1])).collect()
}

/// Seen from the body's right side: facing right.
fn side(points: &[Vec3], yaw: f64) -> Flat {
    turned(points, yaw).iter().map(|p| (p[2], p[1])).collect()
}
