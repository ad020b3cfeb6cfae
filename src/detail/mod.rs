//! Detailing one shot: the sidecar, key and posed-joint extraction, the options resolution, and
//! the pipeline from a user's blocking file to a detailed BVH on their own rig plus a report.

pub mod blocking;
pub mod error;
pub mod options;
mod pipeline;
pub mod sidecar;
pub mod sidecar_edit;

pub use error::DetailError;
pub use options::{CleanupRequest, DetailOptions, DetailRequest};
pub use pipeline::*;
