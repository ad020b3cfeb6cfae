//! Joint-position strip pictures (PNG): rows of stick figures at evenly spaced frames, for
//! looking at motion without a DCC tool (retargeting checks, prior samples, before/after).

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

use crate::motion::kinematics::Vec3;
use crate::motion::retarget::CanonicalMotion;
use crate::motion::skeleton;

/// One row of the strip: a skeleton's world joint positions over time (Y up).
pub struct Figure {
    pub label: String,
    pub parents: Vec<Option<usize>>,
    /// Per frame, one position per joint (any unit; each row is scaled to fit).
    pub frames: Vec<Vec<Vec3>>,
}

impl Figure {
    /// The canonical body of a motion.
    pub fn canonical(label: &str, motion: &CanonicalMotion) -> Figure {
        let parents = skeleton::parents().to_vec();
        let frames = (0..motion.len()).map(|f| motion.world(f).1.to_vec()).collect();
        Figure { label: label.to_string(), parents, frames }
    }
}

const CELL: u32 = 150;
const LABEL_H: u32 = 18;

/// Draws `rows` as a strip of `columns` evenly spaced frames each, viewed from the front-left.
pub fn strip_png(rows: &[Figure], columns: usize, path: &Path) -> Result<()> {
    let columns = columns.max(1);
    let width = CELL * columns as u32;
    let height = (CELL + LABEL_H) * rows.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    // Oblique view: 60 degrees off the front, so steps and kicks show (the canonical body faces +Z).
    let (s, c) = 60f64.to_radians().sin_cos();
    let project = |p: Vec3| (p[0] * c + p[2] * s, p[1]);
    for (r, fig) in rows.iter().enumerate() {
        let top = r as u32 * (CELL + LABEL_H);
        let _ = root.draw(&Text::new(fig.label.clone(), (4, top as i32 + 2), ("sans-serif", 14).into_font().color(&BLACK)));
        if fig.frames.is_empty() {
            continue;
        }
        // One scale per row from the tallest pose, so heights compare across frames.
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for pose in &fig.frames {
            for p in pose {
                lo = lo.min(p[1]);
                hi = hi.max(p[1]);
            }
        }
        let floor = lo.min(0.0);
        let span = (hi - floor).max(1e-6);
        let scale = (CELL as f64 - 16.0) / span;
        for col in 0..columns {
            let f = if columns == 1 { 0 } else { col * (fig.frames.len() - 1) / (columns - 1) };
            let pose = &fig.frames[f];
            let (cx, _) = project(pose[0]);
            let x0 = col as f64 * CELL as f64 + CELL as f64 / 2.0;
            let y0 = (top + LABEL_H + CELL) as f64 - 8.0;
            let to_px = |p: Vec3| {
                let (x, y) = project(p);
                ((x0 + (x - cx) * scale) as i32, (y0 - (y - floor) * scale) as i32)
            };
            let ground = [(col as i32 * CELL as i32 + 6, y0 as i32), ((col as i32 + 1) * CELL as i32 - 6, y0 as i32)];
            let _ = root.draw(&PathElement::new(ground.to_vec(), RGBColor(180, 180, 180)));
            for (j, parent) in fig.parents.iter().enumerate() {
                if let Some(p) = parent {
                    let colour = if j % 2 == 0 { RGBColor(30, 90, 200) } else { RGBColor(200, 60, 40) };
                    let _ = root.draw(&PathElement::new(vec![to_px(pose[*p]), to_px(pose[j])], colour.stroke_width(2)));
                }
            }
            let _ = root.draw(&Text::new(
                format!("{f}"),
                (col as i32 * CELL as i32 + 4, top as i32 + LABEL_H as i32),
                ("sans-serif", 11).into_font().color(&RGBColor(120, 120, 120)),
            ));
        }
    }
    root.present().map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}
