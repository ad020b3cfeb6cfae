//! Evaluation: the FID encoder, the benchmark (Table 1, ablations, speed) and strip pictures.

pub mod bench;
pub mod encoder;
pub mod render;
pub mod samples;
