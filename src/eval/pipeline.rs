//! The streaming evaluation pipeline: a reader thread (this shard's records), scene builders
//! (decoding, grids, model inputs, truth), the model on the calling thread (in record order), a
//! metrics thread (the seven metrics per scene, the exact sums, an optional per-scene hook).
//! The stages are joined by bounded channels, so memory holds a few scenes whatever the number
//! of records, and a failure anywhere stops every stage.

use super::source::{count_records, file_sizes, plan, FileShare, Shard, ShareReader};
use crate::config::dims::{OUT, WAYPOINTS};
use crate::config::Preset;
use crate::error::{Error, Result};
use crate::io::{Inputs, Outputs};
use crate::metrics::{self, Aggregate, Prediction, SceneMetrics, Truth};
use crate::scene::{self, tfrecord, SceneSample};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;
use std::time::Instant;

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct Options {
    /// TFRecord files of WOMD `tf.Example`s (plain or gzip), in order.
    pub files: Vec<PathBuf>,
    /// The model's preset (its input grid).
    pub preset: Preset,
    /// Only the first `limit` records, counted across all files in order.
    pub limit: Option<usize>,
    /// This process's shard of the run (see [`super::source`] for the assignment).
    pub shard: Shard,
    /// Threads building scenes from records (at least 1).
    pub scene_threads: usize,
    /// Continue an interrupted run of the same options from its checkpoint (see
    /// [`super::progress`]): its records are read over, not evaluated, and its sums are the
    /// starting point.
    pub resume: Option<Resume>,
}

/// Where a resumed run starts: what an interrupted run of the same options had finished.
#[derive(Clone, Debug)]
pub struct Resume {
    /// This shard's records already evaluated, the first ones in shard order.
    pub records: usize,
    /// Their exact sums.
    pub aggregate: Aggregate,
}

/// What [`Hooks::checkpoint`] is given: a consistent cut of the run, the first `records` of
/// this shard's records scored (and handed to [`Hooks::scene`]), no other.
#[derive(Clone, Copy, Debug)]
pub struct Checkpoint<'a> {
    /// Records of this shard evaluated so far (a resumed run's included).
    pub records: usize,
    /// Their exact sums.
    pub aggregate: &'a Aggregate,
}

/// Where the run stands, reported between model passes.
#[derive(Clone, Debug, Default)]
pub struct Progress {
    /// Records through the model so far.
    pub records: usize,
    /// How far the reader is through this shard's files, in file bytes.
    pub bytes_done: u64,
    /// The size of this shard's files (the end of `bytes_done`).
    pub bytes_total: u64,
    /// The scenario the model just finished.
    pub scenario_id: String,
}

/// One evaluated scene, handed to [`Hooks::scene`] on the metrics thread.
pub struct ScoredScene<'a> {
    /// The record's `scenario/id`.
    pub scenario_id: &'a str,
    /// `[8,256,256]` probabilities.
    pub observed: &'a [f32],
    /// `[8,256,256]` probabilities.
    pub occluded: &'a [f32],
    /// `[8,256,256,2]` backward flow in cells.
    pub flow: &'a [f32],
    /// The scene's Waymo metrics.
    pub metrics: &'a SceneMetrics,
}

/// [`Hooks::scene`]: called with each scored scene.
pub type SceneHook<'a> = &'a mut (dyn FnMut(&ScoredScene) -> Result<()> + Send);
/// [`Hooks::checkpoint`]: called with a consistent cut of the run.
pub type CheckpointHook<'a> = &'a mut (dyn FnMut(&Checkpoint) -> Result<()> + Send);

/// Optional callbacks: `progress` on the calling thread after every model pass, `scene` on the
/// metrics thread for every scene in record order (an error stops the run), `checkpoint` on
/// the metrics thread every `checkpoint_every` scenes and when the run stops.
#[derive(Default)]
pub struct Hooks<'a> {
    /// Called on the calling thread after every model pass.
    pub progress: Option<&'a mut dyn FnMut(&Progress)>,
    /// Called on the metrics thread for every scene, in record order; an error stops the run.
    pub scene: Option<SceneHook<'a>>,
    /// Called on the metrics thread after every `checkpoint_every`-th scene (after its `scene`
    /// call) and once when the stage ends, also when another stage failed (but not after the
    /// metrics stage's own failure, which may have left a scene half handled): what it records
    /// lets a later run resume ([`Options::resume`]). An error stops the run.
    pub checkpoint: Option<CheckpointHook<'a>>,
    /// Scenes between checkpoints (0: only the final one).
    pub checkpoint_every: usize,
}

/// Seconds each stage spent working (not waiting on the others).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Busy {
    /// Reading and checking records (the reader thread).
    pub reading: f64,
    /// Building scenes, summed over the builder threads.
    pub scenes: f64,
    /// Running the model (the calling thread).
    pub model: f64,
    /// Scoring scenes (the metrics thread).
    pub metrics: f64,
}

/// The outcome of [`evaluate`].
#[derive(Clone, Debug)]
pub struct Report {
    /// The mergeable sums and counts of this shard's scenes.
    pub aggregate: Aggregate,
    /// Records evaluated.
    pub records: usize,
    /// This shard's part of each file it touched.
    pub shares: Vec<FileShare>,
    /// The sizes of all the run's files (what a part file records about the input).
    pub sizes: Vec<u64>,
    /// Bytes read from disk by this process (compressed bytes for gzip), counting included.
    pub bytes_read: u64,
    /// The size of the files this shard touched.
    pub bytes_total: u64,
    /// Seconds each stage spent working.
    pub busy: Busy,
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
    /// Number of scene-builder threads used.
    pub scene_threads: usize,
}

/// One record of this shard on its way to a scene builder.
struct Job {
    origin: Arc<str>,
    record: tfrecord::Record,
}

/// One scene's prediction and truth on its way to the metrics thread.
struct Scored {
    scenario_id: String,
    outputs: Outputs,
    truth: scene::Truth,
}

fn panicked(stage: &str) -> Error {
    Error::other("eval", format!("the {stage} thread panicked"))
}

/// Run `model` over this shard's records and score it with the occupancy-flow metrics.
///
/// `model` is called on the calling thread, once per scene (batch 1), in record order. Bad
/// input (a corrupt record, a missing feature) stops the run with an error naming the file and
/// record; the records before it have been evaluated, but the report is not returned.
pub fn evaluate(opts: &Options, model: &mut dyn FnMut(&Inputs) -> Result<Outputs>, hooks: Hooks) -> Result<Report> {
    let started = Instant::now();
    let builders = opts.scene_threads.max(1);
    let sizes = file_sizes(&opts.files)?;
    let shares = plan(&sizes, opts.shard.count).swap_remove(opts.shard.index.min(opts.shard.count.max(1) - 1));
    let bytes_total: u64 = shares.iter().map(|s| sizes[s.file]).sum();
    let read = AtomicU64::new(0);
    let done = AtomicU64::new(0);
    let Hooks { progress, scene: scene_hook, checkpoint, checkpoint_every } = hooks;
    let (skip, start) = match &opts.resume {
        Some(r) => (r.records, r.aggregate.clone()),
        None => (0, Aggregate::new(WAYPOINTS)),
    };
    let sink = ScoreSink { scene: scene_hook, checkpoint, every: checkpoint_every, records: skip, aggregate: start };

    std::thread::scope(|scope| {
        let (job_txs, job_rxs): (Vec<_>, Vec<_>) = (0..builders).map(|_| sync_channel::<Job>(1)).unzip();
        let (scene_txs, scene_rxs): (Vec<_>, Vec<_>) = (0..builders).map(|_| sync_channel::<Result<SceneSample>>(1)).unzip();
        let (pred_tx, pred_rx) = sync_channel::<Scored>(2);
        let (read, done, sizes, shares) = (&read, &done, &sizes, &shares);
        let reader = scope.spawn(move || read_records(opts, (shares, sizes), job_txs, read, done));
        let builder_threads: Vec<_> = job_rxs
            .into_iter()
            .zip(scene_txs)
            .map(|(jobs, tx)| scope.spawn(move || build_scenes(jobs, opts.preset, tx)))
            .collect();
        let scorer = scope.spawn(move || score(pred_rx, sink));

        // The model, on this thread, in record order.
        let mut progress = progress;
        let (mut model_result, mut model_busy, mut records) = (Ok(()), 0f64, skip);
        for seq in 0.. {
            // A closed channel means the reader and that builder are done: no more scenes.
            let Ok(sample) = scene_rxs[seq % builders].recv() else { break };
            let step = sample.and_then(|s| {
                let t = Instant::now();
                let outputs = model(&s.inputs).map_err(|e| Error::other(format!("model on scenario {}", s.scenario_id), e))?;
                model_busy += t.elapsed().as_secs_f64();
                Ok(Scored { scenario_id: s.scenario_id, outputs, truth: s.truth })
            });
            match step {
                Ok(scored) => {
                    records += 1;
                    let id = scored.scenario_id.clone();
                    if pred_tx.send(scored).is_err() {
                        break; // the scorer failed; its error is reported below
                    }
                    if let Some(p) = progress.as_mut() {
                        p(&Progress { records, bytes_done: done.load(Ordering::Relaxed), bytes_total, scenario_id: id });
                    }
                }
                Err(e) => {
                    model_result = Err(e);
                    break;
                }
            }
        }
        // After a failure the reader and builders may be blocked on full channels; dropping
        // the receivers lets them finish.
        drop(scene_rxs);
        drop(pred_tx);
        let scored = scorer.join().map_err(|_| panicked("metrics"))?;
        let mut scenes_busy = 0f64;
        for t in builder_threads {
            scenes_busy += t.join().map_err(|_| panicked("scene"))?;
        }
        let reading = reader.join().map_err(|_| panicked("reader"))?;
        model_result?;
        let reading = reading?;
        let (aggregate, metrics_busy) = scored?;
        if let Some(p) = progress.as_mut() {
            p(&Progress { records, bytes_done: bytes_total, bytes_total, scenario_id: String::new() });
        }
        Ok(Report {
            aggregate,
            records,
            shares: shares.clone(),
            sizes: sizes.clone(),
            bytes_read: read.load(Ordering::Relaxed),
            bytes_total,
            busy: Busy { reading, scenes: scenes_busy, model: model_busy, metrics: metrics_busy },
            seconds: started.elapsed().as_secs_f64(),
            scene_threads: builders,
        })
    })
}

/// Reader stage: this shard's records, in order, dealt round-robin to the builders. With a
/// limit, a shard first counts the records of the files before its own (their framing only)
/// to know where the limit falls. Returns the seconds spent reading.
fn read_records(
    opts: &Options,
    (shares, sizes): (&[FileShare], &[u64]),
    builders: Vec<SyncSender<Job>>,
    read: &AtomicU64,
    done: &AtomicU64,
) -> Result<f64> {
    let mut busy = 0f64;
    let mut seq = 0usize;
    // A resumed run's records: walked over (payloads seeked over where the file allows).
    let mut to_skip = opts.resume.as_ref().map_or(0, |r| r.records);
    // With a limit: the number of records in files [0, counted_to).
    let (mut before, mut counted_to) = (0usize, 0usize);
    let mut base = 0u64;
    'files: for share in shares {
        let path = &opts.files[share.file];
        let t = Instant::now();
        if let Some(limit) = opts.limit {
            while counted_to < share.file && before < limit {
                before += count_records(&opts.files[counted_to], limit - before, read)?;
                counted_to += 1;
            }
            if before >= limit {
                break;
            }
        }
        let origin: Arc<str> = path.display().to_string().into();
        let mut records = ShareReader::open(path, *share)?;
        if to_skip > 0 {
            to_skip -= records.skip_own(to_skip)?;
        }
        busy += t.elapsed().as_secs_f64();
        let outcome = loop {
            let t = Instant::now();
            let item = records.next_record();
            done.store(base + records.position().min(sizes[share.file]), Ordering::Relaxed);
            busy += t.elapsed().as_secs_f64();
            let record = match item {
                None => break Ok(true),
                Some(Err(e)) => break Err(Error::from(e)),
                Some(Ok(r)) => r,
            };
            if opts.limit.is_some_and(|l| before + record.index >= l) {
                break Ok(false);
            }
            if builders[seq % builders.len()].send(Job { origin: origin.clone(), record }).is_err() {
                break Ok(false); // the pipeline stopped
            }
            seq += 1;
        };
        read.fetch_add(records.bytes_read(), Ordering::Relaxed);
        if !outcome? {
            break 'files;
        }
        // The whole file was walked: its record count is known.
        before += records.records_seen();
        counted_to = share.file + 1;
        base += sizes[share.file];
    }
    Ok(busy)
}

/// Scene stage (one of several threads): decode each record, build its grids and model inputs,
/// in the order received. Returns the seconds spent building.
fn build_scenes(jobs: Receiver<Job>, preset: Preset, tx: SyncSender<Result<SceneSample>>) -> f64 {
    let mut busy = 0f64;
    for job in jobs {
        let t = Instant::now();
        let sample =
            scene::sample_from_record(&job.record.payload, job.record.index, preset).map_err(|e| e.with_origin(&*job.origin));
        drop(job);
        busy += t.elapsed().as_secs_f64();
        if tx.send(sample).is_err() {
            break;
        }
    }
    busy
}

/// The metrics stage's state: the sums so far and the hooks it calls.
struct ScoreSink<'a> {
    scene: Option<SceneHook<'a>>,
    checkpoint: Option<CheckpointHook<'a>>,
    every: usize,
    records: usize,
    aggregate: Aggregate,
}

impl ScoreSink<'_> {
    fn checkpoint(&mut self) -> Result<()> {
        match self.checkpoint.as_mut() {
            Some(c) => c(&Checkpoint { records: self.records, aggregate: &self.aggregate }),
            None => Ok(()),
        }
    }

    /// Score one scene, add it to the sums, hand it to the hooks.
    fn add(&mut self, s: &Scored) -> Result<()> {
        let (observed, occluded, flow) = (s.outputs.observed_occupancy(), s.outputs.occluded_occupancy(), s.outputs.flow());
        let t = &s.truth;
        let truth = Truth {
            observed_occupancy: &t.observed_occupancy.data,
            occluded_occupancy: &t.occluded_occupancy.data,
            flow_origin_occupancy: &t.flow_origin_occupancy.data,
            flow: &t.flow.data,
        };
        let pred = Prediction { observed_occupancy: &observed.data, occluded_occupancy: &occluded.data, flow: &flow.data };
        let m = metrics::scene_metrics(&pred, &truth, WAYPOINTS, OUT, OUT)
            .map_err(|e| Error::other(format!("metrics of scenario {}", s.scenario_id), e))?;
        // The hook first: a scene is counted only once it is handed on, so a checkpoint's sums
        // and what the hook wrote always hold the same scenes.
        if let Some(h) = self.scene.as_mut() {
            h(&ScoredScene {
                scenario_id: &s.scenario_id,
                observed: &observed.data,
                occluded: &occluded.data,
                flow: &flow.data,
                metrics: &m,
            })?;
        }
        self.aggregate.add(&m)?;
        self.records += 1;
        if self.every > 0 && self.records.is_multiple_of(self.every) {
            self.checkpoint()?;
        }
        Ok(())
    }
}

/// Metrics stage: score every scene, add it to the sums, hand it to the hooks; a last
/// checkpoint when the scenes stop coming (after a failure elsewhere too).
fn score(rx: Receiver<Scored>, mut sink: ScoreSink) -> Result<(Aggregate, f64)> {
    let mut busy = 0f64;
    for s in rx {
        let started = Instant::now();
        sink.add(&s)?;
        busy += started.elapsed().as_secs_f64();
    }
    sink.checkpoint()?;
    Ok((sink.aggregate, busy))
}
