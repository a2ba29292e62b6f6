//! `strajnet eval`: run the model over Waymo Open Motion TFRecords and score it with the
//! official occupancy-flow metrics, streaming; shardable over many processes and mergeable
//! (see docs/metrics.md).
//!
//! Three stages overlap, joined by bounded channels so memory does not grow with the number of
//! records: a reader thread (TFRecord reading, tf.Example decoding, grids and model inputs), the
//! model on the calling thread (the engine may own a GPU device), and a metrics thread (the seven
//! metrics per scene, the mergeable sums, the optional submission shard, the progress bar).

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::time::Instant;
use strajnet::config::dims::{OUT, WAYPOINTS};
use strajnet::config::{resolve_preset, Preset};
use strajnet::metrics::{self, Aggregate, Prediction, Truth};
use strajnet::scene::{self, tfrecord};
use strajnet::submit::{self, SubmissionHeader, SubmissionWriter};
use strajnet::weights::Weights;
use strajnet::{Backend, Model, ModelOptions};

/// Run the model over every record of the given TFRecord files (plain or gzip) and print the
/// seven Waymo occupancy-flow metrics (vehicles), overall and per waypoint: each scene's values
/// as the official function returns them, averaged over scenes; per waypoint, averaged over the
/// scenes where that waypoint counts.
///
/// Sharded: `--shard K/N` evaluates records K, K+N, K+2N, ... (counted across all files in the
/// order given, after --limit) and also writes its mergeable sums as JSON (--out-part);
/// `strajnet eval --merge PARTS...` combines all N parts into exactly the numbers one process
/// prints.
#[derive(clap::Args)]
#[command(after_help = "Each scene's seven metrics are computed as Waymo's compute_occupancy_flow_metrics computes them \
(vehicles); the printed values are their means over scenes, and per waypoint the means over the scenes where that \
waypoint counts. --shard K/N evaluates records K, K+N, ... (counted across all files in order, after --limit) and \
writes exact sums to --out-part; `strajnet eval --merge PARTS...` with all N parts prints exactly what one process \
prints. See docs/metrics.md.")]
pub struct Args {
    /// TFRecord files of WOMD `tf.Example`s (`tf_example/validation/...`), plain or gzip
    #[arg(required_unless_present = "merge")]
    pub records: Vec<PathBuf>,
    /// Weights (.safetensors or a TensorFlow checkpoint); default: the deterministic weights
    /// of --seed (for testing the pipeline, not meaningful scores)
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Seed of the deterministic weights used without --weights
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// cpu, gpu or auto (a hardware GPU if there is one, else the CPU)
    #[arg(long, default_value = "auto")]
    pub backend: String,
    /// GPU storage precision: f32 or f16 (see `strajnet run --help`).
    #[arg(long, default_value = "f32")]
    pub precision: strajnet::Precision,
    /// paper (256 grid) or challenge (512 grid); default: the weights file's, else paper
    #[arg(long)]
    pub preset: Option<String>,
    /// Only the first N records (counted across all files)
    #[arg(long)]
    pub limit: Option<usize>,
    /// Print one JSON object keyed by Waymo's metric names instead of a table
    #[arg(long)]
    pub json: bool,
    /// Evaluate every N-th record starting at K (0 <= K < N) and write a part file
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Where --shard writes its part [default: eval-part-K-of-N.json]
    #[arg(long, value_name = "FILE")]
    pub out_part: Option<PathBuf>,
    /// Merge part files written by --shard runs (all N of them) and print the metrics
    #[arg(long, num_args = 1.., value_name = "PARTS", conflicts_with_all = ["records", "shard", "submit"])]
    pub merge: Vec<PathBuf>,
    /// Also write a challenge submission shard of the predictions into DIR (needs
    /// --account-name and --method-name)
    #[arg(long, value_name = "DIR")]
    pub submit: Option<PathBuf>,
    /// Submission: the e-mail address registered at waymo.com/open
    #[arg(long, requires = "submit")]
    pub account_name: Option<String>,
    /// Submission: a short unique method name
    #[arg(long, requires = "submit")]
    pub method_name: Option<String>,
    /// Submission: the shard number among the 150 test shards [default: K of --shard, else 0]
    #[arg(long, requires = "submit")]
    pub submit_shard: Option<usize>,
    /// Threads building scenes from records [default: 1 with the CPU model, which uses every
    /// core; with a GPU, the cores less one, at most 8]
    #[arg(long)]
    pub scene_threads: Option<usize>,
}

/// What a part file records about the run, so that only parts of one run are merged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct RunInfo {
    records: Vec<String>,
    limit: Option<usize>,
    preset: String,
    weights: String,
}

#[derive(Debug, Serialize, Deserialize)]
struct Part {
    format: String,
    shard: usize,
    shards: usize,
    run: RunInfo,
    aggregate: Aggregate,
}

const PART_FORMAT: &str = "strajnet-eval-part/1";

fn parse_shard(s: &str) -> anyhow::Result<(usize, usize)> {
    let (k, n) = s.split_once('/').with_context(|| format!("--shard `{s}`: expected K/N, e.g. 3/16"))?;
    let (k, n): (usize, usize) = (
        k.trim().parse().with_context(|| format!("--shard `{s}`: K is not a number"))?,
        n.trim().parse().with_context(|| format!("--shard `{s}`: N is not a number"))?,
    );
    if n == 0 || k >= n {
        bail!("--shard `{s}`: need 0 <= K < N");
    }
    Ok((k, n))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.merge.is_empty() {
        return merge(&args);
    }
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let (k, n) = shard.unwrap_or((0, 1));
    let explicit = args.preset.as_deref().map(str::parse::<Preset>).transpose()?;
    let backend: Backend = args.backend.parse()?;
    let (weights, weights_name) = match &args.weights {
        Some(p) => {
            let from_file = Weights::peek_preset(p)?;
            let preset = resolve_preset(explicit, from_file, None)?;
            (Weights::load(p, Some(preset))?, p.display().to_string())
        }
        None => {
            let preset = resolve_preset(explicit, None, None)?;
            eprintln!("note: no --weights; using the deterministic weights of seed {} (scores are not meaningful)", args.seed);
            (Weights::deterministic(preset, args.seed), format!("deterministic seed {}", args.seed))
        }
    };
    let preset = weights.preset;
    let parameters = weights.parameter_count();
    let model = Model::load(weights, &ModelOptions { backend, precision: args.precision, ..Default::default() })?;
    let mut engine = model.session()?;
    let run_info = RunInfo {
        records: args.records.iter().map(|p| p.display().to_string()).collect(),
        limit: args.limit,
        preset: preset.name().into(),
        weights: weights_name,
    };

    // The records of this shard, for the progress bar: a quick pass over the framing.
    let total = count_records(&args.records, args.limit)?;
    let mine = (0..total).filter(|g| g % n == k).count();
    let bar = ProgressBar::new(mine as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} records  {per_sec}  ETA {eta}  {msg}")
            .expect("valid template"),
    );
    eprintln!("evaluating {mine} of {total} record(s) on {} (preset {preset})", model.describe());

    let submission = match &args.submit {
        Some(dir) => {
            let header = SubmissionHeader {
                account_name: args.account_name.clone().context("--submit needs --account-name")?,
                unique_method_name: args.method_name.clone().context("--submit needs --method-name")?,
                num_model_parameters: submit::format_parameter_count(parameters),
                ..Default::default()
            };
            Some(SubmissionWriter::new(dir, header, args.submit_shard.unwrap_or(k))?)
        }
        None => None,
    };

    let builders = args.scene_threads.unwrap_or(if model.is_gpu() {
        std::thread::available_parallelism().map_or(1, |c| c.get().saturating_sub(1)).clamp(1, 8)
    } else {
        1 // the CPU model already uses every core
    });
    if builders == 0 {
        bail!("--scene-threads must be at least 1");
    }

    // Builder i gets records i, i + W, i + 2W, ... of this shard and hands its scenes back on its
    // own one-slot channel; the model takes them round-robin, so they arrive in record order and
    // at most a few scenes are in flight per builder.
    let started = Instant::now();
    let (job_txs, job_rxs): (Vec<_>, Vec<_>) = (0..builders).map(|_| sync_channel::<Job>(1)).unzip();
    let (scene_txs, scene_rxs): (Vec<_>, Vec<_>) =
        (0..builders).map(|_| sync_channel::<anyhow::Result<scene::SceneSample>>(1)).unzip();
    let (pred_tx, pred_rx) = sync_channel::<Scored>(2);
    let (records, limit) = (args.records.clone(), args.limit);
    let reader = std::thread::spawn(move || read_records(&records, limit, (k, n), job_txs));
    let builder_threads: Vec<_> =
        job_rxs.into_iter().zip(scene_txs).map(|(jobs, tx)| std::thread::spawn(move || build_scenes(jobs, preset, tx))).collect();
    let metrics_bar = bar.clone();
    let scorer = std::thread::spawn(move || score(pred_rx, submission, metrics_bar));

    // The model, on this thread, in record order. A failure anywhere stops the pipeline:
    // dropping a channel end makes the stages before and after it finish.
    let mut model_result = Ok(());
    let mut model_busy = 0f64;
    for seq in 0.. {
        // A closed channel means the reader and that builder are done: no more scenes.
        let Ok(sample) = scene_rxs[seq % builders].recv() else { break };
        let step = sample.and_then(|s| {
            let t = Instant::now();
            let out = engine.run(&s.inputs).with_context(|| format!("model on scenario {}", s.scenario_id))?;
            model_busy += t.elapsed().as_secs_f64();
            Ok(Scored {
                scenario_id: s.scenario_id,
                observed: out.observed_occupancy().data,
                occluded: out.occluded_occupancy().data,
                flow: out.flow().data,
                truth: s.truth,
            })
        });
        match step {
            Ok(scored) => {
                if pred_tx.send(scored).is_err() {
                    break; // the scorer failed; its error is reported below
                }
            }
            Err(e) => {
                model_result = Err(e);
                break;
            }
        }
    }
    drop(scene_rxs);
    drop(pred_tx);
    let agg = scorer.join().expect("metrics thread panicked");
    // After a failure the reader and builders may be blocked on full channels; the receivers
    // are gone now, so they finish.
    let scenes_busy: f64 = builder_threads.into_iter().map(|t| t.join().expect("scene thread panicked")).sum();
    let read_result = reader.join().expect("reader thread panicked");
    bar.finish_and_clear();
    model_result?;
    read_result?;
    let (agg, submitted, metrics_busy) = agg?;
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "evaluated {} record(s) in {secs:.1} s ({:.2} records/s); busy: scenes {scenes_busy:.1} s ({builders} thread(s)), model {model_busy:.1} s, metrics {metrics_busy:.1} s",
        agg.scenes,
        agg.scenes as f64 / secs.max(1e-9)
    );
    if let Some(path) = submitted {
        eprintln!("wrote submission shard {}", path.display());
    }

    if shard.is_some() {
        let path = args.out_part.clone().unwrap_or_else(|| PathBuf::from(format!("eval-part-{k}-of-{n}.json")));
        let part = Part { format: PART_FORMAT.into(), shard: k, shards: n, run: run_info, aggregate: agg.clone() };
        std::fs::write(&path, serde_json::to_string_pretty(&part)?).with_context(|| path.display().to_string())?;
        eprintln!("wrote part {k}/{n} to {} (merge all parts with `strajnet eval --merge`)", path.display());
    }
    print_summary(&agg, args.json)
}

/// One scene's prediction and truth on its way to the metrics thread.
struct Scored {
    scenario_id: String,
    observed: Vec<f32>,
    occluded: Vec<f32>,
    flow: Vec<f32>,
    truth: scene::Truth,
}

fn print_summary(agg: &Aggregate, json: bool) -> anyhow::Result<()> {
    super::metrics::print_summary(&agg.summary(), json)
}

/// Count the records of the files (up to `limit`) by reading their framing.
fn count_records(files: &[PathBuf], limit: Option<usize>) -> anyhow::Result<usize> {
    let mut total = 0;
    for f in files {
        for rec in tfrecord::open(f)? {
            if limit.is_some_and(|l| total >= l) {
                return Ok(total);
            }
            rec.map_err(strajnet::Error::from).with_context(|| format!("counting the records of {}", f.display()))?;
            total += 1;
        }
    }
    Ok(total)
}

/// One record of this shard on its way to a scene builder.
struct Job {
    origin: String,
    record: tfrecord::Record,
}

/// Reader stage: the records of this shard, in order, dealt round-robin to the builders (the
/// other shards' records are read, not built).
fn read_records(
    files: &[PathBuf],
    limit: Option<usize>,
    (k, n): (usize, usize),
    builders: Vec<SyncSender<Job>>,
) -> anyhow::Result<()> {
    let (mut global, mut seq) = (0usize, 0usize);
    for f in files {
        for rec in tfrecord::open(f)? {
            if limit.is_some_and(|l| global >= l) {
                return Ok(());
            }
            let record = rec.map_err(strajnet::Error::from).with_context(|| f.display().to_string())?;
            global += 1;
            if (global - 1) % n != k {
                continue;
            }
            if builders[seq % builders.len()].send(Job { origin: f.display().to_string(), record }).is_err() {
                return Ok(()); // the pipeline stopped
            }
            seq += 1;
        }
    }
    Ok(())
}

/// Scene stage (one of several threads): decode each record, build its grids and model inputs,
/// in the order received. Returns the time spent building.
fn build_scenes(jobs: Receiver<Job>, preset: Preset, tx: SyncSender<anyhow::Result<scene::SceneSample>>) -> f64 {
    let mut busy = 0f64;
    for job in jobs {
        let t = Instant::now();
        let sample = scene::sample_from_record(&job.record.payload, job.record.index, preset)
            .map_err(anyhow::Error::from)
            .with_context(|| job.origin.clone());
        busy += t.elapsed().as_secs_f64();
        if tx.send(sample).is_err() {
            break;
        }
    }
    busy
}

/// Metrics stage: score every scene, add it to the sums and the submission, tick the bar.
fn score(
    rx: Receiver<Scored>,
    mut submission: Option<SubmissionWriter>,
    bar: ProgressBar,
) -> anyhow::Result<(Aggregate, Option<PathBuf>, f64)> {
    let mut agg = Aggregate::new(WAYPOINTS);
    let mut busy = 0f64;
    for s in rx {
        let started = Instant::now();
        let t = &s.truth;
        let truth = Truth {
            observed_occupancy: &t.observed_occupancy.data,
            occluded_occupancy: &t.occluded_occupancy.data,
            flow_origin_occupancy: &t.flow_origin_occupancy.data,
            flow: &t.flow.data,
        };
        let pred = Prediction { observed_occupancy: &s.observed, occluded_occupancy: &s.occluded, flow: &s.flow };
        let m = metrics::scene_metrics(&pred, &truth, WAYPOINTS, OUT, OUT)
            .with_context(|| format!("metrics of scenario {}", s.scenario_id))?;
        agg.add(&m)?;
        if let Some(w) = submission.as_mut() {
            w.add(&s.scenario_id, &s.observed, &s.occluded, &s.flow)?;
        }
        busy += started.elapsed().as_secs_f64();
        bar.set_message(s.scenario_id);
        bar.inc(1);
    }
    let submitted = submission.map(|w| w.finish()).transpose()?;
    Ok((agg, submitted, busy))
}

/// `--merge`: combine the parts of one sharded run.
fn merge(args: &Args) -> anyhow::Result<()> {
    let mut parts = Vec::new();
    for p in &args.merge {
        let text = std::fs::read_to_string(p).with_context(|| p.display().to_string())?;
        let part: Part = serde_json::from_str(&text).with_context(|| format!("{}: not an eval part file", p.display()))?;
        if part.format != PART_FORMAT {
            bail!("{}: format `{}`, expected `{PART_FORMAT}`", p.display(), part.format);
        }
        part.aggregate.validate(&p.display().to_string())?;
        parts.push((p, part));
    }
    let (first_path, first) = (&parts[0].0, &parts[0].1);
    let n = first.shards;
    let mut seen = vec![None; n];
    for (p, part) in &parts {
        if part.shards != n {
            bail!("{} is a part of {} shards, {} of {n}", p.display(), part.shards, first_path.display());
        }
        if part.run != first.run {
            bail!("{} and {} come from different runs:\n  {:?}\n  {:?}", p.display(), first_path.display(), part.run, first.run);
        }
        if part.shard >= n {
            bail!("{}: shard {} of {n}", p.display(), part.shard);
        }
        if let Some(other) = seen[part.shard].replace(p) {
            bail!("shard {}/{n} is given twice: {} and {}", part.shard, other.display(), p.display());
        }
    }
    let missing: Vec<String> = (0..n).filter(|&i| seen[i].is_none()).map(|i| format!("{i}/{n}")).collect();
    if !missing.is_empty() {
        bail!("missing part(s) {} (a merge needs all {n})", missing.join(", "));
    }
    // The sums are exact, so the order of the parts does not matter.
    let mut agg = Aggregate::new(first.aggregate.waypoints);
    for (_, part) in &parts {
        agg.merge(&part.aggregate)?;
    }
    eprintln!("merged {n} part(s): {} scene(s)", agg.scenes);
    print_summary(&agg, args.json)
}
