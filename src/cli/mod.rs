//! The command line's commands: one `#[derive(clap::Args)]` struct and one `run` each; they
//! parse, call the library, and print.

pub mod bench;
pub mod blender_addon;
pub mod detail;
pub mod inspect;
pub mod progress;
pub mod sample;
pub mod train;
pub mod watch;
