//! The scene pipeline against the goldens of tests/golden/scenes (official Waymo grids, the
//! STrajNet authors' preprocessing) and its bad files.

use std::path::PathBuf;
use std::sync::OnceLock;
use strajnet::config::Preset;
use strajnet::scene::grids::{AgentBoxes, AgentType, GridConfig, Who};
use strajnet::scene::{self, inputs, raster, tfrecord, womd, Scene};
use strajnet::tensors::{DType, TensorFile};

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes").join(name)
}

/// The three records' payloads, read once.
fn payloads() -> &'static Vec<Vec<u8>> {
    static P: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    P.get_or_init(|| tfrecord::open(&golden("womd-synth.tfrecord.gz")).unwrap().map(|r| r.unwrap().payload).collect())
}

fn womd(i: usize) -> Scene {
    womd::decode(&payloads()[i], i).unwrap()
}

fn grids_file(i: usize) -> TensorFile {
    TensorFile::open(golden(&format!("record-{i}-grids.safetensors.gz"))).unwrap()
}

fn inputs_file(i: usize) -> TensorFile {
    TensorFile::open(golden(&format!("record-{i}-inputs.safetensors.gz"))).unwrap()
}

fn u8_of(f: &TensorFile, name: &str, shape: &[usize]) -> Vec<u8> {
    let (s, v) = f.u8(name).unwrap();
    assert_eq!(s, shape, "{name}");
    v
}

fn f32_of(f: &TensorFile, name: &str, shape: &[usize]) -> Vec<f32> {
    let a = f.f32(name).unwrap();
    assert_eq!(a.shape, shape, "{name}");
    a.data
}

fn diff_u8(a: &[u8], b: &[u8]) -> usize {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).filter(|(x, y)| x != y).count()
}

/// Values of `a` and `b` further apart than `tol`.
fn diff_f32(a: &[f32], b: &[f32], tol: f32) -> usize {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).filter(|(x, y)| (*x - *y).abs().partial_cmp(&tol).is_none_or(|o| o.is_gt())).count()
    // NaN counts as a mismatch
}

/// Rows [o, o+n) and columns [o, o+n) of a `[G, G, rest...]` tensor.
fn crop<T: Copy>(v: &[T], g: usize, o: usize, n: usize) -> Vec<T> {
    let per = v.len() / (g * g);
    let mut out = Vec::with_capacity(n * n * per);
    for r in o..o + n {
        out.extend_from_slice(&v[(r * g + o) * per..(r * g + o + n) * per]);
    }
    out
}

#[test]
fn reads_three_records_from_gzip() {
    assert_eq!(payloads().len(), 3);
    let ids: Vec<String> = (0..3).map(|i| womd(i).frame.scenario_id).collect();
    assert_eq!(ids, ["0248922f6360c618", "3d63edc20a45a9d5", "17947e2ff5815a06"]);
    let sdc: Vec<usize> = (0..3).map(|i| womd(i).frame.ego).collect();
    assert_eq!(sdc, [9, 19, 8]);
}

#[test]
fn grids_equal_official_waymo_grids() {
    let cfg = GridConfig::DEFAULT;
    let (h, w) = (256, 256);
    let mut total = 0;
    for i in 0..3 {
        let g = grids_file(i);
        let boxes = AgentBoxes::recorded(&womd(i));
        let steps: Vec<i32> = {
            let t = g.get("timestep/all_flow_steps").unwrap();
            assert_eq!(t.dtype, DType::I32);
            t.bytes.chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().unwrap())).collect()
        };
        assert_eq!(steps, (0..9).map(|k| 10 * k).collect::<Vec<_>>());
        let mut report = Vec::new();
        for ty in AgentType::ALL {
            let t = ty.name();
            let occ = |steps: std::ops::Range<usize>, who: Who| boxes.occupancy(&cfg, ty, &steps.collect::<Vec<_>>(), who);
            let cases = [
                ("past_occupancy", occ(0..10, Who::All), 10),
                ("current_occupancy", occ(10..11, Who::All), 1),
                ("future_observed_occupancy", occ(11..91, Who::Observed), 80),
                ("future_occluded_occupancy", occ(11..91, Who::Occluded), 80),
            ];
            for (name, ours, n) in cases {
                let name = format!("timestep/{t}/{name}");
                let d = diff_u8(&ours, &u8_of(&g, &name, &[h, w, n]));
                report.push((name, d));
            }
            let flow_steps: Vec<usize> = (0..9).map(|k| 10 + 10 * k).collect();
            let name = format!("timestep/{t}/all_flow_at_steps");
            let d = diff_f32(&boxes.flow(&cfg, ty, &flow_steps), &f32_of(&g, &name, &[h, w, 9, 2]), 1e-5);
            report.push((name, d));

            let wp = boxes.waypoints(&cfg, ty);
            for (name, ours) in [
                ("observed_occupancy", &wp.observed_occupancy),
                ("occluded_occupancy", &wp.occluded_occupancy),
                ("flow_origin_occupancy", &wp.flow_origin_occupancy),
            ] {
                let name = format!("waypoints/{t}/{name}");
                let d = diff_u8(ours, &u8_of(&g, &name, &[8, h, w, 1]));
                report.push((name, d));
            }
            let name = format!("waypoints/{t}/flow");
            report.push((name.clone(), diff_f32(&wp.flow, &f32_of(&g, &name, &[8, h, w, 2]), 1e-5)));
        }
        for (name, d) in &report {
            println!("record {i}: {name}: {d} differing values");
            total += d;
        }
        // The golden vehicle counts of the README, as a check on the comparison itself.
        let wp = boxes.waypoints(&cfg, AgentType::Vehicle);
        let count = |v: &[u8], k: usize| v[k * h * w..(k + 1) * h * w].iter().filter(|&&b| b != 0).count();
        let obs: Vec<usize> = (0..8).map(|k| count(&wp.observed_occupancy, k)).collect();
        println!("record {i}: vehicle observed cells per waypoint {obs:?}");
    }
    assert_eq!(total, 0, "grids differ from the official ones (see the printed counts)");
}

#[test]
fn vis_grids_equal_official_ones() {
    let cfg = GridConfig::DEFAULT;
    for i in 0..3 {
        let g = grids_file(i);
        let w = womd(i);
        let boxes = AgentBoxes::recorded(&w);
        let rg = strajnet::scene::grids::roadgraph(&w.frame.map, &boxes.sdc, &cfg);
        let d_rg = diff_u8(&rg, &u8_of(&g, "vis/roadgraph", &[256, 256, 1]));
        let d_tr = diff_f32(&boxes.agent_trails(&cfg), &f32_of(&g, "vis/agent_trails", &[256, 256, 1]), 0.0);
        println!("record {i}: vis/roadgraph {d_rg}, vis/agent_trails {d_tr} differing values");
        assert_eq!((d_rg, d_tr), (0, 0), "record {i}");
    }
}

#[test]
fn readme_vehicle_counts() {
    let expect = [
        [2142, 2510, 2097, 2298, 2059, 1740, 1298, 1062],
        [2362, 2566, 2654, 2389, 1776, 1642, 1366, 1137],
        [1513, 1669, 1544, 1511, 1431, 1297, 1205, 1029],
    ];
    for (i, e) in expect.iter().enumerate() {
        let boxes = AgentBoxes::recorded(&womd(i));
        let wp = boxes.waypoints(&GridConfig::DEFAULT, AgentType::Vehicle);
        let n = 256 * 256;
        let counts: Vec<usize> =
            (0..8).map(|k| wp.observed_occupancy[k * n..(k + 1) * n].iter().filter(|&&b| b != 0).count()).collect();
        assert_eq!(&counts[..], e, "record {i}");
    }
}

#[test]
fn challenge_inputs_equal_authors_preprocessing() {
    let mut total = 0;
    for i in 0..3 {
        let f = inputs_file(i);
        let s = scene::sample_from_record(&payloads()[i], i, Preset::Challenge).unwrap();
        let d_ogm = diff_u8(&s.ogm_u8, &u8_of(&f, "ogm", &[512, 512, 11, 2]));
        let d_flow = diff_f32(&s.inputs.vec_flow.data, &f32_of(&f, "vec_flow", &[512, 512, 2]), 1e-5);
        // The authors store actors as float64 copies of float32 values: compare exactly.
        let d_act = diff_f32(&s.inputs.actors.data, &f32_of(&f, "actors", &[48, 11, 8]), 0.0);
        let d_occl = diff_f32(&s.inputs.occl_actors.data, &f32_of(&f, "occl_actors", &[16, 11, 8]), 0.0);
        println!("record {i}: ogm {d_ogm}, vec_flow {d_flow}, actors {d_act}, occl_actors {d_occl} differing values");
        total += d_ogm + d_flow + d_act + d_occl;
        // The vehicle channel kept by Inputs is channel 0 of the full ogm.
        let veh: Vec<f32> = s.ogm_u8.iter().step_by(2).map(|&b| b as f32).collect();
        assert_eq!(s.inputs.ogm.data, veh);
        assert_eq!(s.inputs.ogm.shape, [1, 512, 512, 11]);
    }
    assert_eq!(total, 0);
}

#[test]
fn paper_inputs_equal_centre_crop_of_the_512_inputs() {
    for i in 0..3 {
        let f = inputs_file(i);
        let s = scene::sample_from_record(&payloads()[i], i, Preset::Paper).unwrap();
        let ogm = crop(&u8_of(&f, "ogm", &[512, 512, 11, 2]), 512, 128, 256);
        let flow = crop(&f32_of(&f, "vec_flow", &[512, 512, 2]), 512, 128, 256);
        assert_eq!(diff_u8(&s.ogm_u8, &ogm), 0, "record {i} ogm");
        assert_eq!(diff_f32(&s.inputs.vec_flow.data, &flow, 1e-5), 0, "record {i} vec_flow");
        assert_eq!(s.inputs.vec_flow.shape, [1, 256, 256, 2]);
        // actors do not depend on the input grid.
        assert_eq!(diff_f32(&s.inputs.actors.data, &f32_of(&f, "actors", &[48, 11, 8]), 0.0), 0);
        assert_eq!(diff_f32(&s.inputs.occl_actors.data, &f32_of(&f, "occl_actors", &[16, 11, 8]), 0.0), 0);
    }
}

#[test]
fn truth_equals_official_waypoints_and_cropped_gt() {
    for i in 0..3 {
        let g = grids_file(i);
        let f = inputs_file(i);
        let s = scene::sample_from_record(&payloads()[i], i, Preset::Paper).unwrap();
        let t = &s.truth;
        let as_u8 = |a: &strajnet::tensors::Array| a.data.iter().map(|&v| v as u8).collect::<Vec<u8>>();
        let n = 8 * 256 * 256;
        for (ours, grid, gt) in [
            (&t.observed_occupancy, "waypoints/vehicles/observed_occupancy", "gt_obs_ogm"),
            (&t.occluded_occupancy, "waypoints/vehicles/occluded_occupancy", "gt_occ_ogm"),
            (&t.flow_origin_occupancy, "waypoints/vehicles/flow_origin_occupancy", "origin_flow"),
        ] {
            assert_eq!(ours.shape, [1, 8, 256, 256]);
            assert_eq!(diff_u8(&as_u8(ours), &u8_of(&g, grid, &[8, 256, 256, 1])), 0, "record {i} {grid}");
            // train.py's crop of the authors' 512 gt_* equals the 256 truth.
            let full = u8_of(&f, gt, &[8, 512, 512, 1]);
            let cropped: Vec<u8> = (0..8).flat_map(|k| crop(&full[k * 512 * 512..(k + 1) * 512 * 512], 512, 128, 256)).collect();
            assert_eq!(diff_u8(&as_u8(ours), &cropped), 0, "record {i} {gt}");
            assert_eq!(cropped.len(), n);
        }
        assert_eq!(t.flow.shape, [1, 8, 256, 256, 2]);
        assert_eq!(diff_f32(&t.flow.data, &f32_of(&g, "waypoints/vehicles/flow", &[8, 256, 256, 2]), 1e-5), 0);
    }
}

/// Our map raster against the authors' matplotlib raster: (share of pixels with all three
/// channels equal, share with some channel off by more than 50, differing pixels). Writes
/// `target/tmp/map-raster-<name>.png` (ours | theirs | differing pixels).
fn raster_check(name: &str, w: &Scene, gold: &[u8]) -> (f64, f64, usize) {
    let boxes = AgentBoxes::history(&w.frame);
    let ours = raster::map_image(&w.frame, &boxes.sdc);
    let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("map-raster-{name}.png"));
    raster::write_comparison_png(&p, &ours, gold).unwrap();
    let differing = (0..256 * 256).filter(|&i| ours[3 * i..3 * i + 3] != gold[3 * i..3 * i + 3]).count();
    let (eq, off) = (raster::agreement(&ours, gold), raster::share_off_by(&ours, gold, 50));
    println!(
        "{name}: {:.3} % of pixels equal, {:.3} % off by more than 50, {differing} differing ({})",
        100.0 * eq,
        100.0 * off,
        p.display()
    );
    (eq, off, differing)
}

/// Every pixel of the three synthetic records equals the authors' raster (see docs/scene.md).
#[test]
fn map_raster_equals_authors_matplotlib_raster() {
    for i in 0..3 {
        let gold = u8_of(&inputs_file(i), "map_image", &[256, 256, 3]);
        let (_, _, differing) = raster_check(&format!("{i}"), &womd(i), &gold);
        assert_eq!(differing, 0, "record {i}: pixels differ from the authors' raster");
    }
}

fn real_payload() -> Vec<u8> {
    let mut it = tfrecord::open(&golden("real/motion_data_one_example.tfrecord.gz")).unwrap();
    let rec = it.next().unwrap().unwrap();
    assert!(it.next().is_none(), "one record");
    rec.payload
}

fn real_inputs() -> TensorFile {
    TensorFile::open(golden("real/record-0-inputs.safetensors.gz")).unwrap()
}

/// Waymo's own test record (scenario a3bb37c25ce56418): its road lines zig-zag between
/// rounded cells, which the first rasteriser drew with holes (94.8 % equal, 1.2 % off by > 50).
#[test]
fn real_record_map_raster_equals_authors_matplotlib_raster() {
    let w = womd::decode(&real_payload(), 0).unwrap();
    assert_eq!(w.frame.scenario_id, "a3bb37c25ce56418");
    let gold = u8_of(&real_inputs(), "map_image", &[256, 256, 3]);
    let (_, _, differing) = raster_check("real", &w, &gold);
    assert_eq!(differing, 0, "pixels differ from the authors' raster");
}

/// Record 0 of a file of tests/golden/scenes.
fn first_payload(name: &str) -> Vec<u8> {
    tfrecord::open(&golden(name)).unwrap().next().unwrap().unwrap().payload
}

/// The inputs, truth and raster of one record against the goldens of tests/golden/scenes/scenario/
/// (the authors' preprocessing and Waymo's grids of the converter's `tf.Example`).
fn assert_scenario_goldens(p: &[u8], name: &str) {
    let f = TensorFile::open(golden("scenario/record-0-inputs.safetensors.gz")).unwrap();
    let g = TensorFile::open(golden("scenario/record-0-grids.safetensors.gz")).unwrap();
    let s = scene::sample_from_record(p, 0, Preset::Challenge).unwrap();
    assert_eq!(s.scenario_id, "637f20cafde22ff8");
    assert_eq!(diff_u8(&s.ogm_u8, &u8_of(&f, "ogm", &[512, 512, 11, 2])), 0, "ogm");
    let flow = f32_of(&f, "vec_flow", &[512, 512, 2]);
    assert_eq!(diff_f32(&s.inputs.vec_flow.data, &flow, 0.0), 0, "vec_flow");
    assert_eq!(s.inputs.vec_flow.data[(134 * 512 + 287) * 2], 23.0 / 3.0);
    assert_eq!(diff_f32(&s.inputs.actors.data, &f32_of(&f, "actors", &[48, 11, 8]), 0.0), 0, "actors");
    assert_eq!(diff_f32(&s.inputs.occl_actors.data, &f32_of(&f, "occl_actors", &[16, 11, 8]), 0.0), 0, "occl_actors");
    let gold = u8_of(&f, "map_image", &[256, 256, 3]);
    let (_, _, differing) = raster_check(name, &scene::decode_record(p, 0).unwrap(), &gold);
    assert_eq!(differing, 0, "pixels differ from the authors' raster");
    let as_u8 = |a: &strajnet::tensors::Array| a.data.iter().map(|&v| v as u8).collect::<Vec<u8>>();
    for (ours, name) in [
        (&s.truth.observed_occupancy, "waypoints/vehicles/observed_occupancy"),
        (&s.truth.occluded_occupancy, "waypoints/vehicles/occluded_occupancy"),
        (&s.truth.flow_origin_occupancy, "waypoints/vehicles/flow_origin_occupancy"),
    ] {
        assert_eq!(diff_u8(&as_u8(ours), &u8_of(&g, name, &[8, 256, 256, 1])), 0, "{name}");
    }
    let wflow = f32_of(&g, "waypoints/vehicles/flow", &[8, 256, 256, 2]);
    assert_eq!(diff_f32(&s.truth.flow.data, &wflow, 0.0), 0, "waypoints/vehicles/flow");
}

/// The `tf.Example` that Waymo's converter makes of its `Scenario` test file, and the authors'
/// preprocessing of it (tests/golden/scenes/scenario/). Two things this record has that the
/// others lack: a lattice point of a box exactly on a cell boundary (where TensorFlow's own
/// sine, one ulp off the C library's, decides the cell: `vec_flow` at row 134, column 287 is
/// 7.667, not 7.5) and crosswalk polygons sampled every metre, whose sharp zig-zag corners
/// take matplotlib's miter limit (the line width) and its bevel fallback.
#[test]
fn converted_scenario_inputs_truth_and_raster_equal_the_goldens() {
    assert_scenario_goldens(&first_payload("scenario/converted.tfrecord.gz"), "scenario-converted");
}

/// The `Scenario` itself, read by `scene::scenario` (the converter's rules), gives the same
/// inputs, truth and raster bit for bit (tests/scenario.rs compares the scenes field by field).
#[test]
fn scenario_record_inputs_truth_and_raster_equal_the_goldens() {
    let p = first_payload("scenario/motion_data_one_scenario.tfrecord.gz");
    assert!(womd::scenario_record_id(&p).is_some(), "a Scenario record");
    assert_scenario_goldens(&p, "scenario-proto");
}

/// The grids, inputs and truth of the real record equal the authors' preprocessing, as on the
/// synthetic records.
#[test]
fn real_record_inputs_and_truth_equal_authors_preprocessing() {
    let payload = real_payload();
    let f = real_inputs();
    let s = scene::sample_from_record(&payload, 0, Preset::Challenge).unwrap();
    assert_eq!(diff_u8(&s.ogm_u8, &u8_of(&f, "ogm", &[512, 512, 11, 2])), 0, "ogm");
    assert_eq!(diff_f32(&s.inputs.vec_flow.data, &f32_of(&f, "vec_flow", &[512, 512, 2]), 1e-5), 0, "vec_flow");
    assert_eq!(diff_f32(&s.inputs.actors.data, &f32_of(&f, "actors", &[48, 11, 8]), 0.0), 0, "actors");
    assert_eq!(diff_f32(&s.inputs.occl_actors.data, &f32_of(&f, "occl_actors", &[16, 11, 8]), 0.0), 0, "occl_actors");
    let as_u8 = |a: &strajnet::tensors::Array| a.data.iter().map(|&v| v as u8).collect::<Vec<u8>>();
    for (ours, gt) in [
        (&s.truth.observed_occupancy, "gt_obs_ogm"),
        (&s.truth.occluded_occupancy, "gt_occ_ogm"),
        (&s.truth.flow_origin_occupancy, "origin_flow"),
    ] {
        let full = u8_of(&f, gt, &[8, 512, 512, 1]);
        let cropped: Vec<u8> = (0..8).flat_map(|k| crop(&full[k * 512 * 512..(k + 1) * 512 * 512], 512, 128, 256)).collect();
        assert_eq!(diff_u8(&as_u8(ours), &cropped), 0, "{gt}");
    }
    let full = f32_of(&f, "gt_flow", &[8, 512, 512, 2]);
    let cropped: Vec<f32> = (0..8).flat_map(|k| crop(&full[k * 512 * 512 * 2..(k + 1) * 512 * 512 * 2], 512, 128, 256)).collect();
    assert_eq!(diff_f32(&s.truth.flow.data, &cropped, 1e-5), 0, "gt_flow");
    // The model input is the int8 reading of the raster.
    let p = scene::sample_from_record(&payload, 0, Preset::Paper).unwrap();
    assert_eq!(p.inputs.map_image.data, raster::int8_reading(&p.map_rgb));
}

#[test]
fn map_image_input_is_the_int8_reading_of_the_raster() {
    let s = scene::sample_from_record(&payloads()[0], 0, Preset::Paper).unwrap();
    assert_eq!(s.inputs.map_image.shape, [1, 256, 256, 3]);
    for (k, &b) in s.map_rgb.iter().enumerate() {
        assert_eq!(s.inputs.map_image.data[k], (b as i8) as f32 / 256.0);
    }
    // Grey 146 reads as -110/256, as the model was trained on.
    assert_eq!(raster::int8_reading(&[146]), vec![-110.0 / 256.0]);
}

#[test]
fn scene_file_is_a_valid_run_input_and_round_trips() {
    let samples: Vec<_> = scene::samples(&golden("womd-synth.tfrecord.gz"), Preset::Paper).unwrap().map(|s| s.unwrap()).collect();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let path = dir.join("scenes-test.safetensors");
    scene::write_scene_file(&samples, Preset::Paper, &path).unwrap();
    let f = TensorFile::open(&path).unwrap();
    let inputs = strajnet::io::Inputs::from_file(&f).unwrap();
    assert_eq!(inputs.batch(), 3);
    assert_eq!(inputs.grid(), 256);
    let (shape, ogm) = f.u8("input.ogm").unwrap();
    assert_eq!(shape, [3, 256, 256, 11, 2]);
    assert!(ogm.iter().skip(1).step_by(2).any(|&b| b == 1), "channel 1 (pedestrians, cyclists) was lost");
    let truth = scene::read_truth(&f).unwrap();
    for (k, s) in samples.iter().enumerate() {
        assert_eq!(truth.observed_occupancy.item(k), s.truth.observed_occupancy.item(0));
        assert_eq!(truth.flow.item(k), s.truth.flow.item(0));
        assert_eq!(inputs.actors.item(k), s.inputs.actors.item(0));
    }
    assert_eq!(scene::scenario_ids(&f).unwrap(), ["0248922f6360c618", "3d63edc20a45a9d5", "17947e2ff5815a06"]);
    assert_eq!(f.meta("strajnet.preset"), Some("paper"));
    let _ = std::fs::remove_file(path);
}

/// Every bad file gives its own error, and no panic.
#[test]
fn bad_files_give_named_errors() {
    let first_error = |name: &str| -> String {
        let path = golden(&format!("bad/{name}"));
        let mut it = scene::samples(&path, Preset::Paper).unwrap();
        let e = it.next().expect("an item").expect_err("an error");
        assert!(it.next().is_none(), "{name}: the stream should end after the error");
        e.to_string()
    };
    let cases = [
        ("truncated.tfrecord.gz", "record 0 at byte offset 0: truncated payload (620645 of 1241291 bytes present)"),
        ("badcrc.tfrecord.gz", "record 0 at byte offset 0: payload fails its CRC32C check"),
        ("missing-feature.tfrecord.gz", "record 0: feature `state/past/x`: missing"),
        ("wrong-length.tfrecord.gz", "record 0: feature `state/current/y`: has 127 values, expected 128"),
        ("not-a-tfrecord.bin.gz", "not a TFRecord file"),
    ];
    for (name, want) in cases {
        let got = first_error(name);
        println!("{name}: {got}");
        assert!(got.contains(want), "{name}: `{got}` does not contain `{want}`");
    }
}

/// `Scenario` records are read as Scenarios (Waymo's converter's rules), not guessed at:
/// `strajnet scene` on Waymo's test Scenario writes the scene file it writes for the converter's
/// `tf.Example`; the cut Scenario (one track, which is not the SDC) is the converter's own
/// failure, named; the tf.Example decoder still names a Scenario record as such.
#[test]
fn scenario_records_are_named_not_guessed() {
    let exe = env!("CARGO_BIN_EXE_strajnet");
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let scene_cmd = |records: &PathBuf, out: &PathBuf| {
        std::process::Command::new(exe).arg("scene").arg(records).args(["--all", "-o"]).arg(out).output().unwrap()
    };
    let (from_scenario, from_converted) = (dir.join("from-scenario.safetensors"), dir.join("from-converted.safetensors"));
    for (records, out) in
        [("scenario/motion_data_one_scenario.tfrecord.gz", &from_scenario), ("scenario/converted.tfrecord.gz", &from_converted)]
    {
        let o = scene_cmd(&golden(records), out);
        assert!(o.status.success(), "{records}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let (a, b) = (TensorFile::open(&from_scenario).unwrap(), TensorFile::open(&from_converted).unwrap());
    assert_eq!(a.tensors.keys().collect::<Vec<_>>(), b.tensors.keys().collect::<Vec<_>>());
    for (name, t) in &b.tensors {
        let s = &a.tensors[name];
        assert!((s.dtype, &s.shape) == (t.dtype, &t.shape) && s.bytes == t.bytes, "{name} differs");
    }
    assert_eq!(a.metadata, b.metadata);
    assert_eq!(scene::scenario_ids(&a).unwrap(), ["637f20cafde22ff8"]);

    // The cut Scenario keeps the first track only, and `sdc_track_index` names another: the
    // converter refuses it (`ValidateScenarioProto`), and so do we, naming the file and record.
    let cut = golden("scenario/motion_data_one_scenario-cut.tfrecord.gz");
    let e = scene::samples(&cut, Preset::Paper).unwrap().next().unwrap().err().unwrap().to_string();
    println!("{e}");
    for want in ["motion_data_one_scenario-cut.tfrecord.gz", "record 0: Scenario: `sdc_track_index` is", "of its 1 tracks"] {
        assert!(e.contains(want), "`{e}` lacks `{want}`");
    }
    let o = scene_cmd(&cut, &dir.join("cut.safetensors"));
    assert_eq!(o.status.code(), Some(1), "a named error, not a panic");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("motion_data_one_scenario-cut.tfrecord.gz: record 0: Scenario: `sdc_track_index`"), "{err}");

    // The tf.Example decoder, called directly, still says what the record is.
    let payload = tfrecord::open(&cut).unwrap().next().unwrap().unwrap().payload;
    assert_eq!(scene::womd::scenario_record_id(&payload).as_deref(), Some("637f20cafde22ff8"));
    assert_eq!(scene::record_scenario_id(&payload, 0).unwrap(), "637f20cafde22ff8");
    let e = womd::decode(&payload, 3).unwrap_err().to_string();
    for want in ["record 3", "WOMD `Scenario` record (scenario `637f20cafde22ff8`)", "not a `tf.Example`", "`tf_example/`"] {
        assert!(e.contains(want), "`{e}` lacks `{want}`");
    }
    assert!(womd::scenario_id(&payload, 3).unwrap_err().to_string().contains("record 3: this is a WOMD `Scenario` record"));
    // tf.Examples are not mistaken for Scenarios, nor is anything else.
    assert_eq!(scene::womd::scenario_record_id(&real_payload()), None);
    for p in payloads() {
        assert_eq!(scene::womd::scenario_record_id(p), None);
    }
    for junk in [&b""[..], b"\x0a", b"\x12\x05abc", b"\x2a\x10637f20cafde22ff8", b"\xff\xff\xff"] {
        let got = scene::womd::scenario_record_id(junk);
        assert!(got.is_none() || junk.starts_with(b"\x2a"), "{junk:?}: {got:?}");
    }
    for p in [from_scenario, from_converted] {
        let _ = std::fs::remove_file(p);
    }
}

#[test]
fn records_before_a_bad_one_stay_usable() {
    // Two good records, then the first 100 bytes of a third.
    let mut bytes = Vec::new();
    for p in &payloads()[..2] {
        tfrecord::write_record(&mut bytes, p).unwrap();
    }
    let mut third = Vec::new();
    tfrecord::write_record(&mut third, &payloads()[2]).unwrap();
    bytes.extend_from_slice(&third[..100]);
    let items: Vec<_> = tfrecord::RecordReader::new(&bytes[..], "mem").collect();
    assert_eq!(items.len(), 3);
    assert!(items[0].is_ok() && items[1].is_ok());
    let e = items[2].as_ref().unwrap_err();
    assert_eq!(e.index, 2);
    assert_eq!(e.offset, (payloads()[0].len() + payloads()[1].len() + 32) as u64);
    assert!(e.to_string().contains("record 2 at byte offset"));
    // The first two still decode into samples.
    for (i, r) in items[..2].iter().enumerate() {
        scene::sample_from_record(&r.as_ref().unwrap().payload, i, Preset::Paper).unwrap();
    }
}

#[test]
fn actor_rows_follow_the_readme_counts() {
    // Non-zero rows: actors 27/31/25, occl_actors 5/10/4 (README).
    let rows = |v: &[f32], n: usize| (0..n).filter(|&r| v[r * 88..(r + 1) * 88].iter().any(|&x| x != 0.0)).count();
    let want = [(27, 5), (31, 10), (25, 4)];
    for (i, &(a, o)) in want.iter().enumerate() {
        let w = womd(i);
        let boxes = AgentBoxes::history(&w.frame);
        let (act, occl) = inputs::actors(&w.frame, &boxes.sdc);
        assert_eq!((rows(&act, 48), rows(&occl, 16)), (a, o), "record {i}");
        // The SDC comes first, at the origin at the current step.
        assert_eq!(&act[10 * 8..10 * 8 + 2], &[0.0, 0.0]);
    }
}

#[test]
fn traffic_lights_are_drawn_at_raw_world_coordinates() {
    // Golden scenes have their lights far outside the axes: moving one light to world (128, 128)
    // puts a green disc of radius 120 around the image centre, drawn over the road map.
    let mut w = womd(0).frame;
    let boxes = AgentBoxes::history(&w);
    let before = raster::map_image(&w, &boxes.sdc);
    let k = 0;
    w.lights.x[k] = 128.0;
    w.lights.y[k] = 128.0;
    w.lights.state[k] = 6; // go: 'g'
    let after = raster::map_image(&w, &boxes.sdc);
    let at = |img: &[u8], r: usize, c: usize| img[(r * 256 + c) * 3..(r * 256 + c) * 3 + 3].to_vec();
    assert_eq!(at(&after, 128, 128), [0, 128, 0]);
    assert_eq!(at(&after, 30, 128), [0, 128, 0]);
    assert_eq!(at(&after, 2, 2), at(&before, 2, 2), "corner outside the radius-120 disc");
    // A state without a colour in the authors' map is not drawn (and a frame refuses it).
    w.lights.state[k] = 9;
    assert_eq!(raster::map_image(&w, &boxes.sdc), before);
}

#[test]
fn streamed_scene_file_equals_the_batched_one() {
    use strajnet::scene::scenefile::SceneFileWriter;
    let samples: Vec<_> =
        scene::samples(&golden("womd-synth.tfrecord.gz"), Preset::Challenge).unwrap().map(|s| s.unwrap()).collect();
    let ids: Vec<String> = samples.iter().map(|s| s.scenario_id.clone()).collect();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let (a, b) = (dir.join("streamed.safetensors"), dir.join("batched.safetensors"));
    let mut w = SceneFileWriter::create(&a, Preset::Challenge, &ids).unwrap();
    // Scenes must come in the announced order.
    assert!(w.push(&samples[1]).unwrap_err().to_string().contains("expected `0248922f6360c618`"));
    for s in &samples {
        w.push(s).unwrap();
    }
    assert!(w.push(&samples[0]).is_err());
    w.finish().unwrap();
    scene::write_scene_file(&samples, Preset::Challenge, &b).unwrap();
    let (fa, fb) = (TensorFile::open(&a).unwrap(), TensorFile::open(&b).unwrap());
    assert_eq!(fa.tensors.keys().collect::<Vec<_>>(), fb.tensors.keys().collect::<Vec<_>>());
    for (name, t) in &fb.tensors {
        let s = &fa.tensors[name];
        assert_eq!((s.dtype, &s.shape), (t.dtype, &t.shape), "{name}");
        assert!(s.bytes == t.bytes, "{name} differs");
    }
    assert_eq!(fa.metadata, fb.metadata);
    assert_eq!(strajnet::io::Inputs::from_file(&fa).unwrap().grid(), 512);
    // Fewer scenes than announced is an error.
    let w = SceneFileWriter::create(&a, Preset::Challenge, &ids).unwrap();
    assert!(w.finish().is_err());
    for p in [a, b] {
        let _ = std::fs::remove_file(p);
    }
}

#[test]
fn scene_command_writes_run_inputs_and_fails_on_bad_files() {
    let exe = env!("CARGO_BIN_EXE_strajnet");
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let records = golden("womd-synth.tfrecord.gz");
    let run = |args: &[&str]| std::process::Command::new(exe).arg("scene").args(args).output().unwrap();
    let all = dir.join("cli-all.safetensors");
    let out = run(&[records.to_str().unwrap(), "--all", "-o", all.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("records/s"));
    let f = TensorFile::open(&all).unwrap();
    assert_eq!(strajnet::io::Inputs::from_file(&f).unwrap().batch(), 3);
    assert_eq!(scene::scenario_ids(&f).unwrap()[2], "17947e2ff5815a06");

    let one = dir.join("cli-one.safetensors.gz");
    let out = run(&[records.to_str().unwrap(), "--index", "1", "--preset", "challenge", "-o", one.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let f = TensorFile::open(&one).unwrap();
    assert_eq!(scene::scenario_ids(&f).unwrap(), ["3d63edc20a45a9d5"]);
    assert_eq!(f.u8("input.ogm").unwrap().0, [1, 512, 512, 11, 2]);
    assert_eq!(f.meta("strajnet.preset"), Some("challenge"));

    let bad = dir.join("cli-bad.safetensors");
    let out = run(&[golden("bad/wrong-length.tfrecord.gz").to_str().unwrap(), "--all", "-o", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("feature `state/current/y`: has 127 values, expected 128"));
    assert!(!bad.exists(), "no partial output after an error");
    let out = run(&[records.to_str().unwrap(), "--index", "7", "-o", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("has 3 records, no record 7"));
    for p in [all, one] {
        let _ = std::fs::remove_file(p);
    }
}
