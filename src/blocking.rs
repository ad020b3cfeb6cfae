//! Key frames and posed joints of a blocking file, at the file's own frame rate.
//!
//! Keys come from the sidecar's `keys = [...]` when given, else from a stepped export: the frames
//! where the pose changes (frame 0 is always a key). A canonical joint is posed in a key when any
//! source joint making it up is rotated away from the rig's rest pose (or the sidecar lists it).
//! The hip is always posed: a blocking pose always places the character.

use crate::bvh::Bvh;
use crate::kinematics::{bvh_local_pose, mat_mul, rotation_angle_deg, transpose};
use crate::retarget::RigMapping;
use crate::sidecar::Sidecar;
use crate::skeleton::{CANONICAL, NUM_JOINTS};

/// A rotation further than this from rest counts as posed (degrees).
const POSED_ANGLE_DEG: f64 = 0.5;
/// A channel changing more than this between frames makes a new key (degrees or file units).
const CHANGE_EPS: f64 = 1e-4;

/// One blocking key.
#[derive(Clone, Debug, PartialEq)]
pub struct Key {
    /// 0-based frame of the input file.
    pub frame: usize,
    /// Posed canonical joints.
    pub posed: [bool; NUM_JOINTS],
}

impl Key {
    pub fn posed_names(&self) -> Vec<&'static str> {
        (0..NUM_JOINTS).filter(|&j| self.posed[j]).map(|j| CANONICAL[j].name).collect()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Blocking {
    pub keys: Vec<Key>,
    /// Every frame differs from the previous one (dense mocap or a spline export) and the
    /// sidecar gave no keys: keys cannot be detected.
    pub dense: bool,
}

/// Frames where the pose changes from the previous frame; frame 0 first.
pub fn detect_key_frames(bvh: &Bvh) -> Vec<usize> {
    let mut keys = vec![0];
    for f in 1..bvh.num_frames() {
        let changed = bvh.frame(f).iter().zip(bvh.frame(f - 1)).any(|(a, b)| (a - b).abs() > CHANGE_EPS);
        if changed {
            keys.push(f);
        }
    }
    keys
}

/// A file is dense when more than half its frames differ from their predecessor.
fn looks_dense(bvh: &Bvh, detected: &[usize]) -> bool {
    bvh.num_frames() > 4 && detected.len() * 2 > bvh.num_frames()
}

/// Posed canonical joints at one frame.
pub fn posed_joints(bvh: &Bvh, mapping: &RigMapping, frame: usize) -> [bool; NUM_JOINTS] {
    let (rots, _) = bvh_local_pose(bvh, frame);
    let mut posed = [false; NUM_JOINTS];
    for (c, p) in posed.iter_mut().enumerate() {
        *p = c == 0
            || mapping
                .chain(bvh, c)
                .iter()
                .any(|&s| rotation_angle_deg(&mat_mul(&transpose(&mapping.bind_local[s]), &rots[s])) > POSED_ANGLE_DEG);
    }
    posed
}

/// Keys and posed joints of a blocking file.
pub fn extract(bvh: &Bvh, mapping: &RigMapping, sidecar: Option<&Sidecar>) -> Blocking {
    let explicit = sidecar.and_then(|s| s.keys.clone());
    let detected = detect_key_frames(bvh);
    let dense = explicit.is_none() && looks_dense(bvh, &detected);
    let frames = match explicit {
        Some(k) => k,
        None if dense => Vec::new(),
        None => detected,
    };
    let keys = frames
        .into_iter()
        .map(|frame| {
            let mut posed = posed_joints(bvh, mapping, frame);
            if let Some(s) = sidecar {
                for name in s.extra_posed(frame) {
                    // Sidecar names are the file's joint names; mark the canonical joint they make up.
                    if let Some(j) = bvh.joint_index(name) {
                        for (c, p) in posed.iter_mut().enumerate() {
                            if mapping.chain(bvh, c).contains(&j) {
                                *p = true;
                            }
                        }
                    }
                }
            }
            Key { frame, posed }
        })
        .collect();
    Blocking { keys, dense }
}
