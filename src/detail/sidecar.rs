//! The optional sidecar `shot.toml` beside a blocking file `shot.bvh` (schema 1).
//!
//! Every field is optional, and an empty file (or no file) gives the defaults.
//! Frame numbers are always 0-based frame indices of the BVH file at its own
//! frame rate. Joint names are the names of the joints in *your* BVH file.
//! A tolerance `C` in `[0, 1]` says how much of a key's authored pose survives
//! refinement for one joint: 1 keeps the pose exactly, 0 lets the model
//! replace it.
//!
//! ```toml
//! schema = 1                # optional; default 1; any other value is an error
//! keys = [0, 12, 30, 44]    # optional: the key frames (any order, no repeats, each
//!                           #   < the BVH's frame count); default: detected from the BVH
//! method = "refine"         # optional: refine | no-tolerance | blend | softmask |
//!                           #   guidance | inbetween; default "refine"
//! seed = 7                  # optional: random seed, an integer >= 0; default: none given
//! retime_ends = false       # optional: let the first and last keys move in time as inner
//!                           #   keys do; default false (the shot starts and ends on them)
//!
//! [tolerance]               # optional
//! posed = 0.85              # tolerance of joints posed in a key; default 0.85
//! unposed = 0.3             # tolerance of joints a key leaves unposed; default 0.3
//! [tolerance.joints]        # optional: per-joint tolerance for every key,
//! lThigh = 0.97             #   posed or not (overrides posed / unposed)
//!
//! [sampler]                 # optional
//! kind = "ddim"             # ddim | ddpm; default "ddim"
//! steps = 50                # denoising steps, >= 1; default 50 for ddim, 1000 for ddpm
//! refine_every = 5          # refine every this many steps, >= 1; default steps / 10
//!                           #   (at least 1): 5 for ddim, 100 for ddpm
//! guidance_weight = 1.0     # guidance strength for method = "guidance"; default 1.0
//! softmask_width = 0.5      # soft-mask width in seconds for method = "softmask",
//!                           #   >= 0; default 0.5
//! detail_gain = 1.0         # factor on the motion the model adds between the keys,
//!                           #   0 to 3 (1: as the model made it); default 1
//!
//! [[key]]                   # optional, repeatable: overrides for one key frame
//! frame = 12                # required: the key frame; must be one of `keys` when
//!                           #   `keys` is given; at most one [[key]] per frame
//! tolerance = 0.9           # optional: this key's tolerance for its posed joints
//! posed = ["hip", "lThigh"] # optional: joints to treat as posed in this key,
//!                           #   in addition to the ones detected from the BVH
//! [key.joints]              # optional: per-joint tolerance in this key only
//! lShin = 0.99              #   (posed or not)
//!
//! [rig]                     # optional: how your rig maps onto the canonical body
//! map = { "Bip01_Pelvis" = "hip" }  # your joint name -> canonical joint name;
//!                           #   each canonical name at most once (a [rig.map]
//!                           #   table works too, one entry per line)
//! up = "z"                  # optional: up axis, "y" | "z"; default: detected
//! unit = "m"                # optional: "mm" | "cm" | "m" | "in", or a number giving
//!                           #   centimetres per BVH unit (> 0); default: detected
//! bind_frame = 0            # optional: frame holding the T-pose / bind pose
//! position = "translation"  # optional: position channels are translations ("offset": added to OFFSET)
//! ```
//!
//! The tolerance of joint `j` in key `k` is the first of these that is given:
//! 1. `[key.joints]` entry for `j` in the `[[key]]` with `frame = k`;
//! 2. `[tolerance.joints]` entry for `j`;
//! 3. `tolerance` of the `[[key]]` with `frame = k`, if `j` is posed in key `k`;
//! 4. `tolerance.posed` if `j` is posed in key `k`, else `tolerance.unposed`.
//!
//! Unknown fields anywhere are errors, as are unknown joint names, tolerances
//! outside `[0, 1]` (or `nan`), frames past the end of the BVH, repeated key
//! frames and `steps` / `refine_every` of 0. Every error message starts with
//! `file:line:column:` of the offending item and names the key frame when
//! the item belongs to one.

use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use toml::Spanned;

use crate::model::key_shaping::is_allowed_detail_gain;

/// The only sidecar schema version this crate reads.
pub const SCHEMA_VERSION: u32 = 1;
/// Default tolerance of joints posed in a key (the paper's value).
pub const DEFAULT_POSED_TOLERANCE: f32 = 0.85;
/// Default tolerance of joints a key leaves unposed: they hold the rest pose the animator did
/// not touch, so the prior may replace most of it. Chosen on all 388 held-out bench windows
/// (README, Results): against 0.5 it is more real and smoother (FID 32.5 vs 34.7, Jitter 122
/// vs 128) and keeps the posed keys within the 8 cm target (7.9 cm); 0.2 misses it (8.2 cm).
pub const DEFAULT_UNPOSED_TOLERANCE: f32 = 0.3;
/// Default guidance weight for [`Method::Guidance`].
pub const DEFAULT_GUIDANCE_WEIGHT: f32 = 1.0;
/// Default soft-mask width in seconds for [`Method::SoftMask`].
pub const DEFAULT_SOFTMASK_WIDTH: f32 = 0.5;

pub use crate::model::method::{Method, SamplerKind, DEFAULT_DDIM_STEPS, DEFAULT_DDPM_STEPS};

/// Default refinement interval for a step count: a tenth of the steps, at least 1
/// (the paper refines every 100 of 1000 DDPM steps).
pub fn default_refine_every(steps: usize) -> usize {
    (steps / 10).max(1)
}

/// `[tolerance]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tolerance {
    /// Tolerance of joints posed in a key.
    pub posed: f32,
    /// Tolerance of joints a key leaves unposed.
    pub unposed: f32,
    /// Per-joint tolerance for every key (BVH joint name -> C).
    pub joints: BTreeMap<String, f32>,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance { posed: DEFAULT_POSED_TOLERANCE, unposed: DEFAULT_UNPOSED_TOLERANCE, joints: BTreeMap::new() }
    }
}

/// `[sampler]`, with defaults filled in.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampler {
    pub kind: SamplerKind,
    /// Denoising steps (>= 1).
    pub steps: usize,
    /// Refinement interval in steps (>= 1).
    pub refine_every: usize,
    /// Guidance strength for [`Method::Guidance`].
    pub guidance_weight: f32,
    /// Soft-mask width in seconds for [`Method::SoftMask`].
    pub softmask_width: f32,
    /// The detail gain ([`crate::model::key_shaping::DETAIL_GAIN`]).
    pub detail_gain: f32,
}

impl Default for Sampler {
    fn default() -> Self {
        Sampler {
            kind: SamplerKind::Ddim,
            steps: DEFAULT_DDIM_STEPS,
            refine_every: default_refine_every(DEFAULT_DDIM_STEPS),
            guidance_weight: DEFAULT_GUIDANCE_WEIGHT,
            softmask_width: DEFAULT_SOFTMASK_WIDTH,
            detail_gain: crate::model::key_shaping::DETAIL_GAIN,
        }
    }
}

/// One `[[key]]` table: overrides for one key frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct KeyOverride {
    /// The key frame (0-based BVH frame index).
    pub frame: usize,
    /// This key's tolerance for its posed joints.
    pub tolerance: Option<f32>,
    /// Extra joints to treat as posed in this key (no repeats, file order).
    pub posed: Vec<String>,
    /// Per-joint tolerance in this key (BVH joint name -> C).
    pub joints: BTreeMap<String, f32>,
}

/// Up axis override.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpAxis {
    Y,
    Z,
}

/// Length unit override for the BVH's offsets and root positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Unit {
    Millimetres,
    Centimetres,
    Metres,
    Inches,
    /// Centimetres per BVH unit.
    CentimetresPer(f64),
}

impl Unit {
    /// Centimetres per BVH unit.
    pub fn cm_per_unit(self) -> f64 {
        match self {
            Unit::Millimetres => 0.1,
            Unit::Centimetres => 1.0,
            Unit::Metres => 100.0,
            Unit::Inches => 2.54,
            Unit::CentimetresPer(c) => c,
        }
    }
}

/// `[rig]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rig {
    /// BVH joint name -> canonical joint name (canonical names are not checked here).
    pub map: BTreeMap<String, String>,
    pub up: Option<UpAxis>,
    pub unit: Option<Unit>,
    /// Frame holding the T-pose / bind pose.
    pub bind_frame: Option<usize>,
    /// How the BVH's position channels are meant (default: detected per file).
    pub position: Option<crate::motion::bvh::PositionReading>,
}

/// A parsed, validated sidecar with every default filled in.
#[derive(Debug, Clone, PartialEq)]
pub struct Sidecar {
    /// The file it was read from (empty for [`Sidecar::default`]).
    pub origin: PathBuf,
    /// Schema version (always [`SCHEMA_VERSION`]).
    pub schema: u32,
    /// Explicit key frames, sorted ascending without repeats; `None`: detect from the BVH.
    pub keys: Option<Vec<usize>>,
    pub method: Method,
    pub seed: Option<u64>,
    /// Retime the first and last keys too (default: they stay on their frames).
    pub retime_ends: bool,
    pub tolerance: Tolerance,
    pub sampler: Sampler,
    /// `[[key]]` tables, sorted by frame, at most one per frame.
    pub key_overrides: Vec<KeyOverride>,
    pub rig: Rig,
    /// Source positions for errors the caller raises later.
    locations: Locations,
}

#[derive(Debug, Clone, PartialEq, Default)]
struct Locations {
    /// `[[key]]` frame -> position of its `frame` value.
    key_overrides: BTreeMap<usize, Pos>,
    /// `[rig].map` user name -> position of its canonical name.
    rig_map: BTreeMap<String, Pos>,
}

/// A 1-based line and column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Pos {
    line: usize,
    column: usize,
}

impl Default for Sidecar {
    fn default() -> Self {
        Sidecar {
            origin: PathBuf::new(),
            schema: SCHEMA_VERSION,
            keys: None,
            method: Method::default(),
            seed: None,
            retime_ends: false,
            tolerance: Tolerance::default(),
            sampler: Sampler::default(),
            key_overrides: Vec::new(),
            rig: Rig::default(),
            locations: Locations::default(),
        }
    }
}

/// Why a sidecar could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SidecarError {
    /// The file could not be read.
    #[error("{}: cannot read sidecar: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax error, unknown field, or a value of the wrong type.
    #[error("{}:{line}:{column}: {message}", .path.display())]
    Toml { path: PathBuf, line: usize, column: usize, message: String },
    /// Well-formed TOML whose values are not acceptable.
    #[error("{}:{line}:{column}: {kind}", .path.display())]
    Invalid { path: PathBuf, line: usize, column: usize, kind: InvalidKind },
}

impl SidecarError {
    /// The sidecar file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            SidecarError::Io { path, .. } | SidecarError::Toml { path, .. } | SidecarError::Invalid { path, .. } => path,
        }
    }

    /// 1-based line of the offending item (none for I/O errors).
    pub fn line(&self) -> Option<usize> {
        match self {
            SidecarError::Io { .. } => None,
            SidecarError::Toml { line, .. } | SidecarError::Invalid { line, .. } => Some(*line),
        }
    }

    /// The key frame the error belongs to, if any.
    pub fn key_frame(&self) -> Option<usize> {
        match self {
            SidecarError::Invalid { kind, .. } => kind.key_frame(),
            _ => None,
        }
    }
}

/// What is wrong with a well-formed sidecar.
#[derive(Debug, Clone, PartialEq)]
pub enum InvalidKind {
    /// `schema` is not [`SCHEMA_VERSION`].
    Schema { found: String },
    /// A joint name that is not in the BVH.
    UnknownJoint {
        joint: String,
        key_frame: Option<usize>,
        /// A close valid name, if any.
        suggestion: Option<String>,
        /// A few valid names.
        valid: Vec<String>,
        /// Total number of valid names.
        valid_count: usize,
    },
    /// A tolerance outside `[0, 1]` or NaN.
    ToleranceRange { field: String, value: f64, key_frame: Option<usize> },
    /// A frame that is negative (`frame` holds the value as written).
    NegativeFrame { field: String, frame: i64 },
    /// A frame at or past the end of the BVH.
    FramePastEnd { field: String, frame: usize, num_frames: usize },
    /// `keys` names a frame twice.
    DuplicateKey { frame: usize, first_line: usize },
    /// `keys = []`.
    EmptyKeys,
    /// Two `[[key]]` tables for the same frame.
    DuplicateKeyOverride { frame: usize, first_line: usize },
    /// A `[[key]]` frame that is not in `keys`.
    KeyOverrideNotInKeys { frame: usize },
    /// A `[[key]]` frame that is not among the keys detected from the BVH.
    KeyOverrideNotDetected { frame: usize, detected: Vec<usize> },
    /// Unknown `method`.
    UnknownMethod { found: String },
    /// Unknown `[sampler].kind`.
    UnknownSamplerKind { found: String },
    /// An integer that must be at least 1 (`steps`, `refine_every`).
    NotPositive { field: String, value: i64 },
    /// A negative `seed`.
    NegativeSeed { value: i64 },
    /// A number that must be finite (and maybe non-negative) is not.
    BadNumber { field: String, value: f64, requirement: &'static str },
    /// `[rig].up` is not "y" or "z".
    BadUp { found: String },
    /// `[rig].position` is not "translation" or "offset".
    BadPosition { found: String },
    /// `[rig].unit` is not a known unit name or a positive number.
    BadUnit { found: String },
    /// Two `[rig].map` entries map onto the same canonical name.
    DuplicateRigTarget { canonical: String, first_user: String, first_line: usize },
    /// A problem with a `[rig].map` entry found by the caller (e.g. unknown canonical name).
    RigMap { user: String, message: String },
}

impl InvalidKind {
    /// The key frame this problem belongs to, if any.
    pub fn key_frame(&self) -> Option<usize> {
        match self {
            InvalidKind::UnknownJoint { key_frame, .. } | InvalidKind::ToleranceRange { key_frame, .. } => *key_frame,
            InvalidKind::FramePastEnd { field, frame, .. } if field != "[rig].bind_frame" => Some(*frame),
            InvalidKind::DuplicateKey { frame, .. }
            | InvalidKind::DuplicateKeyOverride { frame, .. }
            | InvalidKind::KeyOverrideNotInKeys { frame }
            | InvalidKind::KeyOverrideNotDetected { frame, .. } => Some(*frame),
            _ => None,
        }
    }
}

fn in_key(key_frame: Option<usize>) -> String {
    match key_frame {
        Some(k) => format!(" (key frame {k})"),
        None => String::new(),
    }
}

impl fmt::Display for InvalidKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InvalidKind::Schema { found } => write!(
                f,
                "unsupported sidecar schema {found}; this version of unblock reads schema = {SCHEMA_VERSION}"
            ),
            InvalidKind::UnknownJoint { joint, key_frame, suggestion, valid, valid_count } => {
                write!(f, "unknown joint `{joint}`{}", in_key(*key_frame))?;
                if let Some(s) = suggestion {
                    write!(f, "; did you mean `{s}`?")?;
                }
                if valid.is_empty() {
                    write!(f, " (the BVH has no joints)")
                } else {
                    write!(f, " The BVH's joints include {}", names(valid.iter().map(|s| s.as_str())))?;
                    if *valid_count > valid.len() {
                        write!(f, " (and {} more)", valid_count - valid.len())?;
                    }
                    Ok(())
                }
            }
            InvalidKind::ToleranceRange { field, value, key_frame } => write!(
                f,
                "{field} = {value}{} must be a tolerance in [0, 1]",
                in_key(*key_frame)
            ),
            InvalidKind::NegativeFrame { field, frame } => {
                write!(f, "{field}: frame {frame} is negative; frames are 0-based BVH frame indices")
            }
            InvalidKind::FramePastEnd { field, frame, num_frames } => write!(
                f,
                "{field}: {}frame {frame} is past the end of the BVH, which has {num_frames} frames (0..={})",
                if field == "[rig].bind_frame" { "" } else { "key " },
                num_frames.saturating_sub(1)
            ),
            InvalidKind::DuplicateKey { frame, first_line } => {
                write!(f, "key frame {frame} appears twice in `keys` (first on line {first_line})")
            }
            InvalidKind::EmptyKeys => {
                write!(f, "`keys` is empty; leave it out to detect the key frames from the BVH")
            }
            InvalidKind::DuplicateKeyOverride { frame, first_line } => write!(
                f,
                "second [[key]] for key frame {frame} (the first starts on line {first_line}); merge them"
            ),
            InvalidKind::KeyOverrideNotInKeys { frame } => {
                write!(f, "[[key]] frame {frame} is not one of the frames listed in `keys`")
            }
            InvalidKind::KeyOverrideNotDetected { frame, detected } => {
                let shown: Vec<String> = detected.iter().take(12).map(|k| k.to_string()).collect();
                write!(
                    f,
                    "[[key]] frame {frame} is not a key frame of the BVH (detected keys: {}{})",
                    shown.join(", "),
                    if detected.len() > shown.len() { ", ..." } else { "" }
                )
            }
            InvalidKind::UnknownMethod { found } => {
                // Reuse the FromStr message.
                let msg = Method::from_str(found).err().unwrap_or_default();
                f.write_str(&msg)
            }
            InvalidKind::UnknownSamplerKind { found } => {
                let msg = SamplerKind::from_str(found).err().unwrap_or_default();
                f.write_str(&msg)
            }
            InvalidKind::NotPositive { field, value } => {
                write!(f, "{field} = {value} must be at least 1")
            }
            InvalidKind::NegativeSeed { value } => {
                write!(f, "seed = {value} must be a non-negative integer")
            }
            InvalidKind::BadNumber { field, value, requirement } => {
                write!(f, "{field} = {value} must be {requirement}")
            }
            InvalidKind::BadUp { found } => {
                write!(f, "[rig].up = {found} must be \"y\" or \"z\"")
            }
            InvalidKind::BadPosition { found } => write!(
                f,
                "[rig].position = {found} must be \"translation\" (a position channel is the joint's translation, as Blender reads it) or \"offset\" (it is added to OFFSET, as three.js reads it)"
            ),
            InvalidKind::BadUnit { found } => write!(
                f,
                "[rig].unit = {found} must be \"mm\", \"cm\", \"m\", \"in\" or a positive number of centimetres per unit"
            ),
            InvalidKind::DuplicateRigTarget { canonical, first_user, first_line } => write!(
                f,
                "[rig].map maps two joints onto canonical `{canonical}` (`{first_user}` on line {first_line} too)"
            ),
            InvalidKind::RigMap { user, message } => write!(f, "[rig].map entry `{user}`: {message}"),
        }
    }
}

fn names<'a>(it: impl Iterator<Item = &'a str>) -> String {
    it.map(|s| format!("`{s}`")).collect::<Vec<_>>().join(", ")
}

// ---------------------------------------------------------------------------
// Raw (as written) form.

#[derive(Deserialize)]
struct RawSchemaOnly {
    schema: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSidecar {
    #[allow(dead_code)]
    schema: Option<toml::Value>,
    keys: Option<Spanned<Vec<Spanned<i64>>>>,
    method: Option<Spanned<String>>,
    seed: Option<Spanned<i64>>,
    retime_ends: Option<bool>,
    tolerance: Option<RawTolerance>,
    sampler: Option<RawSampler>,
    #[serde(default)]
    key: Vec<RawKey>,
    rig: Option<RawRig>,
}

type RawJointMap = BTreeMap<Spanned<String>, Spanned<f64>>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTolerance {
    posed: Option<Spanned<f64>>,
    unposed: Option<Spanned<f64>>,
    joints: Option<RawJointMap>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSampler {
    kind: Option<Spanned<String>>,
    steps: Option<Spanned<i64>>,
    refine_every: Option<Spanned<i64>>,
    guidance_weight: Option<Spanned<f64>>,
    softmask_width: Option<Spanned<f64>>,
    detail_gain: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawKey {
    frame: Spanned<i64>,
    tolerance: Option<Spanned<f64>>,
    posed: Option<Vec<Spanned<String>>>,
    joints: Option<RawJointMap>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    map: Option<BTreeMap<Spanned<String>, Spanned<String>>>,
    up: Option<Spanned<String>>,
    unit: Option<Spanned<toml::Value>>,
    bind_frame: Option<Spanned<i64>>,
    position: Option<Spanned<String>>,
}

// ---------------------------------------------------------------------------
// Validation.

struct Ctx<'a> {
    text: &'a str,
    origin: &'a Path,
    joint_names: &'a [String],
    num_frames: usize,
}

impl Ctx<'_> {
    fn pos(&self, span: &Range<usize>) -> Pos {
        offset_to_pos(self.text, span.start)
    }

    fn err(&self, span: &Range<usize>, kind: InvalidKind) -> SidecarError {
        let p = self.pos(span);
        SidecarError::Invalid { path: self.origin.to_path_buf(), line: p.line, column: p.column, kind }
    }

    fn toml_err(&self, e: toml::de::Error) -> SidecarError {
        let p = e.span().map(|s| offset_to_pos(self.text, s.start)).unwrap_or(Pos { line: 1, column: 1 });
        let message = e
            .message()
            .trim_end()
            .replace('\n', "; ")
            .replace("expected i64", "expected an integer")
            .replace("expected f64", "expected a number");
        SidecarError::Toml {
            path: self.origin.to_path_buf(),
            line: p.line,
            column: p.column,
            // toml says nothing for some syntax errors (`bind_frame =` at the end of a file).
            message: if message.is_empty() { "invalid TOML here (a value missing after '='?)".to_string() } else { message },
        }
    }

    fn joint(&self, name: &Spanned<String>, key_frame: Option<usize>) -> Result<String, SidecarError> {
        let n = name.get_ref();
        if self.joint_names.iter().any(|j| j == n) {
            return Ok(n.clone());
        }
        let suggestion = suggest(n, self.joint_names);
        let valid: Vec<String> = self.joint_names.iter().take(8).cloned().collect();
        Err(self.err(
            &name.span(),
            InvalidKind::UnknownJoint { joint: n.clone(), key_frame, suggestion, valid, valid_count: self.joint_names.len() },
        ))
    }

    fn tol(&self, v: &Spanned<f64>, field: String, key_frame: Option<usize>) -> Result<f32, SidecarError> {
        let x = *v.get_ref();
        if (0.0..=1.0).contains(&x) {
            Ok(x as f32)
        } else {
            Err(self.err(&v.span(), InvalidKind::ToleranceRange { field, value: x, key_frame }))
        }
    }

    fn joint_map(&self, raw: Option<RawJointMap>, table: &str, key_frame: Option<usize>) -> Result<BTreeMap<String, f32>, SidecarError> {
        let mut out = BTreeMap::new();
        let mut entries: Vec<_> = raw.unwrap_or_default().into_iter().collect();
        entries.sort_by_key(|(k, _)| k.span().start);
        for (name, value) in entries {
            let j = self.joint(&name, key_frame)?;
            let c = self.tol(&value, format!("{table}.{j}"), key_frame)?;
            out.insert(j, c);
        }
        Ok(out)
    }

    fn frame(&self, v: &Spanned<i64>, field: &str) -> Result<usize, SidecarError> {
        let f = *v.get_ref();
        if f < 0 {
            return Err(self.err(&v.span(), InvalidKind::NegativeFrame { field: field.into(), frame: f }));
        }
        let f = f as usize;
        if f >= self.num_frames {
            return Err(self.err(&v.span(), InvalidKind::FramePastEnd { field: field.into(), frame: f, num_frames: self.num_frames }));
        }
        Ok(f)
    }

    fn positive(&self, v: &Spanned<i64>, field: &str) -> Result<usize, SidecarError> {
        let x = *v.get_ref();
        if x < 1 {
            Err(self.err(&v.span(), InvalidKind::NotPositive { field: field.into(), value: x }))
        } else {
            Ok(x as usize)
        }
    }
}

fn offset_to_pos(text: &str, offset: usize) -> Pos {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
    let column = before[line_start..].chars().count() + 1;
    Pos { line, column }
}

/// A valid name close to `name`: same name ignoring case/underscores, or within edit distance 2.
fn suggest(name: &str, valid: &[String]) -> Option<String> {
    let norm = |s: &str| s.to_lowercase().replace(['_', '-', ' ', ':'], "");
    let n = norm(name);
    if let Some(v) = valid.iter().find(|v| norm(v) == n) {
        return Some(v.clone());
    }
    valid.iter().map(|v| (levenshtein(&n, &norm(v)), v)).filter(|(d, _)| *d <= 2).min_by_key(|(d, _)| *d).map(|(_, v)| v.clone())
}

fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != *cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("{s:?}"),
        other => other.to_string(),
    }
}

impl Sidecar {
    /// Reads `path` (a TOML file). `joint_names`: valid joint names of the BVH (for
    /// `[tolerance.joints]`, `[[key]].joints`, `[[key]].posed` and `[rig].map` keys);
    /// `num_frames`: frames in the BVH (frames past the end are errors). Canonical names
    /// for `[rig].map` values are checked by the caller later (see [`Sidecar::rig_map_error`]).
    pub fn load(path: &Path, joint_names: &[String], num_frames: usize) -> Result<Sidecar, SidecarError> {
        let bytes = std::fs::read(path).map_err(|source| SidecarError::Io { path: path.to_path_buf(), source })?;
        Self::parse_bytes(&bytes, path, joint_names, num_frames)
    }

    /// Parses the bytes of a sidecar: UTF-8, with or without a byte-order mark. UTF-16 (what
    /// Notepad saves as "Unicode") and other encodings are refused with a hint.
    pub fn parse_bytes(bytes: &[u8], origin: &Path, joint_names: &[String], num_frames: usize) -> Result<Sidecar, SidecarError> {
        let not_text = |message: String| SidecarError::Toml { path: origin.to_path_buf(), line: 1, column: 1, message };
        if bytes.starts_with(&[0xFF, 0xFE]) || bytes.starts_with(&[0xFE, 0xFF]) {
            return Err(not_text("the file is UTF-16 text (Notepad's \"Unicode\"); save it as UTF-8".into()));
        }
        let bytes = bytes.strip_prefix(&[0xEF, 0xBB, 0xBF]).unwrap_or(bytes);
        let text = std::str::from_utf8(bytes).map_err(|e| {
            let line = bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
            SidecarError::Toml {
                path: origin.to_path_buf(),
                line,
                column: 1,
                message: format!("not UTF-8 text (byte {}); save the file as UTF-8", e.valid_up_to()),
            }
        })?;
        Self::parse(text, origin, joint_names, num_frames)
    }

    /// Parses sidecar `text`; `origin` is the file name used in error messages.
    pub fn parse(text: &str, origin: &Path, joint_names: &[String], num_frames: usize) -> Result<Sidecar, SidecarError> {
        let cx = Ctx { text, origin, joint_names, num_frames };

        // Pass 1: syntax and schema version, before unknown fields (which a newer
        // schema would have) can give a less helpful error.
        let head: RawSchemaOnly = toml::from_str(text).map_err(|e| cx.toml_err(e))?;
        if let Some(s) = &head.schema {
            if s.get_ref().as_integer() != Some(SCHEMA_VERSION as i64) {
                return Err(cx.err(&s.span(), InvalidKind::Schema { found: value_text(s.get_ref()) }));
            }
        }

        // Pass 2: the full schema.
        let raw: RawSidecar = toml::from_str(text).map_err(|e| cx.toml_err(e))?;
        let mut out = Sidecar { origin: origin.to_path_buf(), ..Sidecar::default() };

        // keys
        let mut key_lines: BTreeMap<usize, usize> = BTreeMap::new();
        if let Some(keys) = &raw.keys {
            if keys.get_ref().is_empty() {
                return Err(cx.err(&keys.span(), InvalidKind::EmptyKeys));
            }
            for k in keys.get_ref() {
                let f = cx.frame(k, "keys")?;
                let line = cx.pos(&k.span()).line;
                if let Some(first_line) = key_lines.get(&f) {
                    return Err(cx.err(&k.span(), InvalidKind::DuplicateKey { frame: f, first_line: *first_line }));
                }
                key_lines.insert(f, line);
            }
            out.keys = Some(key_lines.keys().copied().collect());
        }

        // method, seed
        if let Some(m) = &raw.method {
            out.method =
                Method::from_str(m.get_ref()).map_err(|_| cx.err(&m.span(), InvalidKind::UnknownMethod { found: m.get_ref().clone() }))?;
        }
        if let Some(s) = &raw.seed {
            let v = *s.get_ref();
            if v < 0 {
                return Err(cx.err(&s.span(), InvalidKind::NegativeSeed { value: v }));
            }
            out.seed = Some(v as u64);
        }
        out.retime_ends = raw.retime_ends.unwrap_or(false);

        // [tolerance]
        if let Some(t) = raw.tolerance {
            if let Some(p) = &t.posed {
                out.tolerance.posed = cx.tol(p, "[tolerance].posed".into(), None)?;
            }
            if let Some(u) = &t.unposed {
                out.tolerance.unposed = cx.tol(u, "[tolerance].unposed".into(), None)?;
            }
            out.tolerance.joints = cx.joint_map(t.joints, "[tolerance.joints]", None)?;
        }

        // [sampler]
        if let Some(s) = raw.sampler {
            if let Some(k) = &s.kind {
                out.sampler.kind = SamplerKind::from_str(k.get_ref())
                    .map_err(|_| cx.err(&k.span(), InvalidKind::UnknownSamplerKind { found: k.get_ref().clone() }))?;
            }
            out.sampler.steps = match &s.steps {
                Some(v) => cx.positive(v, "[sampler].steps")?,
                None => out.sampler.kind.default_steps(),
            };
            out.sampler.refine_every = match &s.refine_every {
                Some(v) => cx.positive(v, "[sampler].refine_every")?,
                None => default_refine_every(out.sampler.steps),
            };
            if let Some(g) = &s.guidance_weight {
                let x = *g.get_ref();
                if !x.is_finite() {
                    return Err(cx.err(
                        &g.span(),
                        InvalidKind::BadNumber { field: "[sampler].guidance_weight".into(), value: x, requirement: "a finite number" },
                    ));
                }
                out.sampler.guidance_weight = x as f32;
            }
            if let Some(w) = &s.softmask_width {
                let x = *w.get_ref();
                if !(x.is_finite() && x >= 0.0) {
                    return Err(cx.err(
                        &w.span(),
                        InvalidKind::BadNumber {
                            field: "[sampler].softmask_width".into(),
                            value: x,
                            requirement: "a finite number of seconds >= 0",
                        },
                    ));
                }
                out.sampler.softmask_width = x as f32;
            }
            if let Some(g) = &s.detail_gain {
                let x = *g.get_ref();
                if !is_allowed_detail_gain(x) {
                    return Err(cx.err(
                        &g.span(),
                        InvalidKind::BadNumber { field: "[sampler].detail_gain".into(), value: x, requirement: "a number from 0 to 3" },
                    ));
                }
                out.sampler.detail_gain = x as f32;
            }
        }

        // [[key]]
        let mut overrides: BTreeMap<usize, KeyOverride> = BTreeMap::new();
        for k in raw.key {
            let frame = cx.frame(&k.frame, "[[key]].frame")?;
            let pos = cx.pos(&k.frame.span());
            if let Some(first) = out.locations.key_overrides.get(&frame) {
                return Err(cx.err(&k.frame.span(), InvalidKind::DuplicateKeyOverride { frame, first_line: first.line }));
            }
            if out.keys.is_some() && !key_lines.contains_key(&frame) {
                return Err(cx.err(&k.frame.span(), InvalidKind::KeyOverrideNotInKeys { frame }));
            }
            let tolerance = match &k.tolerance {
                Some(t) => Some(cx.tol(t, "[[key]].tolerance".into(), Some(frame))?),
                None => None,
            };
            let mut posed: Vec<String> = Vec::new();
            for p in k.posed.iter().flatten() {
                let j = cx.joint(p, Some(frame))?;
                if !posed.contains(&j) {
                    posed.push(j);
                }
            }
            let joints = cx.joint_map(k.joints, "[key.joints]", Some(frame))?;
            out.locations.key_overrides.insert(frame, pos);
            overrides.insert(frame, KeyOverride { frame, tolerance, posed, joints });
        }
        out.key_overrides = overrides.into_values().collect();

        // [rig]
        if let Some(r) = raw.rig {
            let mut entries: Vec<_> = r.map.unwrap_or_default().into_iter().collect();
            entries.sort_by_key(|(k, _)| k.span().start);
            let mut targets: BTreeMap<String, (String, usize)> = BTreeMap::new();
            for (user, canonical) in entries {
                let u = cx.joint(&user, None)?;
                let c = canonical.get_ref().clone();
                let pos = cx.pos(&canonical.span());
                if let Some((first_user, first_line)) = targets.get(&c) {
                    return Err(cx.err(
                        &canonical.span(),
                        InvalidKind::DuplicateRigTarget { canonical: c, first_user: first_user.clone(), first_line: *first_line },
                    ));
                }
                targets.insert(c.clone(), (u.clone(), pos.line));
                out.locations.rig_map.insert(u.clone(), pos);
                out.rig.map.insert(u, c);
            }
            if let Some(up) = &r.up {
                out.rig.up = Some(match up.get_ref().as_str() {
                    "y" | "Y" => UpAxis::Y,
                    "z" | "Z" => UpAxis::Z,
                    other => return Err(cx.err(&up.span(), InvalidKind::BadUp { found: format!("{other:?}") })),
                });
            }
            if let Some(unit) = &r.unit {
                let bad = || cx.err(&unit.span(), InvalidKind::BadUnit { found: value_text(unit.get_ref()) });
                out.rig.unit = Some(match unit.get_ref() {
                    toml::Value::String(s) => match s.as_str() {
                        "mm" => Unit::Millimetres,
                        "cm" => Unit::Centimetres,
                        "m" => Unit::Metres,
                        "in" => Unit::Inches,
                        _ => return Err(bad()),
                    },
                    toml::Value::Integer(i) if *i > 0 => Unit::CentimetresPer(*i as f64),
                    toml::Value::Float(x) if x.is_finite() && *x > 0.0 => Unit::CentimetresPer(*x),
                    _ => return Err(bad()),
                });
            }
            if let Some(b) = &r.bind_frame {
                out.rig.bind_frame = Some(cx.frame(b, "[rig].bind_frame")?);
            }
            if let Some(p) = &r.position {
                use crate::motion::bvh::PositionReading;
                out.rig.position = Some(match p.get_ref().as_str() {
                    "translation" => PositionReading::Translation,
                    "offset" => PositionReading::Offset,
                    other => return Err(cx.err(&p.span(), InvalidKind::BadPosition { found: format!("{other:?}") })),
                });
            }
        }

        Ok(out)
    }

    /// Path of the sidecar beside a BVH: `shot.bvh` -> `shot.toml`.
    pub fn path_for(bvh: &Path) -> PathBuf {
        bvh.with_extension("toml")
    }

    /// Loads the sidecar beside `bvh` if it exists, else `Ok(None)`.
    pub fn load_beside(bvh: &Path, joint_names: &[String], num_frames: usize) -> Result<Option<Sidecar>, SidecarError> {
        let path = Self::path_for(bvh);
        match std::fs::read(&path) {
            Ok(bytes) => Self::parse_bytes(&bytes, &path, joint_names, num_frames).map(Some),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(source) => Err(SidecarError::Io { path, source }),
        }
    }

    /// The `[[key]]` overrides for `key_frame`, if any.
    pub fn key_override(&self, key_frame: usize) -> Option<&KeyOverride> {
        self.key_overrides.binary_search_by_key(&key_frame, |k| k.frame).ok().map(|i| &self.key_overrides[i])
    }

    /// Tolerance C for (key frame, joint name), given whether the joint is posed in that key.
    /// Precedence: `[[key]].joints` > `[tolerance.joints]` > `[[key]].tolerance` (posed joints
    /// only) > `tolerance.posed` / `tolerance.unposed`.
    pub fn tolerance(&self, key_frame: usize, joint: &str, posed: bool) -> f32 {
        let ko = self.key_override(key_frame);
        if let Some(c) = ko.and_then(|k| k.joints.get(joint)) {
            return *c;
        }
        if let Some(c) = self.tolerance.joints.get(joint) {
            return *c;
        }
        if posed {
            if let Some(c) = ko.and_then(|k| k.tolerance) {
                return c;
            }
            self.tolerance.posed
        } else {
            self.tolerance.unposed
        }
    }

    /// Extra posed joints listed for a key frame (empty if none).
    pub fn extra_posed(&self, key_frame: usize) -> &[String] {
        self.key_override(key_frame).map(|k| k.posed.as_slice()).unwrap_or(&[])
    }

    /// Checks that every `[[key]]` frame is one of `detected` (the key frames found in the
    /// BVH, used when the sidecar gives no `keys`); the error points at the `[[key]]`.
    pub fn check_detected_keys(&self, detected: &[usize]) -> Result<(), SidecarError> {
        for k in &self.key_overrides {
            if !detected.contains(&k.frame) {
                let pos = self.locations.key_overrides.get(&k.frame).copied().unwrap_or_default();
                return Err(SidecarError::Invalid {
                    path: self.origin.clone(),
                    line: pos.line,
                    column: pos.column,
                    kind: InvalidKind::KeyOverrideNotDetected { frame: k.frame, detected: detected.to_vec() },
                });
            }
        }
        Ok(())
    }

    /// An error about the `[rig].map` entry for BVH joint `user_joint` (e.g. its canonical
    /// name is unknown), pointing at that entry's line in the sidecar (line 0 if the
    /// entry did not come from the file).
    pub fn rig_map_error(&self, user_joint: &str, message: impl Into<String>) -> SidecarError {
        let pos = self.locations.rig_map.get(user_joint).copied().unwrap_or_default();
        SidecarError::Invalid {
            path: self.origin.clone(),
            line: pos.line,
            column: pos.column,
            kind: InvalidKind::RigMap { user: user_joint.to_string(), message: message.into() },
        }
    }
}
