//! `strajnet import-tf`: a TensorFlow checkpoint (the authors' `model_<epoch>.tf`) to safetensors.

use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use strajnet::config::Preset;
use strajnet::weights::tf_import;

/// Convert a TensorFlow object-based checkpoint (TensorBundle: PREFIX.index +
/// PREFIX.data-NNNNN-of-MMMMM, as written by Keras `model.save_weights`) into a safetensors
/// weights file with engine tensor names and the preset in its metadata.
///
/// Every weight of the preset must be present with the weights.tsv shape and a float dtype;
/// each tensor's CRC32C and the stored Swin constants (relative position index, shift masks)
/// are checked. The object graph and optimizer state are ignored. All problems are reported
/// together, each naming its checkpoint key; on any problem no output is written.
#[derive(clap::Args)]
pub struct Args {
    /// Checkpoint prefix (`model_10.tf`), its `.index` file or one of its data shards.
    pub prefix: PathBuf,
    /// Output weights file (`.safetensors`, or `.safetensors.gz` to compress).
    #[arg(short, long, required_unless_present = "list")]
    pub output: Option<PathBuf>,
    /// The preset to import as (default: detected from the keys; FG-MSA tensors mean `paper`).
    /// A checkpoint holding tensors of another preset is refused.
    #[arg(long)]
    pub preset: Option<Preset>,
    /// Only list the checkpoint's entries (key, dtype, shape, shard, bytes) and exit.
    #[arg(long)]
    pub list: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.list {
        for tf_import::ListedEntry { key, dtype, shape, shard, bytes: size } in tf_import::list(&args.prefix)? {
            println!("{key}\t{dtype}\t{shape:?}\tshard {shard}\t{size} bytes");
        }
        return Ok(());
    }
    let out = args.output.expect("clap requires --output without --list");
    let bar = ProgressBar::new(0)
        .with_style(ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} tensors {elapsed}").expect("valid template"));
    bar.set_prefix("import");
    let start = std::time::Instant::now();
    let summary = tf_import::import(&args.prefix, args.preset, &out, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    let summary = summary?;
    eprintln!(
        "preset `{}` ({}): {} tensors, {} parameters; {} stored constants match MODEL.md section 5; {} key(s) ignored (object graph, optimizer); {:.2} s",
        summary.preset,
        if summary.detected { "detected from the keys" } else { "as given" },
        summary.tensors,
        summary.parameters,
        summary.constants_checked,
        summary.ignored.len(),
        start.elapsed().as_secs_f64()
    );
    for k in &summary.unknown {
        eprintln!("warning: key `{k}` is not part of the model and was skipped");
    }
    println!("{}", summary.output.display());
    Ok(())
}
