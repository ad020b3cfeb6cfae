//! unblock: turn rough BVH blocking into detailed animation with a small CPU diffusion model.
//!
//! Module map, by layer; each layer imports only the ones above it in this list:
//! - [`atomic`]: atomic file writes (temp file + rename), used by every layer.
//! - [`motion`]: no tensors.
//!   - [`motion::bvh`]: BVH text in and out, validation, how position channels are read.
//!   - [`motion::kinematics`]: Euler / matrix / quaternion / 6D rotations, forward kinematics.
//!   - [`motion::pose`]: BVH frames <-> local joint poses.
//!   - [`motion::skeleton`]: the canonical 19-joint body and the rig-name conventions.
//!   - [`motion::retarget`]: any supported rig <-> canonical body through world space.
//!   - [`motion::features`]: per-frame motion features, normalisation, resampling, the model rate.
//!   - [`motion::metrics`]: foot skating, jitter, key error, foot height / speed, Fréchet distance.
//! - [`model`]: the prior; tensors, no user files.
//!   - [`model::denoiser`]: the denoiser network (candle).
//!   - [`model::ops`]: fused layer norm, softmax and broadcast adds with their own backward passes.
//!   - [`model::diffusion`]: noise schedule and sampler steps.
//!   - [`model::refine`]: sampling a window: constraint refinement and the method dispatch.
//!   - [`model::baselines`]: output blending, soft masks, guidance and imputation baselines.
//!   - [`model::cleanup`]: the settings of the stages run on each sampled window, their defaults and why.
//!   - [`model::key_shaping`]: two of those stages, key softening and the detail gain.
//! - [`detail`]: one shot in, a BVH and a report out.
//!   - [`detail::sidecar`]: the optional `shot.toml` beside a blocking file.
//!   - [`detail::sidecar_edit`]: sidecar edits that keep the user's comments and layout (the dashboard's saves).
//!   - [`detail::blocking`]: key-frame and posed-joint extraction from blocking files.
//!   - the pipeline (re-exported at [`detail`]): a user's file -> detailed BVH on its own rig + report.
//! - [`train`]: mocap folders -> cached windows ([`train::dataset`]), the training loop, checkpoints.
//! - [`eval`]: the FID encoder, the benchmark, strip pictures.
//! - [`watch`]: the watch-folder daemon: settled saves -> detailed outputs, job states and events.
//! - [`tui`]: the terminal dashboard over the daemon: jobs, retiming, quality, speed chart, stick figure, log.

/// This build: the crate version and the commit it was built from, `-dirty` if tracked files
/// differed from it (`build.rs`). `detail`'s reports record it, and the watcher's content hash
/// covers it, so an upgrade re-details what an older build made (two dirty builds of one commit
/// share it).
pub const TOOL_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), " (", env!("UNBLOCK_COMMIT"), ")");

pub mod atomic;
pub mod detail;
pub mod eval;
pub mod model;
pub mod motion;
pub mod train;
pub mod tui;
pub mod watch;
