//! `strajnet scene`: Waymo Open Motion TFRecords (`tf.Example` or `Scenario` records) to a scene
//! file (model inputs and ground truth).

use anyhow::Context;
use std::path::PathBuf;
use std::time::Instant;
use strajnet::config::Preset;
use strajnet::scene::{self, scenefile::SceneFileWriter, tfrecord, SceneBatch};

const AFTER_HELP: &str = "\
The output is a valid `strajnet run` input:
  input.ogm (U8 [B,G,G,11,2]), input.map_image, input.vec_flow, input.actors, input.occl_actors (F32),
plus the vehicle truth of the 8 waypoints on the 256 grid:
  truth.observed_occupancy, truth.occluded_occupancy, truth.flow_origin_occupancy (U8 [B,8,256,256]),
  truth.flow (F32 [B,8,256,256,2]),
the map raster's RGB bytes scene.map_rgb (U8 [B,256,256,3]), and the metadata `scenario_ids`
(JSON list in batch order) and `strajnet.preset`. G is 256 (paper) or 512 (challenge).
With --all and an uncompressed output, the records are read twice (checked and their ids read,
then converted) and each scene is written in place as it is built, so memory stays small; with
a `.gz` output every scene is held in memory until the file is written.";

#[derive(clap::Args)]
#[command(after_help = AFTER_HELP)]
pub struct Args {
    /// TFRecord file of WOMD records, `tf.Example`s (`tf_example/` files) or `Scenario` protos
    /// (`scenario/` files), detected per record (`.gz` or plain; gzip is detected by its magic bytes)
    pub records: PathBuf,
    /// The record to convert (0-based)
    #[arg(long, default_value_t = 0, conflicts_with = "all")]
    pub index: usize,
    /// Convert every record of the file, batched in file order
    #[arg(long)]
    pub all: bool,
    /// Output safetensors file (a `.gz` name is gzip-compressed)
    #[arg(short, long)]
    pub output: PathBuf,
    /// Model preset whose input grid to build: paper (256) or challenge (512)
    #[arg(long, default_value = "paper")]
    pub preset: Preset,
}

/// Records decoded in parallel at a time with --all.
fn chunk_size() -> usize {
    2 * rayon::current_num_threads().max(1)
}

fn spinner(template: &str) -> indicatif::ProgressBar {
    indicatif::ProgressBar::new_spinner().with_style(indicatif::ProgressStyle::with_template(template).expect("a valid template"))
}

/// Convert every record in order, a chunk at a time in parallel, handing each scene to `sink`.
fn convert_all(
    args: &Args,
    bar: &indicatif::ProgressBar,
    mut sink: impl FnMut(&scene::SceneSample) -> strajnet::Result<()>,
) -> anyhow::Result<usize> {
    use rayon::prelude::*;
    let mut records = tfrecord::open(&args.records)?;
    let mut n = 0;
    loop {
        let mut chunk = Vec::with_capacity(chunk_size());
        for rec in records.by_ref().take(chunk_size()) {
            chunk.push(rec.map_err(strajnet::Error::from)?);
        }
        if chunk.is_empty() {
            return Ok(n);
        }
        let samples: Vec<_> = chunk
            .par_iter()
            .map(|r| {
                scene::sample_from_record(&r.payload, r.index, args.preset).map_err(|e| e.with_origin(args.records.display()))
            })
            .collect::<Result<_, _>>()?;
        for s in &samples {
            sink(s)?;
        }
        n += chunk.len();
        bar.inc(chunk.len() as u64);
        bar.set_message(samples.last().map(|s| s.scenario_id.clone()).unwrap_or_default());
    }
}

/// `--all` to an uncompressed file: a first pass checks the framing of every record and reads
/// the scenario ids, so the file can be laid out and each scene written in place.
fn all_streamed(args: &Args) -> anyhow::Result<(usize, Vec<String>)> {
    let check = spinner("{spinner} checking {pos} records  {per_sec}  {elapsed}");
    let mut ids = Vec::new();
    for rec in tfrecord::open(&args.records)? {
        let rec = rec.map_err(strajnet::Error::from)?;
        ids.push(scene::record_scenario_id(&rec.payload, rec.index).with_context(|| args.records.display().to_string())?);
        check.inc(1);
    }
    check.finish_and_clear();
    if ids.is_empty() {
        anyhow::bail!("{}: no records", args.records.display());
    }
    let bar = indicatif::ProgressBar::new(ids.len() as u64).with_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} records  {per_sec}  ETA {eta}  {msg}")
            .expect("a valid template"),
    );
    let mut writer = SceneFileWriter::create(&args.output, args.preset, &ids)?;
    let result = convert_all(args, &bar, |s| writer.push(s)).and_then(|n| {
        writer.finish()?;
        Ok(n)
    });
    bar.finish_and_clear();
    // On an error the writer's temporary file is removed and an older file of the name stays.
    result.map(|n| (n, ids))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let start = Instant::now();
    let gz = args.output.extension().is_some_and(|e| e == "gz");
    let (read, ids, built) = if args.all && !gz {
        let (n, ids) = all_streamed(&args)?;
        (n, ids, start.elapsed().as_secs_f64())
    } else {
        let mut batch = SceneBatch::new(args.preset);
        let mut read = 0usize;
        if args.all {
            // A compressed file is written at the end: the scenes wait in memory.
            let bar = spinner("{spinner} {pos} records  {per_sec}  {elapsed}  {msg}");
            read = convert_all(&args, &bar, |s| batch.push(s))?;
            bar.finish_and_clear();
            if batch.is_empty() {
                anyhow::bail!("{}: no records", args.records.display());
            }
        } else {
            // Check every record up to the chosen one (framing and CRCs), decode only that one.
            for rec in tfrecord::open(&args.records)? {
                let rec = rec.map_err(strajnet::Error::from)?;
                read += 1;
                if rec.index == args.index {
                    let sample = scene::sample_from_record(&rec.payload, rec.index, args.preset)
                        .map_err(|e| e.with_origin(args.records.display()))?;
                    batch.push(&sample)?;
                    break;
                }
            }
            if batch.is_empty() {
                anyhow::bail!("{}: has {read} records, no record {}", args.records.display(), args.index);
            }
        }
        let built = start.elapsed().as_secs_f64();
        let ids = batch.scenario_ids().to_vec();
        batch.write(&args.output)?; // its errors name the file
        (read, ids, built)
    };
    let total = start.elapsed().as_secs_f64();
    let n = ids.len();
    let shown = if n <= 4 { ids.join(", ") } else { format!("{}, ... {}", ids[..3].join(", "), ids[n - 1]) };
    println!("wrote {n} scene(s) [{shown}] to {} (preset {}, grid {})", args.output.display(), args.preset, args.preset.grid());
    if args.all && !gz {
        println!(
            "{read} record(s) read twice (checked, then built and written) in {total:.3} s ({:.2} records/s)",
            n as f64 / total.max(1e-9)
        );
    } else {
        println!(
            "{read} record(s) read, {n} built in {built:.3} s ({:.2} records/s), {total:.3} s with writing",
            n as f64 / built.max(1e-9)
        );
    }
    Ok(())
}
