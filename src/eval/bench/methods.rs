//! The methods of Table 1 (Goel et al., sec. 4.2 "Baselines"). Owns: the table's model rows and
//! their labels ([`table_methods`]; first the row of `unblock detail`'s defaults,
//! [`defaults_label`]), and picking some of them by label or name ([`select_methods`]).
//! The interpolated keys a user compares against are in [`super::interpolate`].

use anyhow::{bail, Result};

use super::cases::KeyTolerance;
use crate::detail;
use crate::detail::sidecar::{DEFAULT_POSED_TOLERANCE, DEFAULT_UNPOSED_TOLERANCE};
use crate::model::refine::MethodParams;
use crate::motion::features::MODEL_FPS;

/// Soft-mask half width of the table's soft-mask rows: 0.5 s.
pub const SOFTMASK_WIDTH_FRAMES: f32 = 0.5 * MODEL_FPS as f32;

/// A method row: label, method and the keys' tolerances.
pub type BenchMethod = (String, MethodParams, KeyTolerance);

/// Label of the row that details as `unblock detail` does by default: refine with posed joints
/// at c = 0.85 and unposed ones at 0.3 (the paper's Table 1 uses one c on every joint).
pub fn defaults_label() -> String {
    format!("refine posed={DEFAULT_POSED_TOLERANCE} unposed={DEFAULT_UNPOSED_TOLERANCE}")
}

/// The rows of the paper's Table 1, labelled with [`detail::method_label`], after the row of
/// `unblock detail`'s defaults ([`defaults_label`]).
pub fn table_methods() -> Vec<BenchMethod> {
    let row = |m: MethodParams, c: Option<f32>| (detail::method_label(&m, c), m, KeyTolerance::from(c));
    vec![
        (defaults_label(), MethodParams::Refine { running: false }, KeyTolerance::DETAIL_DEFAULTS),
        row(MethodParams::Refine { running: false }, Some(0.85)),
        row(MethodParams::Refine { running: false }, Some(0.5)),
        row(MethodParams::NoTolerance, None),
        row(MethodParams::Blend, Some(0.85)),
        row(MethodParams::Blend, Some(0.5)),
        row(MethodParams::SoftMask { width_frames: SOFTMASK_WIDTH_FRAMES }, Some(0.85)),
        row(MethodParams::SoftMask { width_frames: SOFTMASK_WIDTH_FRAMES }, Some(0.5)),
        row(MethodParams::Guidance { w: 1.0 }, None),
        row(MethodParams::Guidance { w: 5.0 }, None),
        row(MethodParams::Inbetween, None),
    ]
}

/// The methods whose label or method name is in `filter` (case-insensitive, entries may also be
/// comma-separated lists; e.g. `refine c=0.5`, `softmask`, `no-tolerance`), in table order; all
/// of them for `None`. A refine row at tolerances the table does not hold (`refine c=0.95`,
/// `refine-running posed=0.9 unposed=1`) is added after the table's rows, once however often
/// it is asked for; refine entries are compared by their tolerances (`refine c=0.850` is the
/// table's `refine c=0.85`).
/// Unknown entries are an error listing the labels.
pub fn select_methods(all: Vec<BenchMethod>, filter: Option<&[String]>) -> Result<Vec<BenchMethod>> {
    let Some(filter) = filter else {
        return Ok(all);
    };
    let norm = |s: &str| s.trim().to_lowercase();
    let canonical = |w: String| refine_row(&w).map_or(w, |(label, _, _)| label);
    let wanted: Vec<String> = filter.iter().flat_map(|s| s.split(',')).map(norm).filter(|s| !s.is_empty()).map(canonical).collect();
    let mut extra: Vec<BenchMethod> = Vec::new();
    for w in &wanted {
        if all.iter().any(|(l, m, _)| norm(l) == *w || m.name() == w) || extra.iter().any(|(l, _, _)| l == w) {
            continue;
        }
        match refine_row(w).or_else(|| (w == PRIOR_LABEL).then(prior_row)) {
            Some(row) => extra.push(row),
            None => {
                let labels: Vec<&str> = all.iter().map(|(l, _, _)| l.as_str()).collect();
                bail!(
                    "no benchmark method {w:?}; choose from: {} (or a method name, or a refine row at other \
                     tolerances: \"refine c=C\", \"refine posed=P unposed=U\", \"refine-running ...\"; or \"prior\", U alone)",
                    labels.join(", ")
                );
            }
        }
    }
    let mut out: Vec<BenchMethod> = all.into_iter().filter(|(l, m, _)| wanted.iter().any(|w| norm(l) == *w || m.name() == w)).collect();
    out.extend(extra);
    if out.is_empty() {
        bail!("the method filter selects no method");
    }
    Ok(out)
}

/// The row of U's own samples, no keys at all: refinement can only be as real as U's proposals.
pub const PRIOR_LABEL: &str = "prior";

fn prior_row() -> BenchMethod {
    (PRIOR_LABEL.to_string(), MethodParams::Prior, KeyTolerance::Uniform(0.0))
}

/// The tolerance of the posed joints of a refine row, from its label; `None` for other rows.
pub fn posed_tolerance_of(label: &str) -> Option<f32> {
    match refine_row(label)?.2 {
        KeyTolerance::Uniform(c) => Some(c),
        KeyTolerance::PosedUnposed { posed, .. } => Some(posed),
    }
}

/// A refine row from its label, at any tolerances in [0, 1]: `refine[-running] c=C` or
/// `refine[-running] posed=P unposed=U`. `None` for anything else.
fn refine_row(label: &str) -> Option<BenchMethod> {
    let mut words = label.split_whitespace();
    let running = match words.next()? {
        "refine" => false,
        "refine-running" => true,
        _ => return None,
    };
    let value = |word: Option<&str>, key: &str| -> Option<f32> {
        let c: f32 = word?.strip_prefix(key)?.strip_prefix('=')?.parse().ok()?;
        (0.0..=1.0).contains(&c).then_some(c)
    };
    let method = MethodParams::Refine { running };
    let (first, second) = (words.next(), words.next());
    let row = match second {
        None => {
            let c = value(first, "c")?;
            (detail::method_label(&method, Some(c)), method, KeyTolerance::Uniform(c))
        }
        Some(_) => {
            let (posed, unposed) = (value(first, "posed")?, value(second, "unposed")?);
            let label = format!("{} posed={posed} unposed={unposed}", detail::method_label(&method, None));
            (label, method, KeyTolerance::PosedUnposed { posed, unposed })
        }
    };
    words.next().is_none().then_some(row)
}
