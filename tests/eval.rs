//! `strajnet eval` end to end on the golden TFRecord (CPU backend, deterministic weights):
//! a sharded run merged equals the single-process run exactly, the submission shard holds the
//! evaluated scenarios, and bad input is a named error. Two records keep it to a few forward
//! passes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes").join(name)
}

fn eval(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_strajnet")).arg("eval").args(args).output().unwrap()
}

fn ok(out: Output) -> String {
    assert!(out.status.success(), "eval failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("strajnet-eval-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn sharded_and_merged_equals_one_process() {
    let dir = tmp("shards");
    let rec = golden("womd-synth.tfrecord.gz");
    let rec = rec.to_str().unwrap();
    let sub = dir.join("submission");
    let common = [rec, "--backend", "cpu", "--limit", "2", "--json"];

    let single = ok(eval(
        &[&common[..], &["--submit", sub.to_str().unwrap(), "--account-name", "a@b.c", "--method-name", "test"]].concat(),
    ));
    let single: serde_json::Value = serde_json::from_str(&single).unwrap();
    assert_eq!(single["scenes"], 2);
    assert_eq!(single["num_waypoints_with_observed_occupancy"], 16);
    for name in ["vehicles_observed_auc", "vehicles_flow_epe", "vehicles_flow_warped_occupancy_iou"] {
        assert!(single[name].as_f64().unwrap().is_finite(), "{name}");
    }

    // Two shards, merged in the "wrong" order: the same numbers, bit for bit.
    let parts: Vec<PathBuf> = (0..2).map(|k| dir.join(format!("part-{k}.json"))).collect();
    for (k, part) in parts.iter().enumerate() {
        let shard = format!("{k}/2");
        let out = ok(eval(&[&common[..], &["--shard", &shard, "--out-part", part.to_str().unwrap()]].concat()));
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["scenes"], 1, "shard {shard} evaluates one of the two records");
    }
    let merged = ok(eval(&["--merge", parts[1].to_str().unwrap(), parts[0].to_str().unwrap(), "--json"]));
    let merged: serde_json::Value = serde_json::from_str(&merged).unwrap();
    assert_eq!(merged, single, "merged shards differ from the single-process run");

    // A merge needs every part exactly once.
    let out = eval(&["--merge", parts[0].to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing part(s) 1/2"));
    let out = eval(&["--merge", parts[0].to_str().unwrap(), parts[0].to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("given twice"));

    // The submission shard holds the two evaluated scenarios.
    let files: Vec<PathBuf> = std::fs::read_dir(&sub).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let s = strajnet::submit::read_submission(&files[0]).unwrap();
    let ids: Vec<String> = s.scenario_predictions.iter().map(|p| p.scenario_id.clone().unwrap()).collect();
    assert_eq!(ids, ["0248922f6360c618", "3d63edc20a45a9d5"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_input_is_a_named_error() {
    let out = eval(&[golden("bad/badcrc.tfrecord.gz").to_str().unwrap(), "--backend", "cpu"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("badcrc.tfrecord.gz") && err.contains("record 0"), "{err}");
    // Decoding fails inside the pipeline (a missing feature): a named error, no hang.
    let out = eval(&[golden("bad/missing-feature.tfrecord.gz").to_str().unwrap(), "--backend", "cpu", "--scene-threads", "2"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("missing-feature.tfrecord.gz") && err.contains("state/past/x"), "{err}");
    // A Scenario record (the `scenario/` files) that Waymo's converter refuses (its SDC index
    // names a track the cut file lacks) is named as such.
    let out = eval(&[golden("scenario/motion_data_one_scenario-cut.tfrecord.gz").to_str().unwrap(), "--backend", "cpu"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("motion_data_one_scenario-cut.tfrecord.gz: record 0: Scenario: `sdc_track_index` is 82"), "{err}");
    let out = eval(&[golden("womd-synth.tfrecord.gz").to_str().unwrap(), "--shard", "2/2"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("need 0 <= K < N"));
    let out = eval(&["--merge", golden("metrics.json").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an eval part file"));
}

/// A good record followed by a bad one: the first is evaluated, then the run stops with the
/// second's error (the pipeline's threads all finish).
#[test]
fn failure_after_good_records_stops_the_pipeline() {
    use strajnet::scene::tfrecord;
    let dir = tmp("mixed");
    let path = dir.join("mixed.tfrecord");
    let good = tfrecord::open(&golden("womd-synth.tfrecord.gz")).unwrap().next().unwrap().unwrap();
    let bad = tfrecord::open(&golden("bad/missing-feature.tfrecord.gz")).unwrap().next().unwrap().unwrap();
    let mut bytes = Vec::new();
    tfrecord::write_record(&mut bytes, &good.payload).unwrap();
    tfrecord::write_record(&mut bytes, &bad.payload).unwrap();
    std::fs::write(&path, bytes).unwrap();
    let progress = dir.join("progress.json");
    let out = eval(&[path.to_str().unwrap(), "--backend", "cpu", "--progress", progress.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("record 1") && err.contains("state/past/x"), "{err}");
    // The record before the bad one is recorded as done: the progress file is named.
    assert!(err.contains("progress.json") && err.contains("--resume"), "{err}");
    let p = strajnet::eval::ProgressFile::read(&progress).unwrap();
    assert_eq!((p.records, p.aggregate.scenes), (1, 1));
    let _ = std::fs::remove_dir_all(dir);
}
