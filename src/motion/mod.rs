//! Motion: BVH files, rotations, the canonical body, retargeting, features and motion metrics.
//! No tensors and no model here; everything above builds on it.

pub mod bvh;
pub mod contact;
pub mod features;
pub mod filter;
pub mod kinematics;
pub mod metrics;
pub mod pose;
pub mod retarget;
pub mod skeleton;
mod structure;
