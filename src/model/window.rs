//! What one model window is asked for: its keys (with per-joint tolerance), the frames carried
//! from the previous window and the method, plus the feature-space helpers that refinement and
//! the baselines share.

use anyhow::Result;
use candle_core::{Device, Tensor};

use crate::motion::features::{self, FEATURE_DIM};
use crate::motion::skeleton::NUM_JOINTS;

/// A blocking key in window space, at the model rate.
#[derive(Clone, Debug)]
pub struct ModelKey {
    /// Authored frame in the window (may lie outside it for keys that only steer the condition).
    pub frame: i64,
    /// The key pose as a raw (unnormalised) feature row, root relative to the window origin.
    pub pose: Vec<f32>,
    /// Tolerance C per canonical joint; the root translation uses the hip's.
    pub tolerance: [f32; NUM_JOINTS],
    pub posed: [bool; NUM_JOINTS],
}

/// One window to sample.
#[derive(Clone, Debug)]
pub struct WindowProblem {
    /// Real frames (the rest, up to the model window, is padding).
    pub valid: usize,
    pub keys: Vec<ModelKey>,
    /// Frames fixed by the previous window of a long shot: (frame, raw row).
    pub carried: Vec<(usize, Vec<f32>)>,
}

/// How the keys steer sampling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MethodParams {
    /// Constraint refinement; `running` blends into the current X instead of the authored key.
    Refine { running: bool },
    /// R alone on the blocking as authored (c = 1).
    NoTolerance,
    /// x̂₀ = M ⊙ Ŷᴿ + (1 − M) ⊙ Ŷᵁ with M = C on key frames, 0 elsewhere.
    Blend,
    /// As `Blend`, M falling linearly from C at each key to 0 at ±`width_frames`.
    SoftMask { width_frames: f32 },
    /// U with reconstruction guidance of weight `w` towards the keys' posed joints.
    Guidance { w: f32 },
    /// R with the keys' posed joints imposed at their authored frames (CondMDI-style imputation).
    Inbetween,
    /// U alone, no keys: samples of the motion prior.
    Prior,
}

impl MethodParams {
    pub fn name(&self) -> &'static str {
        match self {
            MethodParams::Refine { .. } => "refine",
            MethodParams::NoTolerance => "no-tolerance",
            MethodParams::Blend => "blend",
            MethodParams::SoftMask { .. } => "softmask",
            MethodParams::Guidance { .. } => "guidance",
            MethodParams::Inbetween => "inbetween",
            MethodParams::Prior => "prior",
        }
    }
}

/// Feature indices that carry a joint: its 6D rotation, plus the root translation for the hip.
pub fn joint_dims(j: usize) -> std::ops::Range<usize> {
    if j == 0 {
        0..features::rot_offset(1)
    } else {
        features::rot_offset(j)..features::rot_offset(j) + 6
    }
}

/// Per-feature tolerance of a key (each joint's C spread over its dims).
pub fn tolerance_row(key: &ModelKey) -> Vec<f32> {
    let mut row = vec![0.0; FEATURE_DIM];
    for j in 0..NUM_JOINTS {
        for d in joint_dims(j) {
            row[d] = key.tolerance[j];
        }
    }
    row
}

/// Weight of the previous window on the i-th of `n` carried frames: a cosine ramp from 1 to 0,
/// so the new window takes over smoothly instead of at a hard seam.
pub fn carry_weight(i: usize, n: usize) -> f32 {
    0.5 * (1.0 + (std::f32::consts::PI * i as f32 / n.max(1) as f32).cos())
}

/// The condition's posed channels over `frames` frames ([`crate::model::ModelConfig::posed_dim`]),
/// [frames × NUM_JOINTS]: 1 where the keys pose a joint, 0 where they leave it at the rest pose,
/// interpolated between keys as X is. On the carried frames of a long shot (`carried_frames`,
/// in order) a cross-fade to 1, as X fades to the previous window's motion there.
pub fn posed_channels(keys: &[(f64, [bool; NUM_JOINTS])], carried_frames: &[usize], frames: usize) -> Vec<f32> {
    let rows: Vec<(f64, [f32; NUM_JOINTS])> = keys.iter().map(|(f, posed)| (*f, posed.map(|p| p as u8 as f32))).collect();
    let rows: Vec<(f64, &[f32])> = rows.iter().map(|(f, r)| (*f, r.as_slice())).collect();
    let mut out = features::interpolate_rows(&rows, frames, NUM_JOINTS);
    for (i, &f) in carried_frames.iter().enumerate() {
        let w = carry_weight(i, carried_frames.len());
        for v in &mut out[f * NUM_JOINTS..(f + 1) * NUM_JOINTS] {
            *v = w + (1.0 - w) * *v;
        }
    }
    out
}

/// A [1, frames, FEATURE_DIM] tensor (masks and their target values).
pub(crate) fn mask_tensor(values: Vec<f32>, frames: usize) -> Result<Tensor> {
    Ok(Tensor::from_vec(values, (1, frames, FEATURE_DIM), &Device::Cpu)?)
}
