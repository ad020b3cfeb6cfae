//! unblock: turn rough BVH blocking into detailed animation with a small CPU diffusion model.
//!
//! Module map (one concept each):
//! - [`atomic`]: atomic file writes (temp file + rename).
//! - [`bvh`]: BVH text in and out (parse via `bvh_anim`, own writer), input validation.
//! - [`kinematics`]: Euler / matrix / quaternion / 6D rotations, forward kinematics.
//! - [`skeleton`]: the canonical 19-joint body and the rig-name mapping tables.
//! - [`retarget`]: any supported rig <-> canonical body through world space.
//! - [`features`]: per-frame motion features, normalisation, resampling.
//! - [`blocking`]: key-frame and posed-joint extraction from blocking files.
//! - [`sidecar`]: the optional `shot.toml` beside a blocking file.
//! - [`dataset`]: mocap folders -> cached training windows, splits, batches.
//! - [`detail`]: a user's blocking file -> detailed BVH on its own rig + report (long shots too).
//! - [`model`]: the denoiser network (candle).
//! - [`diffusion`]: noise schedule and sampler steps.
//! - [`train`]: the training loop, checkpoints and resume.
//! - [`refine`]: sampling a window: constraint refinement and the method dispatch.
//! - [`baselines`]: output blending, soft masks, guidance and imputation baselines.
//! - [`render`]: joint-position strip PNGs.
//! - [`metrics`]: foot skating, jitter, key error, foot height / speed, Fréchet distance (FID).
//! - [`encoder`]: the motion feature encoder FID is computed in (trained on the training split).
//! - [`bench`]: the paper's quantitative evaluation: synthetic blocking, Table 1, ablations, timings.

pub mod atomic;
pub mod baselines;
pub mod bench;
pub mod blocking;
pub mod bvh;
pub mod dataset;
pub mod detail;
pub mod diffusion;
pub mod encoder;
pub mod features;
pub mod kinematics;
pub mod metrics;
pub mod model;
pub mod refine;
pub mod render;
pub mod retarget;
pub mod sidecar;
pub mod skeleton;
pub mod train;
