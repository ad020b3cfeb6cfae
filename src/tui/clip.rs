//! Owns: the motion the selected job's detail view draws, read from its files: the blocking
//! and the detailed output on the canonical body at the file's frame rate, the joint speed of
//! each per frame, the floor, and the tolerance a key's edit starts from.
//!
//! The blocking's speed curve is that of its keys linearly interpolated (slerp per joint, lerp
//! of the root: the model's condition X). The stepped file itself holds still between keys and
//! pops at them, which would draw as zeros and one-frame spikes, tens of times the detailed
//! speed, flattening the detailed curve.

use std::path::Path;

use crate::detail::sidecar::{Sidecar, DEFAULT_POSED_TOLERANCE};
use crate::detail::Shot;
use crate::motion::bvh::Bvh;
use crate::motion::kinematics::{norm, slerp_mat, sub, Vec3};
use crate::motion::metrics;
use crate::motion::retarget::CanonicalMotion;
use crate::motion::skeleton::NUM_JOINTS;

/// One job's blocking and detailed motion, ready to draw.
#[derive(Clone, Debug)]
pub struct Clip {
    /// The blocking on the canonical body, as authored (stepped).
    pub blocking: CanonicalMotion,
    /// The detailed output on the canonical body (same rig and frame rate as the input).
    pub detailed: CanonicalMotion,
    /// Mean joint speed (m/s) from frame f to f + 1 of the interpolated blocking.
    pub blocking_speed: Vec<f64>,
    /// Mean joint speed (m/s) from frame f to f + 1 of the output.
    pub detailed_speed: Vec<f64>,
    /// Floor of the blocking (cm, the canonical body's Y): where its feet stand.
    pub floor_cm: f64,
    /// The input's sidecar, as parsed when the clip was read.
    pub sidecar: Option<Sidecar>,
}

impl Clip {
    /// Reads the input (blocking + sidecar) and the detailed output of one job.
    pub fn load(input: &Path, output: &Path) -> Result<Clip, String> {
        let shot = Shot::open(input).map_err(|e| e.to_string())?;
        let out = Bvh::load(output).map_err(|e| e.to_string())?;
        let detailed = shot.mapping.to_canonical(&out);
        let keys: Vec<usize> = shot.blocking.keys.iter().map(|k| k.frame).collect();
        let lerped = interpolate(&shot.canonical, &keys);
        let floor_m = metrics::floor_height(&shot.canonical);
        Ok(Clip {
            blocking_speed: joint_speed(&lerped),
            detailed_speed: joint_speed(&detailed),
            blocking: shot.canonical,
            detailed,
            floor_cm: if floor_m.is_finite() { floor_m * 100.0 } else { 0.0 },
            sidecar: shot.sidecar,
        })
    }

    /// The tolerance an edit of the key at `frame` starts from: its `[[key]] tolerance`, else
    /// the sidecar's `tolerance.posed`, else the default.
    pub fn key_tolerance(&self, frame: usize) -> f32 {
        match &self.sidecar {
            Some(s) => s.key_override(frame).and_then(|k| k.tolerance).unwrap_or(s.tolerance.posed),
            None => DEFAULT_POSED_TOLERANCE,
        }
    }

    /// World points (joints, then End Sites; cm) of the blocking at `frame`, clamped to the clip.
    pub fn authored_pose(&self, frame: usize) -> Vec<Vec3> {
        pose(&self.blocking, frame)
    }

    /// World points of the output at `frame`, clamped to the clip.
    pub fn detailed_pose(&self, frame: usize) -> Vec<Vec3> {
        pose(&self.detailed, frame)
    }
}

fn pose(m: &CanonicalMotion, frame: usize) -> Vec<Vec3> {
    if m.is_empty() {
        return Vec::new();
    }
    m.world_points(frame.min(m.len() - 1))
}

/// The per-frame terms of [`metrics::mean_joint_speed`]: mean over the 19 joints of
/// `|| p(f+1) - p(f) || · fps`, m/s, for f = 0..N-1.
pub fn joint_speed(m: &CanonicalMotion) -> Vec<f64> {
    let p: Vec<[Vec3; NUM_JOINTS]> = (0..m.len()).map(|f| m.world(f).1).collect();
    p.windows(2).map(|w| (0..NUM_JOINTS).map(|j| norm(sub(w[1][j], w[0][j]))).sum::<f64>() / NUM_JOINTS as f64 * m.fps / 100.0).collect()
}

/// `m` with every frame between two keys replaced by the keys' interpolation (slerp of each
/// joint's rotation, lerp of the root); held before the first key and after the last.
pub fn interpolate(m: &CanonicalMotion, keys: &[usize]) -> CanonicalMotion {
    let mut out = m.clone();
    let mut keys: Vec<usize> = keys.iter().copied().filter(|&k| k < m.len()).collect();
    keys.sort_unstable();
    keys.dedup();
    let (Some(&first), Some(&last)) = (keys.first(), keys.last()) else {
        return out;
    };
    for f in 0..m.len() {
        let (a, b, t) = if f <= first {
            (first, first, 0.0)
        } else if f >= last {
            (last, last, 0.0)
        } else {
            let i = keys.partition_point(|&k| k <= f);
            let (a, b) = (keys[i - 1], keys[i]);
            (a, b, (f - a) as f64 / (b - a) as f64)
        };
        for j in 0..NUM_JOINTS {
            out.rot[f][j] = slerp_mat(&m.rot[a][j], &m.rot[b][j], t);
        }
        let (p, q) = (m.root[a], m.root[b]);
        out.root[f] = [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), p[2] + t * (q[2] - p[2])];
    }
    out
}
