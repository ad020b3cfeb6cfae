//! Training the prior: mocap folders to cached windows, and the training loop with checkpoints.

pub mod dataset;
mod trainer;

pub use trainer::*;
