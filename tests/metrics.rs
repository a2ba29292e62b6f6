//! The occupancy-flow metrics against the official tools' values (tests/golden/scenes/
//! metrics.json, computed by Waymo's `compute_occupancy_flow_metrics`), the official flow warp
//! (`warped_flow_origin_occupancy`), and the expected values of Waymo's
//! `occupancy_flow_metrics_test.py`.
//!
//! The golden files use the tools' names and shapes (`pred/observed_occupancy [8,256,256,1]`,
//! truth `waypoints/vehicles/*` of record-<i>-grids); they are mapped onto the CLI's tensor names
//! (`output.*`, `truth.*`, batch axis first, trailing 1 dropped) and read back through the same
//! code the `metrics` command uses.

use strajnet::metrics::{self, auc, epe, iou, warp, Aggregate, Metric, PredictionBatch, TruthBatch};
use strajnet::tensors::{TensorFile, TensorWriter};

const TOL: f64 = 1e-5;
const N: usize = 256 * 256;

fn golden(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes").join(name)
}

fn expected() -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(golden("metrics.json")).unwrap()).unwrap()
}

/// The truth of record `i` under the CLI's names, as U8 `[1,8,256,256]` / F32 `[1,8,256,256,2]`.
struct Record {
    truth_obs: Vec<u8>,
    truth_occ: Vec<u8>,
    truth_origin: Vec<u8>,
    truth_flow: Vec<f32>,
}

fn record(i: usize) -> Record {
    let f = TensorFile::open(golden(&format!("record-{i}-grids.safetensors.gz"))).unwrap();
    let u8_of = |name: &str| {
        let (shape, data) = f.u8(&format!("waypoints/vehicles/{name}")).unwrap();
        assert_eq!(shape, vec![8, 256, 256, 1]);
        data
    };
    let flow = f.f32("waypoints/vehicles/flow").unwrap();
    assert_eq!(flow.shape, vec![8, 256, 256, 2]);
    Record {
        truth_obs: u8_of("observed_occupancy"),
        truth_occ: u8_of("occluded_occupancy"),
        truth_origin: u8_of("flow_origin_occupancy"),
        truth_flow: flow.data,
    }
}

const GRID: [usize; 4] = [1, 8, 256, 256];
const FLOW: [usize; 5] = [1, 8, 256, 256, 2];

/// A prediction + truth file pair in the CLI's layout, parsed back through the CLI's readers.
fn batches(rec: &Record, obs: &[f32], occ: &[f32], flow: &[f32]) -> (PredictionBatch, TruthBatch) {
    let mut w = TensorWriter::new();
    w.f32("output.observed_occupancy", &GRID, obs)
        .f32("output.occluded_occupancy", &GRID, occ)
        .f32("output.flow", &FLOW, flow)
        .u8("truth.observed_occupancy", &GRID, &rec.truth_obs)
        .u8("truth.occluded_occupancy", &GRID, &rec.truth_occ)
        .u8("truth.flow_origin_occupancy", &GRID, &rec.truth_origin)
        .f32("truth.flow", &FLOW, &rec.truth_flow);
    let file = TensorFile::from_bytes(&w.to_bytes().unwrap(), "test").unwrap();
    let pred = PredictionBatch::from_file(&file).unwrap();
    let truth = TruthBatch::from_file(&file, Some(pred.batch())).unwrap();
    (pred, truth)
}

/// Compare one case with its metrics.json entry; prints the largest difference per metric
/// (scene value and per-waypoint values together).
fn check_case(label: &str, rec: &Record, obs: &[f32], occ: &[f32], flow: &[f32], want: &serde_json::Value) {
    let (pred, truth) = batches(rec, obs, occ, flow);
    let got = metrics::scene_metrics(&pred.scene(0), &truth.scene(0), 8, 256, 256).unwrap();
    let mut worst = [0f64; 7];
    for m in Metric::ALL {
        let w = want[m.name()].as_f64().unwrap();
        let d = (f64::from(got.get(m)) - w).abs();
        let worst = &mut worst[m.index()];
        *worst = worst.max(d);
        assert!(d <= TOL, "{label} {}: got {} want {w}", m.name(), got.get(m));
        let list = want["per_waypoint"][m.short_name()].as_array().unwrap();
        assert_eq!(list.len(), 8);
        for (k, w) in list.iter().enumerate() {
            match (got.per_waypoint[k][m.index()], w.as_f64()) {
                (Some(g), Some(w)) => {
                    let d = (f64::from(g) - w).abs();
                    *worst = worst.max(d);
                    assert!(d <= TOL, "{label} {} waypoint {k}: got {g} want {w}", m.name());
                }
                (None, None) => {}
                (g, w) => panic!("{label} {} waypoint {k}: got {g:?} want {w:?}", m.name()),
            }
        }
    }
    for (i, inc) in metrics::Inclusion::ALL.iter().enumerate() {
        assert_eq!(u64::from(got.counts[i]), want[inc.count_name()].as_u64().unwrap(), "{label} {}", inc.count_name());
    }
    let text: Vec<String> = Metric::ALL.iter().map(|m| format!("{} {:.1e}", m.short_name(), worst[m.index()])).collect();
    println!("{label}: max |diff| {}", text.join(", "));
}

fn as_f32(v: &[u8]) -> Vec<f32> {
    v.iter().map(|&b| b as f32).collect()
}

#[test]
fn golden_random_predictions_and_official_warp() {
    let exp = expected();
    for i in 0..2 {
        let rec = record(i);
        let p = TensorFile::open(golden(&format!("metrics-{i}.safetensors.gz"))).unwrap();
        let obs = p.f32("pred/observed_occupancy").unwrap().data;
        let occ = p.f32("pred/occluded_occupancy").unwrap().data;
        let flow = p.f32("pred/flow").unwrap().data;
        check_case(&format!("record {i} random"), &rec, &obs, &occ, &flow, &exp["records"][i.to_string()]["random"]);

        // The official warp, exactly.
        let official = p.f32("warped_flow_origin_occupancy").unwrap().data;
        let origin = as_f32(&rec.truth_origin);
        let mut differing = 0;
        for k in 0..8 {
            let got = warp::flow_warp(&origin[k * N..][..N], &flow[2 * k * N..][..2 * N], 256, 256);
            differing += got.iter().zip(&official[k * N..][..N]).filter(|(a, b)| a != b).count();
        }
        assert_eq!(differing, 0, "record {i}: warped origin occupancy differs from the official one");
    }
}

#[test]
fn golden_truth_all_zero_and_zero_logits_cases() {
    let exp = expected();
    for i in 0..3 {
        let rec = record(i);
        let want = &exp["records"][i.to_string()];
        let (obs, occ) = (as_f32(&rec.truth_obs), as_f32(&rec.truth_occ));
        check_case(&format!("record {i} truth"), &rec, &obs, &occ, &rec.truth_flow, &want["truth"]);
        let zeros = vec![0f32; 8 * N];
        let zero_flow = vec![0f32; 16 * N];
        check_case(&format!("record {i} all_zero"), &rec, &zeros, &zeros, &zero_flow, &want["all_zero"]);
        let halves = vec![0.5f32; 8 * N];
        check_case(&format!("record {i} zero_logits"), &rec, &halves, &halves, &zero_flow, &want["zero_logits"]);
    }
}

#[test]
fn aggregate_over_scenes_is_the_mean_of_scene_values() {
    // Records 0 and 1 "random" as two scenes: overall = mean of the two official scene values;
    // per waypoint = mean over the scenes where that waypoint counted (both, here).
    let exp = expected();
    let mut agg = Aggregate::new(8);
    for i in 0..2 {
        let rec = record(i);
        let p = TensorFile::open(golden(&format!("metrics-{i}.safetensors.gz"))).unwrap();
        let (pred, truth) = batches(
            &rec,
            &p.f32("pred/observed_occupancy").unwrap().data,
            &p.f32("pred/occluded_occupancy").unwrap().data,
            &p.f32("pred/flow").unwrap().data,
        );
        agg.add(&metrics::scene_metrics(&pred.scene(0), &truth.scene(0), 8, 256, 256).unwrap()).unwrap();
    }
    let s = agg.summary();
    assert_eq!(s.scenes, 2);
    assert_eq!(s.counts, [16, 16, 16]);
    for m in Metric::ALL {
        let r = |i: usize| exp["records"][i.to_string()]["random"].clone();
        let want = (r(0)[m.name()].as_f64().unwrap() + r(1)[m.name()].as_f64().unwrap()) / 2.0;
        assert!((s.get(m) - want).abs() <= TOL, "{}: {} vs {want}", m.name(), s.get(m));
        for k in 0..8 {
            let wk = |i: usize| r(i)["per_waypoint"][m.short_name()][k].as_f64().unwrap();
            let want = (wk(0) + wk(1)) / 2.0;
            assert!((s.per_waypoint[k][m.index()].unwrap() - want).abs() <= TOL);
        }
    }
}

#[test]
fn metrics_command_json_matches_golden() {
    let exp = expected();
    let rec = record(0);
    let p = TensorFile::open(golden("metrics-0.safetensors.gz")).unwrap();
    let dir = std::env::temp_dir().join(format!("strajnet-metrics-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (pred_path, truth_path) = (dir.join("pred.safetensors"), dir.join("truth.safetensors"));
    TensorWriter::new()
        .f32("output.observed_occupancy", &GRID, &p.f32("pred/observed_occupancy").unwrap().data)
        .f32("output.occluded_occupancy", &GRID, &p.f32("pred/occluded_occupancy").unwrap().data)
        .f32("output.flow", &FLOW, &p.f32("pred/flow").unwrap().data)
        .write(&pred_path)
        .unwrap();
    TensorWriter::new()
        .u8("truth.observed_occupancy", &GRID, &rec.truth_obs)
        .u8("truth.occluded_occupancy", &GRID, &rec.truth_occ)
        .u8("truth.flow_origin_occupancy", &GRID, &rec.truth_origin)
        .f32("truth.flow", &FLOW, &rec.truth_flow)
        .write(&truth_path)
        .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_strajnet"))
        .args(["metrics", pred_path.to_str().unwrap(), truth_path.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let want = &exp["records"]["0"]["random"];
    for m in Metric::ALL {
        let (g, w) = (got[m.name()].as_f64().unwrap(), want[m.name()].as_f64().unwrap());
        assert!((g - w).abs() <= TOL, "{}: {g} vs {w}", m.name());
    }

    // Bad input is a named error: the prediction file given as truth lacks `truth.*`.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_strajnet"))
        .args(["metrics", pred_path.to_str().unwrap(), pred_path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("truth.observed_occupancy"));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_inputs_are_named_errors() {
    let zeros = vec![0u8; 8 * N];
    let grid = vec![0f32; 8 * N];
    let flow = vec![0f32; 16 * N];
    let base = || {
        let mut w = TensorWriter::new();
        w.f32("output.observed_occupancy", &GRID, &grid)
            .f32("output.occluded_occupancy", &GRID, &grid)
            .f32("output.flow", &FLOW, &flow)
            .u8("truth.observed_occupancy", &GRID, &zeros)
            .u8("truth.occluded_occupancy", &GRID, &zeros)
            .u8("truth.flow_origin_occupancy", &GRID, &zeros)
            .f32("truth.flow", &FLOW, &flow);
        w
    };
    let parse = |w: &TensorWriter| -> Result<(), String> {
        let f = TensorFile::from_bytes(&w.to_bytes().unwrap(), "t").unwrap();
        let p = PredictionBatch::from_file(&f).map_err(|e| e.to_string())?;
        TruthBatch::from_file(&f, Some(p.batch())).map_err(|e| e.to_string())?;
        Ok(())
    };
    assert!(parse(&base()).is_ok());

    let mut nan = grid.clone();
    nan[12345] = f32::NAN;
    let cases: Vec<(&str, TensorWriter)> = vec![
        ("output.observed_occupancy", {
            let mut w = base();
            w.f32("output.observed_occupancy", &GRID, &nan);
            w
        }),
        ("output.flow", {
            let mut w = base();
            w.f32("output.flow", &[1, 8, 256, 256], &grid);
            w
        }),
        ("truth.flow", {
            let mut w = base();
            w.f32("truth.flow", &[2, 8, 256, 256, 2], &[flow.clone(), flow.clone()].concat());
            w
        }),
        ("output.occluded_occupancy", {
            let mut w = base();
            let mut g = grid.clone();
            g[7] = 1.5;
            w.f32("output.occluded_occupancy", &GRID, &g);
            w
        }),
        ("truth.occluded_occupancy", {
            let mut w = base();
            let mut z = zeros.clone();
            z[3] = 2;
            w.u8("truth.occluded_occupancy", &GRID, &z);
            w
        }),
        ("truth.flow_origin_occupancy", {
            let mut w = base();
            w.f32("truth.flow_origin_occupancy", &[1, 8, 128, 128], &grid[..8 * 128 * 128]);
            w
        }),
    ];
    for (name, w) in cases {
        let e = parse(&w).expect_err(name);
        assert!(e.contains(name), "error for {name} does not name it: {e}");
    }
    // A missing tensor.
    let f = TensorFile::from_bytes(&TensorWriter::new().f32("output.observed_occupancy", &GRID, &grid).to_bytes().unwrap(), "t")
        .unwrap();
    let e = PredictionBatch::from_file(&f).unwrap_err().to_string();
    assert!(e.contains("output.occluded_occupancy"), "{e}");
}

/// Waymo's occupancy_flow_metrics_test.py, with its expected values and tolerances.
mod waymo_unit_tests {
    use super::*;

    /// An `h` x `w` grid with ones in rows r0..r1, columns c0..c1.
    fn patch(h: usize, w: usize, rows: std::ops::Range<usize>, cols: std::ops::Range<usize>) -> Vec<f32> {
        let mut g = vec![0f32; h * w];
        for r in rows {
            for c in cols.clone() {
                g[r * w + c] = 1.0;
            }
        }
        g
    }

    fn near(got: f32, want: f32, err: f32) {
        assert!((got - want).abs() <= err, "got {got}, want {want} +- {err}");
    }

    /// The tests use a batch of 2 identical 100x100 images; the metrics see one long grid.
    fn twice(g: &[f32]) -> Vec<f32> {
        [g, g].concat()
    }

    #[test]
    fn soft_iou() {
        let z = vec![0f32; 2 * 100 * 100];
        let o = vec![1f32; 2 * 100 * 100];
        near(iou::soft_iou(&z, &z), 0.0, 1e-3);
        near(iou::soft_iou(&o, &o), 1.0, 1e-3);
        near(iou::soft_iou(&z, &o), 0.0, 1e-3);
        let t = twice(&patch(100, 100, 10..20, 10..20));
        near(iou::soft_iou(&t, &z), 0.0, 1e-3);
        near(iou::soft_iou(&t, &twice(&patch(100, 100, 30..40, 30..40))), 0.0, 1e-3);
        near(iou::soft_iou(&t, &twice(&patch(100, 100, 15..25, 10..20))), 0.333, 1e-3);
        let linear: Vec<f32> = t.iter().map(|v| v / 2.0 + 0.25).collect();
        near(iou::soft_iou(&t, &linear), 0.029, 1e-3);
    }

    #[test]
    fn occupancy_auc() {
        let z = vec![0f32; 2 * 100 * 100];
        let o = vec![1f32; 2 * 100 * 100];
        near(auc::pr_auc(&z, &z), 0.0, 1e-3);
        near(auc::pr_auc(&o, &o), 1.0, 1e-3);
        near(auc::pr_auc(&z, &o), 0.0, 1e-3);
        let t = twice(&patch(100, 100, 10..20, 10..20));
        near(auc::pr_auc(&t, &z), 0.01, 1e-3);
        near(auc::pr_auc(&t, &twice(&patch(100, 100, 30..40, 30..40))), 0.009, 1e-3);
        near(auc::pr_auc(&t, &twice(&patch(100, 100, 15..25, 10..20))), 0.26404, 1e-3);
        let linear: Vec<f32> = t.iter().map(|v| v / 2.0 + 0.25).collect();
        near(auc::pr_auc(&t, &linear), 1.0, 1e-3);
    }

    #[test]
    fn flow_epe() {
        let z = vec![0f32; 4 * 100 * 100 * 2];
        let o = vec![1f32; 4 * 100 * 100 * 2];
        near(epe::flow_epe(&z, &z), 0.0, 1e-3);
        near(epe::flow_epe(&o, &o), 0.0, 1e-3);
        let t: Vec<f32> = (0..4 * 10 * 10).flat_map(|_| [3.0, -4.0]).collect();
        near(epe::flow_epe(&t, &vec![0.0; t.len()]), 5.0, 1e-3);
    }

    /// `test_compute_occupancy_flow_metrics` as it stood before Waymo disabled the warp (the
    /// expected values of the version with tensorflow_graphics): two 20x20 boxes with 25 %
    /// overlap, occluded = 0.2 x observed, flow origin = the true box, true flow 0.5, predicted
    /// flow 3.5 everywhere. Its batch of 4 identical images scores the same as one.
    #[test]
    fn compute_occupancy_flow_metrics() {
        let t = patch(256, 256, 100..120, 100..120);
        let p = patch(256, 256, 110..130, 110..130);
        let rep = |g: &[f32], s: f32| -> Vec<f32> { (0..8).flat_map(|_| g.iter().map(move |v| v * s)).collect() };
        let (t_obs, p_obs, t_occ, p_occ) = (rep(&t, 1.0), rep(&p, 1.0), rep(&t, 0.2), rep(&p, 0.2));
        let true_flow = vec![0.5f32; 8 * N * 2];
        let pred_flow = vec![3.5f32; 8 * N * 2];
        let truth = metrics::Truth {
            observed_occupancy: &t_obs,
            occluded_occupancy: &t_occ,
            flow_origin_occupancy: &t_obs,
            flow: &true_flow,
        };
        let pred = metrics::Prediction { observed_occupancy: &p_obs, occluded_occupancy: &p_occ, flow: &pred_flow };
        let m = metrics::scene_metrics(&pred, &truth, 8, 256, 256).unwrap();
        near(m.get(Metric::ObservedAuc), 0.07, 0.01);
        near(m.get(Metric::OccludedAuc), 0.07, 0.01);
        near(m.get(Metric::ObservedIou), 0.14, 0.01);
        near(m.get(Metric::OccludedIou), 0.02, 0.01);
        near(m.get(Metric::FlowEpe), 4.24, 0.01);
        near(m.get(Metric::FlowWarpedOccupancyAuc), 0.13, 0.01);
        near(m.get(Metric::FlowWarpedOccupancyIou), 0.10, 0.01);
        assert_eq!(m.counts, [8, 8, 8]);
    }
}

/// The inclusion rules where the goldens (8/8/8 everywhere) cannot tell: waypoints without
/// occupancy, and flow needing occupancy at k and k-1 of the same kind.
#[test]
fn waypoint_inclusion_rules() {
    let (k, n) = (5, 16); // 5 waypoints of 4x4 cells
                          // Observed at waypoints 0, 1, 3, 4; occluded at 2 and 3 only.
    let mut obs = vec![0f32; k * n];
    let mut occ = vec![0f32; k * n];
    for w in [0, 1, 3, 4] {
        obs[w * n + 5] = 1.0;
    }
    for w in [2, 3] {
        occ[w * n + 9] = 1.0;
    }
    let flow = vec![0f32; k * n * 2];
    let truth = metrics::Truth { observed_occupancy: &obs, occluded_occupancy: &occ, flow_origin_occupancy: &obs, flow: &flow };
    let pred = metrics::Prediction { observed_occupancy: &obs, occluded_occupancy: &occ, flow: &flow };
    let m = metrics::scene_metrics(&pred, &truth, k, 4, 4).unwrap();
    let counted = |metric: Metric| -> Vec<usize> { (0..k).filter(|&w| m.per_waypoint[w][metric.index()].is_some()).collect() };
    assert_eq!(counted(Metric::ObservedAuc), [0, 1, 3, 4]);
    assert_eq!(counted(Metric::OccludedIou), [2, 3]);
    // Flow: 0 (observed now and at -1), 1 (observed at 0 and 1), 3 (occluded at 2 and 3),
    // 4 (observed at 3 and 4); not 2 (observed at 1 but not at 2; occluded at 2 but not at 1).
    assert_eq!(counted(Metric::FlowEpe), [0, 1, 3, 4]);
    assert_eq!(m.counts, [4, 2, 4]);
    // Perfect occupancy: AUC and IoU 1; no true motion: EPE 0 over no cells.
    assert_eq!(m.get(Metric::ObservedAuc), 1.0);
    assert_eq!(m.get(Metric::OccludedIou), 1.0);
    assert_eq!(m.get(Metric::FlowEpe), 0.0);

    // No occupancy at all: every metric is 0 and no waypoint counts.
    let zeros = vec![0f32; k * n];
    let empty =
        metrics::Truth { observed_occupancy: &zeros, occluded_occupancy: &zeros, flow_origin_occupancy: &zeros, flow: &flow };
    let m = metrics::scene_metrics(&pred, &empty, k, 4, 4).unwrap();
    assert_eq!(m.values, [0.0; 7]);
    assert_eq!(m.counts, [0, 0, 0]);
}
