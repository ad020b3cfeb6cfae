//! BVH frames <-> local joint poses (rotation matrices and translations).
//!
//! A joint's local translation t is its OFFSET plus its position channels or, for files whose
//! position channels are translations ([`PositionReading::Translation`]), the channels alone.

use crate::motion::bvh::{Bvh, PositionReading};
use crate::motion::kinematics::{forward_kinematics, mat_to_euler, Mat3, Vec3};

/// Local rotation and translation of every joint of a BVH at one frame.
pub fn bvh_local_pose(bvh: &Bvh, frame: usize) -> (Vec<Mat3>, Vec<Vec3>) {
    let translation = bvh.position_reading == PositionReading::Translation;
    bvh.local_pose_with(frame, |_| translation)
}

/// Writes local rotations (and translations for joints with position channels) into a BVH frame.
pub fn set_bvh_local_pose(bvh: &mut Bvh, frame: usize, rots: &[Mat3], trans: &[Vec3]) {
    // Borrow the hierarchy and the motion separately: no per-frame copy of the joint list.
    let Bvh { joints, motion, num_channels, position_reading, .. } = bvh;
    let translation = *position_reading == PositionReading::Translation;
    let row = &mut motion[frame * *num_channels..(frame + 1) * *num_channels];
    for (ji, j) in joints.iter().enumerate() {
        let angles = j.rotation_order().map(|order| mat_to_euler(order, &rots[ji]));
        let mut k = 0;
        for (c, ch) in j.channels.iter().enumerate() {
            if ch.is_rotation() {
                if let Some(a) = angles {
                    row[j.first_channel + c] = a[k];
                }
                k += 1;
            } else {
                let rest = if translation { 0.0 } else { j.offset[ch.axis()] };
                row[j.first_channel + c] = trans[ji][ch.axis()] - rest;
            }
        }
    }
}

/// World joint positions of a BVH frame (file units).
pub fn bvh_world_positions(bvh: &Bvh, frame: usize) -> Vec<Vec3> {
    let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
    let (r, t) = bvh_local_pose(bvh, frame);
    forward_kinematics(&parents, &r, &t).1
}
