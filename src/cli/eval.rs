//! `strajnet eval`: run the model over Waymo Open Motion TFRecords and score it with the
//! official occupancy-flow metrics, streaming; shardable over many processes and mergeable
//! (see docs/metrics.md). The pipeline, the shard assignment and the part files are
//! `strajnet::eval`; this is argument parsing, the weights, the progress bar and printing.

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use strajnet::config::Preset;
use strajnet::eval::{self, Hooks, Options, Part, ProgressFile, Resume, RunInfo, RunKey, ScoredScene, Shard};
use strajnet::submit::{self, SubmissionHeader, SubmissionWriter};
use strajnet::Backend;

/// Run the model over every record of the given TFRecord files (plain or gzip) and print the
/// seven Waymo occupancy-flow metrics (vehicles), overall and per waypoint: each scene's values
/// as the official function returns them, averaged over scenes; per waypoint, averaged over the
/// scenes where that waypoint counts.
///
/// Sharded: `--shard K/N` evaluates shard K of N (whole files balanced by size when there are
/// at least N files, else every n-th record of a file shared by n processes) and also writes
/// its mergeable sums as JSON (--out-part); `strajnet eval --merge PARTS...` combines all N
/// parts into exactly the numbers one process prints.
#[derive(clap::Args)]
#[command(after_help = "Each scene's seven metrics are computed as Waymo's compute_occupancy_flow_metrics computes them \
(vehicles); the printed values are their means over scenes, and per waypoint the means over the scenes where that \
waypoint counts. --shard K/N evaluates shard K of N: with at least N files, whole files balanced by size; with fewer, \
each file is shared by some processes, which take every n-th record and seek over the others' payloads (gzip files \
are read through). It writes exact sums to --out-part; `strajnet eval --merge PARTS...` with all N parts prints \
exactly what one process prints. A run records its progress (the records done and their exact sums, the submission's length) in a progress file every --checkpoint-every scenes and when it stops; killed or failed, the same command with --resume continues it and ends exactly as an uninterrupted run (a changed input, preset or weights file is refused). See docs/metrics.md.")]
pub struct Args {
    /// TFRecord files of WOMD records, `tf.Example`s (`tf_example/validation/...`) or `Scenario`
    /// protos (`scenario/validation/...`), detected per record; plain or gzip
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
    /// paper (256 grid) or challenge (512 grid); default: the weights file's, else paper
    #[arg(long)]
    pub preset: Option<String>,
    /// Only the first N records (counted across all files, in order)
    #[arg(long)]
    pub limit: Option<usize>,
    /// Print one JSON object keyed by Waymo's metric names instead of a table
    #[arg(long)]
    pub json: bool,
    /// Evaluate shard K of N (0 <= K < N) and write a part file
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
    /// Continue an interrupted run of the same command from its progress file (a run records
    /// its progress as it goes; without --resume a leftover progress file is an error)
    #[arg(long)]
    pub resume: bool,
    /// The progress file [default: strajnet-eval-progress-XXXXXXXX.json in the current
    /// directory, XXXXXXXX a digest of the arguments]; removed when the run completes
    #[arg(long, value_name = "FILE")]
    pub progress: Option<PathBuf>,
    /// Record the progress every N scenes (and when the run stops); 0: only when it stops
    #[arg(long, value_name = "N", default_value_t = 16)]
    pub checkpoint_every: usize,
    #[command(flatten)]
    pub engine: super::common::EngineArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.merge.is_empty() {
        return merge(&args);
    }
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    let explicit = args.preset.as_deref().map(str::parse::<Preset>).transpose()?;
    let backend: Backend = args.backend.parse()?;
    if args.weights.is_none() {
        eprintln!("note: no --weights; using the deterministic weights of seed {} (scores are not meaningful)", args.seed);
    }
    let weights = super::common::load_weights(args.weights.as_ref(), explicit, args.seed, None)?;
    let weights_name = args.weights.as_ref().map_or(format!("deterministic seed {}", args.seed), |p| p.display().to_string());
    let (preset, parameters) = (weights.preset, weights.parameter_count());
    let header = match &args.submit {
        Some(_) => Some(SubmissionHeader {
            account_name: args.account_name.clone().context("--submit needs --account-name")?,
            unique_method_name: args.method_name.clone().context("--submit needs --method-name")?,
            num_model_parameters: submit::format_parameter_count(parameters),
            ..Default::default()
        }),
        None => None,
    };
    let shard_or_all = shard.unwrap_or(Shard::ALL);
    let submit_shard = args.submit_shard.unwrap_or(shard_or_all.index);
    let key = RunKey {
        run: RunInfo {
            records: args.records.iter().map(|p| p.display().to_string()).collect(),
            sizes: eval::file_sizes(&args.records)?,
            limit: args.limit,
            preset: preset.name().into(),
            weights: weights_name,
        },
        shard: shard_or_all,
        modified: eval::progress::modification_times(&args.records)?,
        weights_digest: eval::progress::weights_digest(&weights),
        submission: args
            .submit
            .as_ref()
            .zip(header.as_ref())
            .map(|(dir, h)| format!("{} shard {submit_shard}: {h:?}", dir.display())),
    };
    let progress_path = args.progress.clone().unwrap_or_else(|| PathBuf::from(key.default_file_name()));
    let resumed = resume_point(&args, &key, &progress_path)?;

    let model = args.engine.load_model(weights, backend)?;
    let mut session = model.session()?;
    let scene_threads = args.scene_threads.unwrap_or(if model.is_gpu() {
        std::thread::available_parallelism().map_or(1, |c| c.get().saturating_sub(1)).clamp(1, 8)
    } else {
        1 // the CPU model already uses every core
    });
    if scene_threads == 0 {
        bail!("--scene-threads must be at least 1");
    }
    let resume = resumed.as_ref().map(|p| Resume { records: p.records, aggregate: p.aggregate.clone() });
    let opts = Options { files: args.records.clone(), preset, limit: args.limit, shard: shard_or_all, scene_threads, resume };
    let submission = match (&args.submit, header) {
        (Some(dir), Some(h)) => open_submission(dir, h, submit_shard, resumed.as_ref())?,
        _ => None,
    };

    eprintln!("evaluating shard {} of {} file(s) on {} (preset {preset})", opts.shard, opts.files.len(), model.describe());
    let run = Recorder { key: &key, path: &progress_path };
    let report = evaluate_recorded(&opts, &mut session, submission, &run, args.checkpoint_every);
    let (report, submission) = match report {
        Ok(r) => r,
        Err(e) => {
            if progress_path.exists() {
                eprintln!(
                    "note: the progress so far is in {}; run the same command with --resume to continue",
                    progress_path.display()
                );
            }
            return Err(e);
        }
    };
    finish(&args, shard, &key, report, submission, &run)
}

/// The progress of an interrupted run to continue, if `--resume` asks for it; a leftover
/// progress file without `--resume` is an error naming it, never silently reused or replaced.
fn resume_point(args: &Args, key: &RunKey, path: &std::path::Path) -> anyhow::Result<Option<ProgressFile>> {
    if !path.exists() {
        if args.resume {
            eprintln!("note: no progress file {} to resume: starting from the first record", path.display());
        }
        return Ok(None);
    }
    if !args.resume {
        bail!(
            "{} holds the progress of an interrupted run of this evaluation: run the same command with --resume to continue it, or delete the file to start again",
            path.display()
        );
    }
    let p = ProgressFile::read(path)?;
    p.check_key(key, path)?;
    eprintln!("resuming from {}: {} record(s) of shard {} done", path.display(), p.records, key.shard);
    Ok(Some(p))
}

/// The submission shard: a new one, or the interrupted run's partial file cut back to its
/// checkpoint. A shard already moved into place (a run killed after its last checkpoint and
/// the move) is checked to hold exactly the recorded scenarios and left as it is.
fn open_submission(
    dir: &std::path::Path,
    header: SubmissionHeader,
    shard: usize,
    resumed: Option<&ProgressFile>,
) -> anyhow::Result<Option<SubmissionWriter>> {
    let Some(progress) = resumed.and_then(|p| p.submission.as_ref()) else {
        return Ok(Some(SubmissionWriter::new(dir, header, shard)?));
    };
    let done = dir.join(submit::shard_file_name(shard));
    let partial = dir.join(format!(".{}.partial", submit::shard_file_name(shard)));
    if !partial.exists() && done.exists() {
        let mut ids: Vec<String> =
            submit::read_submission(&done)?.scenario_predictions.into_iter().filter_map(|p| p.scenario_id).collect();
        ids.sort();
        if ids == progress.scenario_ids {
            eprintln!("note: submission shard {} is complete already", done.display());
            return Ok(None);
        }
        bail!("{}: holds other scenarios than the progress file records; delete both to start again", done.display());
    }
    Ok(Some(SubmissionWriter::resume(dir, header, shard, progress)?))
}

/// Where and for what run the progress is recorded.
struct Recorder<'a> {
    key: &'a RunKey,
    path: &'a std::path::Path,
}

/// The pipeline with the progress bar, the submission hook and the checkpoints; returns the
/// report and the (unfinished) submission writer.
fn evaluate_recorded(
    opts: &Options,
    session: &mut strajnet::Session,
    submission: Option<SubmissionWriter>,
    run: &Recorder,
    every: usize,
) -> anyhow::Result<(eval::Report, Option<SubmissionWriter>)> {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {bytes}/{total_bytes}  {msg}")
            .expect("valid template"),
    );
    let started = std::time::Instant::now();
    let mut on_progress = |p: &eval::Progress| {
        bar.set_length(p.bytes_total);
        bar.set_position(p.bytes_done);
        let rate = p.records as f64 / started.elapsed().as_secs_f64().max(1e-9);
        bar.set_message(format!("{} records  {rate:.2}/s  {}", p.records, p.scenario_id));
    };
    // Both hooks run on the metrics thread, one after the other.
    let submission = std::sync::Mutex::new(submission);
    let mut on_scene = |s: &ScoredScene| -> strajnet::Result<()> {
        match submission.lock().expect("not poisoned").as_mut() {
            Some(w) => w.add(s.scenario_id, s.observed, s.occluded, s.flow),
            None => Ok(()),
        }
    };
    let mut on_checkpoint = |c: &eval::Checkpoint| -> strajnet::Result<()> {
        if c.records == 0 {
            return Ok(()); // nothing to resume from
        }
        let sub = submission.lock().expect("not poisoned").as_mut().map(SubmissionWriter::checkpoint).transpose()?;
        ProgressFile {
            format: eval::PROGRESS_FORMAT.into(),
            key: run.key.clone(),
            records: c.records,
            aggregate: c.aggregate.clone(),
            submission: sub,
        }
        .write(run.path)
    };
    let hooks = Hooks {
        progress: Some(&mut on_progress),
        scene: Some(&mut on_scene),
        checkpoint: Some(&mut on_checkpoint),
        checkpoint_every: every,
    };
    let report = eval::evaluate(opts, &mut |inputs| session.run(inputs), hooks);
    bar.finish_and_clear();
    Ok((report?, submission.into_inner().expect("not poisoned")))
}

/// After the last record: the submission moved into place, the part written, the summary
/// printed, and only then the progress file removed.
fn finish(
    args: &Args,
    shard: Option<Shard>,
    key: &RunKey,
    report: eval::Report,
    submission: Option<SubmissionWriter>,
    run: &Recorder,
) -> anyhow::Result<()> {
    let b = &report.busy;
    eprintln!(
        "evaluated {} record(s) in {:.1} s ({:.2} records/s); read {} of {} bytes ({:.1} %); busy: reading {:.1} s, scenes {:.1} s ({} thread(s)), model {:.1} s, metrics {:.1} s",
        report.records,
        report.seconds,
        report.records as f64 / report.seconds.max(1e-9),
        report.bytes_read,
        report.bytes_total,
        100.0 * report.bytes_read as f64 / report.bytes_total.max(1) as f64,
        b.reading,
        b.scenes,
        report.scene_threads,
        b.model,
        b.metrics,
    );
    if let Some(w) = submission {
        eprintln!("wrote submission shard {}", w.finish()?.display());
    }
    if let Some(shard) = shard {
        let path =
            args.out_part.clone().unwrap_or_else(|| PathBuf::from(format!("eval-part-{}-of-{}.json", shard.index, shard.count)));
        let part = Part {
            format: eval::PART_FORMAT.into(),
            shard: shard.index,
            shards: shard.count,
            run: key.run.clone(),
            shares: report.shares.clone(),
            records: report.records,
            bytes_read: report.bytes_read,
            aggregate: report.aggregate.clone(),
        };
        part.write(&path)?;
        eprintln!("wrote part {shard} to {} (merge all parts with `strajnet eval --merge`)", path.display());
    }
    print_summary(&report.aggregate, args.json)?;
    if run.path.exists() {
        std::fs::remove_file(run.path)
            .with_context(|| format!("removing the finished run's progress file {}", run.path.display()))?;
    }
    Ok(())
}

fn print_summary(agg: &strajnet::metrics::Aggregate, json: bool) -> anyhow::Result<()> {
    super::metrics::print_summary(&agg.summary(), json)
}

/// `--merge`: combine the parts of one sharded run.
fn merge(args: &Args) -> anyhow::Result<()> {
    let mut parts = Vec::new();
    for p in &args.merge {
        parts.push((p.display().to_string(), Part::read(p)?));
    }
    let agg = eval::merge(&parts)?;
    let bytes: u64 = parts.iter().map(|(_, p)| p.bytes_read).sum();
    eprintln!("merged {} part(s): {} scene(s), {bytes} bytes read in all", parts.len(), agg.scenes);
    print_summary(&agg, args.json)
}
