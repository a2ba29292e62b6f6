//! The `strajnet` command-line tool. Every subcommand lives in `src/cli/<name>.rs`.

use clap::{Parser, Subcommand};

mod cli;

/// STrajNet occupancy-flow inference: exact CPU reference path and WGSL GPU path.
#[derive(Parser)]
#[command(name = "strajnet", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// The most bytes one gzip-compressed input may inflate to in memory (e.g. 512MiB, 8GiB);
    /// a file that expands past it is refused
    #[arg(long, global = true, value_name = "SIZE", default_value = "8GiB")]
    max_inflate: String,
}

#[derive(Subcommand)]
enum Command {
    /// Which presets a weights file fits, parameters by part, missing and unused tensors
    Info(cli::info::Args),
    /// Run the model on an input file and write the outputs
    Run(cli::run::Args),
    /// Compare the tensors two files have in common (relative L2, max abs)
    Compare(cli::compare::Args),
    /// Write the deterministic weights of a preset (MODEL.md section 13)
    InitWeights(cli::init_weights::Args),
    /// Print the GPU dispatch plan: steps, buffers, bytes, FLOPs
    Graph(cli::graph::Args),
    /// Time the CPU and GPU paths side by side, with GFLOP/s per stage
    Bench(cli::bench::Args),
    /// Build model inputs and ground truth from Waymo Open Motion TFRecords (tf.Example or Scenario records)
    Scene(cli::scene::Args),
    /// The seven Waymo occupancy-flow metrics of a prediction against the truth
    Metrics(cli::metrics::Args),
    /// Run the model over TFRecords and score it with the occupancy-flow metrics
    Eval(cli::eval::Args),
    /// Draw predictions (and the truth) as PNG pictures
    Render(cli::render::Args),
    /// Convert a TensorFlow checkpoint of the authors' model to safetensors
    ImportTf(cli::import_tf::Args),
    /// Write a Waymo occupancy-flow challenge submission
    Submit(cli::submit::Args),
}

fn main() {
    // Mesa's Vulkan device-select layer probes for a Wayland display while the adapters are
    // listed, and libwayland prints "error: XDG_RUNTIME_DIR is invalid or not set" on machines
    // without one (twice, for the auto-backend probe). The layer only reorders devices, which
    // strajnet ranks itself, so it is turned off unless the user has set its variable. Done
    // first thing, while the process has a single thread.
    if std::env::var_os("NODEVICE_SELECT").is_none() {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
    let cli = Cli::parse();
    match strajnet::tensors::parse_bytes(&cli.max_inflate) {
        Ok(n) => strajnet::tensors::set_max_inflated(n),
        Err(e) => {
            eprintln!("error: --max-inflate: {e}");
            std::process::exit(2);
        }
    }
    let result = match cli.command {
        Command::Info(a) => cli::info::run(a),
        Command::Run(a) => cli::run::run(a),
        Command::Compare(a) => cli::compare::run(a),
        Command::InitWeights(a) => cli::init_weights::run(a),
        Command::Graph(a) => cli::graph::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Scene(a) => cli::scene::run(a),
        Command::Metrics(a) => cli::metrics::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Render(a) => cli::render::run(a),
        Command::ImportTf(a) => cli::import_tf::run(a),
        Command::Submit(a) => cli::submit::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(cli::exit_code(&e));
    }
}
