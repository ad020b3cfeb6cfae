//! The `unblock` command line: parses, sets the process-wide settings, calls one command, and
//! maps the outcome to an exit code. The work is in the library; the commands are in `cli/`.

mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "unblock", version = unblock::TOOL_VERSION, about = "Turn rough BVH blocking into detailed animation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Inspect(cli::inspect::InspectArgs),
    Template(cli::inspect::TemplateArgs),
    Render(cli::inspect::RenderArgs),
    Train(cli::train::TrainArgs),
    Detail(cli::detail::DetailArgs),
    Sample(cli::sample::SampleArgs),
    TrainEncoder(cli::train::TrainEncoderArgs),
    Bench(cli::bench::BenchArgs),
    Dataset(cli::train::DatasetArgs),
    Watch(cli::watch::WatchArgs),
    WatchBench(cli::watch::WatchBenchArgs),
    BlenderAddon(cli::blender_addon::BlenderAddonArgs),
}

/// `unblock detail … | head` should stop quietly when the reader goes away, as other Unix
/// tools do; Rust ignores SIGPIPE, and `println!` then panics on the broken pipe.
fn restore_default_sigpipe() {
    #[cfg(unix)]
    {
        extern "C" {
            fn signal(signum: std::os::raw::c_int, handler: usize) -> usize;
        }
        const SIGPIPE: std::os::raw::c_int = 13;
        const SIG_DFL: usize = 0;
        // SAFETY: installs the default disposition for one signal before any thread starts.
        unsafe {
            signal(SIGPIPE, SIG_DFL);
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The daemon keeps running (and logging to its file) whatever happens to its terminal.
    if !matches!(cli.command, Command::Watch(_)) {
        restore_default_sigpipe();
    }
    let training = matches!(cli.command, Command::Train(_) | Command::TrainEncoder(_));
    // Sampling runs batch-1/2 forwards, where splitting matmuls over threads costs more than it
    // saves (measured: ~20% slower); `unblock train` splits each batch over its own threads
    // (`--threads`), each running candle serially. The encoder's training keeps the pool.
    if !matches!(cli.command, Command::TrainEncoder(_)) && std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    unblock::model::tune_matmul_threading();
    if training {
        unblock::train::tune_allocator();
    }
    let result = match &cli.command {
        Command::Inspect(a) => cli::inspect::inspect(a),
        Command::Template(a) => cli::inspect::template(a),
        Command::Render(a) => cli::inspect::render(a),
        Command::Train(a) => cli::train::train(a),
        Command::Detail(a) => cli::detail::run(a),
        Command::Sample(a) => cli::sample::run(a),
        Command::TrainEncoder(a) => cli::train::train_encoder(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Dataset(a) => cli::train::dataset(a),
        Command::Watch(a) => cli::watch::run(a),
        Command::WatchBench(a) => cli::watch::bench(a),
        Command::BlenderAddon(a) => cli::blender_addon::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
