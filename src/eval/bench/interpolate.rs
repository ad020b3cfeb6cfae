//! The rows a user compares against: the blocking's keys interpolated on the BVH channels the way
//! a DCC's graph editor does it, with no model. Owns: the Euler filter ([`euler_filter`]), linear
//! and Catmull-Rom interpolation per channel ([`interpolate_channels`]), and a case's keys turned
//! into a dense window that way ([`interpolated_window`]).
//!
//! The keys are written on the canonical template rig (Z X Y Euler channels, hip Z Y X plus
//! position) at their authored frames; before interpolating, each joint's Euler triple of a key
//! is replaced by the equivalent triple nearest the previous key's: the same angle ± 360°, or
//! the other solution (a + 180°, 180° − b, c + 180°) ± 360°, whichever moves the channels least
//! (Maya's and Blender's "Euler filter"). Then every channel is interpolated on its own:
//!
//! * linear: `v(f) = v_k + (f − t_k) / (t_{k+1} − t_k) · (v_{k+1} − v_k)`;
//! * spline (Catmull-Rom, cubic Hermite with non-uniform key times): tangents
//!   `m_k = (v_{k+1} − v_{k−1}) / (t_{k+1} − t_{k−1})`, one-sided at the first and last key.
//!
//! Both pass through every key and hold the first / last key's values outside the keyed range.

use std::path::Path;

use anyhow::Result;
use serde::{Deserialize, Serialize};

use super::cases::Case;
use crate::motion::bvh::Bvh;
use crate::motion::features::{self, MODEL_FPS};
use crate::motion::retarget::{BindPose, RigMapping, RigOverrides};
use crate::motion::skeleton;

/// How the keys' channels are interpolated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Interpolation {
    Linear,
    /// Catmull-Rom per channel.
    Spline,
}

impl Interpolation {
    pub const ALL: [Interpolation; 2] = [Interpolation::Linear, Interpolation::Spline];

    /// The row label.
    pub fn name(self) -> &'static str {
        match self {
            Interpolation::Linear => "linear",
            Interpolation::Spline => "spline",
        }
    }
}

/// `x` ± a multiple of 360 nearest `near`.
fn nearest_turn(x: f64, near: f64) -> f64 {
    x + 360.0 * ((near - x) / 360.0).round()
}

/// The Euler triple (degrees, in channel order, for any Tait-Bryan order) equivalent to `cur`
/// that is nearest `prev`: `cur` or its other solution `(a + 180, 180 − b, c + 180)`, each channel
/// moved by whole turns towards `prev`; the candidate with the smaller summed change wins (`cur`'s
/// own form on a tie). Both candidates give the same rotation matrix.
pub fn euler_filter(prev: [f64; 3], cur: [f64; 3]) -> [f64; 3] {
    let fit = |t: [f64; 3]| -> [f64; 3] { std::array::from_fn(|i| nearest_turn(t[i], prev[i])) };
    let cost = |t: &[f64; 3]| -> f64 { (0..3).map(|i| (t[i] - prev[i]).abs()).sum() };
    let same = fit(cur);
    let flipped = fit([cur[0] + 180.0, 180.0 - cur[1], cur[2] + 180.0]);
    if cost(&flipped) < cost(&same) - 1e-9 {
        flipped
    } else {
        same
    }
}

/// Runs [`euler_filter`] over consecutive frames of `bvh` (here: one frame per key), on every
/// joint with three rotation channels.
pub fn euler_filter_frames(bvh: &mut Bvh) {
    let n = bvh.num_channels;
    for f in 1..bvh.num_frames() {
        for j in &bvh.joints {
            let rot: Vec<usize> =
                j.channels.iter().enumerate().filter(|(_, c)| c.is_rotation()).map(|(i, _)| j.first_channel + i).collect();
            let [a, b, c] = rot[..] else { continue };
            let prev = [bvh.motion[(f - 1) * n + a], bvh.motion[(f - 1) * n + b], bvh.motion[(f - 1) * n + c]];
            let cur = [bvh.motion[f * n + a], bvh.motion[f * n + b], bvh.motion[f * n + c]];
            let out = euler_filter(prev, cur);
            for (k, i) in [a, b, c].into_iter().enumerate() {
                bvh.motion[f * n + i] = out[k];
            }
        }
    }
}

/// Every channel of `keys` (one row of channel values per key, at strictly increasing `times`,
/// in frames) interpolated at frames `0..frames`: row-major `[frames][channels]`.
pub fn interpolate_channels(times: &[f64], keys: &[Vec<f64>], frames: usize, kind: Interpolation) -> Vec<f64> {
    assert_eq!(times.len(), keys.len(), "one time per key");
    assert!(!keys.is_empty(), "interpolation needs a key");
    assert!(times.windows(2).all(|w| w[0] < w[1]), "key times must increase");
    let channels = keys[0].len();
    let last = keys.len() - 1;
    // Catmull-Rom tangents (value units per frame).
    let tangent = |k: usize, c: usize| -> f64 {
        if last == 0 {
            return 0.0;
        }
        let (lo, hi) = (k.saturating_sub(1), (k + 1).min(last));
        (keys[hi][c] - keys[lo][c]) / (times[hi] - times[lo])
    };
    let mut out = Vec::with_capacity(frames * channels);
    for f in 0..frames {
        let t = f as f64;
        // The segment [k, k + 1] holding t; outside the keys, hold the end key.
        let k = match times.iter().rposition(|&tk| tk <= t) {
            None => {
                out.extend_from_slice(&keys[0]);
                continue;
            }
            Some(k) if k == last => {
                out.extend_from_slice(&keys[last]);
                continue;
            }
            Some(k) => k,
        };
        let h = times[k + 1] - times[k];
        let s = (t - times[k]) / h;
        for c in 0..channels {
            let (a, b) = (keys[k][c], keys[k + 1][c]);
            out.push(match kind {
                Interpolation::Linear => a + s * (b - a),
                Interpolation::Spline => {
                    let (s2, s3) = (s * s, s * s * s);
                    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
                    let h10 = s3 - 2.0 * s2 + s;
                    let h01 = -2.0 * s3 + 3.0 * s2;
                    let h11 = s3 - s2;
                    h00 * a + h10 * h * tangent(k, c) + h01 * b + h11 * h * tangent(k + 1, c)
                }
            });
        }
    }
    out
}

/// The case's keys (blocking poses at their authored frames) interpolated over the clip on the
/// template rig's channels, Euler-filtered first: raw features, root relative to the clip's
/// first frame, like a sampled window.
pub fn interpolated_window(case: &Case, kind: Interpolation) -> Result<Vec<f32>> {
    let template = skeleton::template_bvh(1, MODEL_FPS);
    let mapping = RigMapping::new(&template, &BindPose::Zero, &RigOverrides::default(), Path::new("benchmark keys"))?;
    let rows: Vec<f32> = case.keys.iter().flat_map(|k| k.pose.iter().copied()).collect();
    let mut keyed = mapping.from_canonical(&template, &features::from_features(&rows, MODEL_FPS, [0.0, 0.0]));
    euler_filter_frames(&mut keyed);
    let times: Vec<f64> = case.keys.iter().map(|k| k.frame as f64).collect();
    let values: Vec<Vec<f64>> = (0..keyed.num_frames()).map(|k| keyed.frame(k).to_vec()).collect();
    let mut dense = keyed;
    dense.motion = interpolate_channels(&times, &values, case.frames(), kind);
    let motion = mapping.to_canonical(&dense);
    Ok(features::to_features(&motion, Some([0.0, 0.0])).0)
}
