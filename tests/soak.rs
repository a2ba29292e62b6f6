//! Soak: memory stays flat over long runs. One CPU `Session` runs many forward passes, and many
//! records go through the scene pipeline and the metrics; after the first (warm-up) iterations
//! the process's anonymous resident memory (the heap and every allocation) may move by at most
//! 2 MB. File-backed pages (the test binary's code) are left out: the kernel may reclaim them
//! at any time (this machine's DAMON-based reclaim dropped VmRSS by 36 MB in the middle of a run
//! that allocated nothing new), which says nothing about the engine. The short runs are part of the default
//! tests; the long ones (200 passes, 1,000 records) are ignored by default:
//!
//! ```sh
//! cargo test --release --test soak -- --ignored --nocapture
//! ```
//!
//! The tests of this binary run one at a time (a lock), so each measures only itself.

mod common;

use std::sync::Mutex;
use strajnet::config::dims::{OUT, WAYPOINTS};
use strajnet::metrics::{scene_metrics, Aggregate, Prediction, Truth};
use strajnet::scene::{sample_from_record, tfrecord};
use strajnet::tensors::TensorFile;
use strajnet::{Backend, Inputs, Model, ModelOptions, Preset};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Anonymous resident memory of this process (`RssAnon`) and its whole resident set (`VmRSS`),
/// in bytes.
fn rss() -> (u64, u64) {
    (common::proc_status_bytes("RssAnon:"), common::proc_status_bytes("VmRSS:"))
}

/// Run `step` `n` times and check that the anonymous RSS after each of the iterations past
/// `warm` stays within `SLACK` of the others; prints the figures (VmRSS too).
fn flat(what: &str, n: usize, warm: usize, mut step: impl FnMut(usize)) {
    const SLACK: u64 = 2 << 20;
    let (start, start_all) = rss();
    let mut after = Vec::with_capacity(n);
    for i in 0..n {
        step(i);
        after.push(rss());
    }
    let range = |v: &mut dyn Iterator<Item = u64>| v.fold((u64::MAX, 0), |(lo, hi), x| (lo.min(x), hi.max(x)));
    let (lo, hi) = range(&mut after[warm..].iter().map(|r| r.0));
    let (lo_all, hi_all) = range(&mut after[warm..].iter().map(|r| r.1));
    println!(
        "{what}: {n} iterations; anonymous RSS {} kB before, {} kB after {warm} warm-up iterations, then {}..{} kB \
         (spread {} kB), {} kB at the end; VmRSS {} kB before, then {}..{} kB",
        start / 1024,
        after[warm - 1].0 / 1024,
        lo / 1024,
        hi / 1024,
        (hi - lo) / 1024,
        after[n - 1].0 / 1024,
        start_all / 1024,
        lo_all / 1024,
        hi_all / 1024
    );
    assert!(
        hi - lo <= SLACK,
        "{what}: anonymous RSS moved by {} kB after the warm-up (at most {} kB)",
        (hi - lo) / 1024,
        SLACK / 1024
    );
}

fn example_inputs() -> Inputs {
    let f = TensorFile::open(format!("{}/data/example-scene.safetensors.gz", env!("CARGO_MANIFEST_DIR"))).unwrap();
    Inputs::from_file(&f).unwrap()
}

fn cpu_session_soak(passes: usize, warm: usize) {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let model = Model::load(
        strajnet::weights::Weights::deterministic(Preset::Paper, 1),
        &ModelOptions { backend: Backend::Cpu, ..Default::default() },
    )
    .unwrap();
    let mut session = model.session().unwrap();
    let inputs = example_inputs();
    let first = session.run(&inputs).unwrap().logits;
    flat("CPU session, forward passes", passes, warm, |_| {
        let out = session.run(&inputs).unwrap();
        assert_eq!(out.logits, first, "every pass gives the same logits");
    });
}

fn scene_and_metrics_soak(records: usize, warm: usize) {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes/womd-synth.tfrecord.gz");
    let payloads: Vec<Vec<u8>> = tfrecord::open(&path).unwrap().map(|r| r.unwrap().payload).collect();
    let mut agg = Aggregate::new(WAYPOINTS);
    let half = vec![0.5f32; WAYPOINTS * OUT * OUT];
    flat("scene pipeline and metrics, records", records, warm, |i| {
        let s = sample_from_record(&payloads[i % payloads.len()], i, Preset::Paper).unwrap();
        let t = &s.truth;
        let truth = Truth {
            observed_occupancy: &t.observed_occupancy.data,
            occluded_occupancy: &t.occluded_occupancy.data,
            flow_origin_occupancy: &t.flow_origin_occupancy.data,
            flow: &t.flow.data,
        };
        let pred = Prediction { observed_occupancy: &half, occluded_occupancy: &t.occluded_occupancy.data, flow: &t.flow.data };
        agg.add(&scene_metrics(&pred, &truth, WAYPOINTS, OUT, OUT).unwrap()).unwrap();
    });
    assert_eq!(agg.scenes, records as u64);
}

#[test]
fn cpu_session_memory_is_flat_short() {
    cpu_session_soak(14, 6);
}

#[test]
#[ignore = "200 forward passes (minutes); run with --ignored"]
fn cpu_session_memory_is_flat_200_passes() {
    cpu_session_soak(200, 10);
}

#[test]
fn scene_pipeline_and_metrics_memory_is_flat_short() {
    scene_and_metrics_soak(90, 30);
}

#[test]
#[ignore = "1,000 records (a minute or two); run with --ignored"]
fn scene_pipeline_and_metrics_memory_is_flat_1000_records() {
    scene_and_metrics_soak(1000, 30);
}
