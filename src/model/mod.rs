//! The motion prior: the denoiser network, its noise schedule and samplers, and sampling one
//! window with constraint refinement or a baseline. Works on normalised feature tensors; knows
//! nothing of files.

pub mod baselines;
pub mod cleanup;
pub mod denoiser;
pub mod diffusion;
pub mod key_shaping;
pub mod method;
pub mod ops;
pub mod prior;
pub mod progress;
pub mod refine;
pub mod window;

pub use denoiser::*;
pub use prior::Prior;
pub use progress::{Cancelled, Progress};
