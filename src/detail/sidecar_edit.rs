//! Owns: edits of a user's sidecar `shot.toml` that keep its comments, order and layout
//! (toml_edit): a key's tolerance set from the dashboard ([`set_key_tolerance`]) and the
//! validated, atomic save of such edits beside the BVH ([`save_key_tolerances`]). The daemon
//! then sees the sidecar change and re-runs the shot, as after a save from the DCC.

use std::path::{Path, PathBuf};

use toml_edit::{ArrayOfTables, DocumentMut, InlineTable, Item, Table, Value};

use crate::detail::sidecar::{Sidecar, SidecarError};
use crate::motion::bvh::{Bvh, BvhError};

/// Why a sidecar edit was refused; nothing is written then.
#[derive(Debug, thiserror::Error)]
pub enum SidecarEditError {
    /// The text is not TOML (1-based line and column).
    #[error("{line}:{column}: {message}")]
    Syntax { line: usize, column: usize, message: String },
    /// `key` is something other than `[[key]]` tables (or an array of inline tables).
    #[error("`key` must be [[key]] tables, found {found}")]
    Shape { found: String },
    /// The tolerance is outside [0, 1] or not a number.
    #[error("key {frame}: tolerance must be in [0, 1], got {value}")]
    Tolerance { frame: usize, value: f32 },
    /// The sidecar exists but cannot be read.
    #[error("{}: cannot read sidecar: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// The BVH the sidecar is checked against cannot be read.
    #[error(transparent)]
    Bvh(#[from] BvhError),
    /// The sidecar (as it was, or as edited) does not validate; names the file and line.
    #[error(transparent)]
    Invalid(#[from] SidecarError),
    #[error("{}: {source:#}", path.display())]
    Write { path: PathBuf, source: anyhow::Error },
}

/// `text` with the `[[key]]` entry of `frame` given `tolerance = C` (C in [0, 1]): the entry's
/// value is replaced in place (its comment kept), or the entry gets the line, or a new
/// `[[key]] frame = F, tolerance = C` entry is added after the last one. Everything else in
/// the text is left byte for byte.
pub fn set_key_tolerance(text: &str, frame: usize, tolerance: f32) -> Result<String, SidecarEditError> {
    if !(tolerance.is_finite() && (0.0..=1.0).contains(&tolerance)) {
        return Err(SidecarEditError::Tolerance { frame, value: tolerance });
    }
    let mut doc: DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| syntax_error(text, &e))?;
    // The shortest decimal of the f32 (0.95, not 0.949999988079071).
    let c: f64 = tolerance.to_string().parse().unwrap_or(tolerance as f64);
    let frame_i = frame as i64;
    match doc.get_mut("key") {
        None => {
            let mut keys = ArrayOfTables::new();
            keys.push(new_key_table(frame_i, c));
            doc.insert("key", Item::ArrayOfTables(keys));
        }
        Some(Item::ArrayOfTables(keys)) => {
            let found = keys.iter().position(|t| t.get("frame").and_then(Item::as_integer) == Some(frame_i));
            match found {
                Some(i) => {
                    let t = keys.get_mut(i).expect("position is in range");
                    match t.get_mut("tolerance").and_then(Item::as_value_mut) {
                        Some(v) => replace_keeping_decor(v, c),
                        None => {
                            t.insert("tolerance", toml_edit::value(c));
                        }
                    }
                }
                None => keys.push(new_key_table(frame_i, c)),
            }
        }
        Some(Item::Value(Value::Array(keys))) if keys.iter().all(Value::is_inline_table) => {
            let found = keys
                .iter_mut()
                .filter_map(Value::as_inline_table_mut)
                .find(|t| t.get("frame").and_then(Value::as_integer) == Some(frame_i));
            match found {
                Some(t) => match t.get_mut("tolerance") {
                    Some(v) => replace_keeping_decor(v, c),
                    None => {
                        t.insert("tolerance", Value::from(c));
                    }
                },
                None => {
                    let mut t = InlineTable::new();
                    t.insert("frame", Value::from(frame_i));
                    t.insert("tolerance", Value::from(c));
                    keys.push(t);
                }
            }
        }
        Some(other) => return Err(SidecarEditError::Shape { found: other.type_name().to_string() }),
    }
    Ok(doc.to_string())
}

/// Applies `edits` (key frame, tolerance) to the sidecar beside `bvh` (created if there is
/// none), checks the result with [`Sidecar::parse`] against the BVH's joints and frames, and
/// writes it atomically. Returns the sidecar's path. A sidecar that was invalid before the edit
/// is refused with its own error, so the user fixes it in their editor first.
pub fn save_key_tolerances(bvh: &Path, edits: &[(usize, f32)]) -> Result<PathBuf, SidecarEditError> {
    let path = Sidecar::path_for(bvh);
    let clip = Bvh::load(bvh)?;
    let (names, frames) = (clip.joint_names(), clip.num_frames());
    let original = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(source) => return Err(SidecarEditError::Io { path, source }),
    };
    Sidecar::parse(&original, &path, &names, frames)?;
    let mut text = original;
    for &(frame, c) in edits {
        text = set_key_tolerance(&text, frame, c)?;
    }
    Sidecar::parse(&text, &path, &names, frames)?;
    crate::atomic::write(&path, text.as_bytes()).map_err(|source| SidecarEditError::Write { path: path.clone(), source })?;
    Ok(path)
}

fn new_key_table(frame: i64, tolerance: f64) -> Table {
    let mut t = Table::new();
    t.insert("frame", toml_edit::value(frame));
    t.insert("tolerance", toml_edit::value(tolerance));
    t
}

/// Sets `v` to `c`, keeping the whitespace and comment around the old value.
fn replace_keeping_decor(v: &mut Value, c: f64) {
    let decor = v.decor().clone();
    *v = Value::from(c);
    *v.decor_mut() = decor;
}

fn syntax_error(text: &str, e: &toml_edit::TomlError) -> SidecarEditError {
    let at = e.span().map_or(0, |s| s.start).min(text.len());
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    let message = e.message().to_string();
    SidecarEditError::Syntax { line, column, message }
}
