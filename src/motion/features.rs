//! Per-frame motion features on the canonical body, their normalisation, and resampling.
//!
//! Feature layout per frame (117 values): root translation in metres (x and z planar, relative
//! to the first frame of the clip; y = height, absolute), then the 6D local rotation of each of
//! the 19 canonical joints (the hip's is its world rotation).

use crate::motion::kinematics::{mat_to_6d, sixd_to_mat, slerp_mat, Mat3, Vec3};
use crate::motion::retarget::CanonicalMotion;
use crate::motion::skeleton::{mirror_partner, NUM_JOINTS};

/// The model's frame rate (the paper's 20 fps).
pub const MODEL_FPS: f64 = 20.0;
/// Frames per model window: 3 s at 20 fps.
pub const WINDOW: usize = 60;

pub const ROOT_DIMS: usize = 3;
pub const FEATURE_DIM: usize = ROOT_DIMS + 6 * NUM_JOINTS;

/// First feature index of canonical joint `j`'s 6D rotation.
pub const fn rot_offset(j: usize) -> usize {
    ROOT_DIMS + 6 * j
}

/// Features of every frame, `[frames * FEATURE_DIM]`, root planar position relative to `origin`
/// (metres, x and z); pass `None` to use the first frame.
pub fn to_features(motion: &CanonicalMotion, origin: Option<[f64; 2]>) -> (Vec<f32>, [f64; 2]) {
    let origin = origin.unwrap_or_else(|| motion.root.first().map(|r| [r[0] / 100.0, r[2] / 100.0]).unwrap_or([0.0, 0.0]));
    let mut out = Vec::with_capacity(motion.len() * FEATURE_DIM);
    for f in 0..motion.len() {
        let r = motion.root[f];
        out.extend_from_slice(&[(r[0] / 100.0 - origin[0]) as f32, (r[1] / 100.0) as f32, (r[2] / 100.0 - origin[1]) as f32]);
        for rot in &motion.rot[f] {
            out.extend(mat_to_6d(rot).iter().map(|v| *v as f32));
        }
    }
    (out, origin)
}

/// Inverse of [`to_features`]; 6D values are re-orthonormalised.
pub fn from_features(features: &[f32], fps: f64, origin: [f64; 2]) -> CanonicalMotion {
    let frames = features.len() / FEATURE_DIM;
    let mut rot = Vec::with_capacity(frames);
    let mut root = Vec::with_capacity(frames);
    for f in 0..frames {
        let row = &features[f * FEATURE_DIM..(f + 1) * FEATURE_DIM];
        root.push([(row[0] as f64 + origin[0]) * 100.0, row[1] as f64 * 100.0, (row[2] as f64 + origin[1]) * 100.0]);
        let mut r = [crate::motion::kinematics::IDENTITY; NUM_JOINTS];
        for (j, m) in r.iter_mut().enumerate() {
            let o = rot_offset(j);
            let six: Vec<f64> = row[o..o + 6].iter().map(|v| *v as f64).collect();
            *m = sixd_to_mat(&six);
        }
        rot.push(r);
    }
    CanonicalMotion { fps, rot, root }
}

/// Pose of `motion` at fractional frame `t` (slerp for rotations, lerp for the root).
pub fn sample_at(motion: &CanonicalMotion, t: f64) -> ([Mat3; NUM_JOINTS], Vec3) {
    let last = motion.len() - 1;
    let t = t.clamp(0.0, last as f64);
    let i = (t.floor() as usize).min(last);
    let k = (i + 1).min(last);
    let a = t - i as f64;
    if a < 1e-9 || i == k {
        return (motion.rot[i], motion.root[i]);
    }
    let mut r = motion.rot[i];
    for (j, m) in r.iter_mut().enumerate() {
        *m = slerp_mat(&motion.rot[i][j], &motion.rot[k][j], a);
    }
    let p = motion.root[i];
    let q = motion.root[k];
    (r, [p[0] + a * (q[0] - p[0]), p[1] + a * (q[1] - p[1]), p[2] + a * (q[2] - p[2])])
}

/// Resamples to `frames` frames at `fps`, covering the same time span from frame 0.
pub fn resample_to(motion: &CanonicalMotion, fps: f64, frames: usize) -> CanonicalMotion {
    let ratio = motion.fps / fps;
    let (rot, root) = (0..frames).map(|i| sample_at(motion, i as f64 * ratio)).unzip();
    CanonicalMotion { fps, rot, root }
}

/// Resamples to `fps`, keeping the clip's duration.
pub fn resample(motion: &CanonicalMotion, fps: f64) -> CanonicalMotion {
    let duration = (motion.len().max(1) - 1) as f64 / motion.fps;
    let frames = (duration * fps + 1e-6).floor() as usize + 1;
    resample_to(motion, fps, frames)
}

/// Mirrors features left <-> right (reflection x -> -x), in place.
pub fn mirror_features(frames: &mut [f32]) {
    for row in frames.chunks_mut(FEATURE_DIM) {
        let old = row.to_vec();
        row[0] = -old[0];
        for j in 0..NUM_JOINTS {
            let from = rot_offset(mirror_partner(j));
            let to = rot_offset(j);
            // R -> M R M with M = diag(-1, 1, 1): first column -> (x, -y, -z), second -> (-x, y, z).
            row[to] = old[from];
            row[to + 1] = -old[from + 1];
            row[to + 2] = -old[from + 2];
            row[to + 3] = -old[from + 3];
            row[to + 4] = old[from + 4];
            row[to + 5] = old[from + 5];
        }
    }
}

/// Rotates features about the vertical axis by `yaw` radians around the planar origin, in place.
pub fn rotate_features_yaw(frames: &mut [f32], yaw: f32) {
    let (s, c) = yaw.sin_cos();
    let rot = |x: f32, z: f32| (c * x + s * z, -s * x + c * z);
    for row in frames.chunks_mut(FEATURE_DIM) {
        let (x, z) = rot(row[0], row[2]);
        row[0] = x;
        row[2] = z;
        let o = rot_offset(0);
        for col in 0..2 {
            let (x, z) = rot(row[o + 3 * col], row[o + 3 * col + 2]);
            row[o + 3 * col] = x;
            row[o + 3 * col + 2] = z;
        }
    }
}

/// Per-feature mean and standard deviation.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalizer {
    /// Statistics over rows of `FEATURE_DIM` values; `floor` keeps near-constant features from blowing up.
    pub fn fit(rows: &[f32], floor: f32) -> Normalizer {
        let n = (rows.len() / FEATURE_DIM).max(1) as f64;
        let mut mean = vec![0.0f64; FEATURE_DIM];
        let mut sq = vec![0.0f64; FEATURE_DIM];
        for row in rows.chunks(FEATURE_DIM) {
            for (i, v) in row.iter().enumerate() {
                mean[i] += *v as f64;
                sq[i] += (*v as f64) * (*v as f64);
            }
        }
        let mean: Vec<f64> = mean.iter().map(|m| m / n).collect();
        let std = sq.iter().zip(&mean).map(|(s, m)| ((s / n - m * m).max(0.0).sqrt() as f32).max(floor)).collect();
        Normalizer { mean: mean.iter().map(|m| *m as f32).collect(), std }
    }
    pub fn normalize(&self, rows: &mut [f32]) {
        for row in rows.chunks_mut(FEATURE_DIM) {
            for (i, v) in row.iter_mut().enumerate() {
                *v = (*v - self.mean[i]) / self.std[i];
            }
        }
    }
    pub fn denormalize(&self, rows: &mut [f32]) {
        for row in rows.chunks_mut(FEATURE_DIM) {
            for (i, v) in row.iter_mut().enumerate() {
                *v = *v * self.std[i] + self.mean[i];
            }
        }
    }
}

/// Linear interpolation of key rows over `frames` frames; constant before the first and after
/// the last key. `keys` are (frame, row) pairs, need not be sorted, and may lie outside the
/// window (a key past the end still steers the frames before it).
pub fn interpolate_keys(keys: &[(f64, &[f32])], frames: usize) -> Vec<f32> {
    interpolate_rows(keys, frames, FEATURE_DIM)
}

/// As [`interpolate_keys`], for rows of any `width` (every key's row has that many values).
pub fn interpolate_rows(keys: &[(f64, &[f32])], frames: usize, width: usize) -> Vec<f32> {
    let mut sorted: Vec<(f64, &[f32])> = keys.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = vec![0.0f32; frames * width];
    if sorted.is_empty() {
        return out;
    }
    for f in 0..frames {
        let ff = f as f64;
        let row = &mut out[f * width..(f + 1) * width];
        match sorted.iter().position(|k| k.0 >= ff) {
            Some(0) => row.copy_from_slice(sorted[0].1),
            None => row.copy_from_slice(sorted[sorted.len() - 1].1),
            Some(n) => {
                let (fa, a) = sorted[n - 1];
                let (fb, b) = sorted[n];
                let w = if fb == fa { 1.0 } else { ((ff - fa) / (fb - fa)) as f32 };
                for i in 0..width {
                    row[i] = a[i] + w * (b[i] - a[i]);
                }
            }
        }
    }
    out
}
