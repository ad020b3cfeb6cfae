//! The `unblock` command line: parses, sets the process-wide settings, calls one command, and
//! maps the outcome to an exit code. The work is in the library; the commands are in `cli/`.

mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "unblock", version, about = "Turn rough BVH blocking into detailed animation")]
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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let training = matches!(cli.command, Command::Train(_) | Command::TrainEncoder(_));
    // Sampling runs batch-1/2 forwards, where splitting matmuls over threads costs more than it
    // saves (measured: ~20% slower); training keeps the default pool. Same thread count, same bytes.
    if !training && std::env::var_os("RAYON_NUM_THREADS").is_none() {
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
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
