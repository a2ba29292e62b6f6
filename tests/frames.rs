//! Frames and their georeference: a frame built by hand gives the inputs its record gives, bad
//! frames are named errors, world → cell → world round trips, and the georeference agrees with
//! the truth grids of the golden records.

use std::path::PathBuf;
use strajnet::config::Preset;
use strajnet::io::Outputs;
use strajnet::scene::frame::{Frame, ObjectType, Tracks, CURRENT, HISTORY};
use strajnet::scene::georef::{Cell, Georef, Grid};
use strajnet::scene::{self, tfrecord, womd, FrameInputs, Scene};
use strajnet::tensors::Array;
use strajnet::Error;

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes").join(name)
}

fn first_record(name: &str) -> Vec<u8> {
    tfrecord::open(&golden(name)).unwrap().next().unwrap().unwrap().payload
}

/// The recorded scenes of the tests: three synthetic records, the real one, the converted Scenario.
fn scenes() -> Vec<Scene> {
    let mut out: Vec<Scene> = tfrecord::open(&golden("womd-synth.tfrecord.gz"))
        .unwrap()
        .map(|r| womd::decode(&r.unwrap().payload, 0).unwrap())
        .collect();
    out.push(womd::decode(&first_record("real/motion_data_one_example.tfrecord.gz"), 0).unwrap());
    out.push(womd::decode(&first_record("scenario/converted.tfrecord.gz"), 0).unwrap());
    out
}

/// A tiny splitmix64 for reproducible random points.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

#[test]
fn frame_inputs_equal_the_record_inputs() {
    for (i, s) in scenes().iter().enumerate() {
        for preset in [Preset::Paper, Preset::Challenge] {
            let from_frame = s.frame.inputs(preset).unwrap();
            let sample = scene::sample(s, preset).unwrap();
            assert_eq!(from_frame.ogm.data, sample.inputs.ogm.data, "scene {i} {preset}");
            assert_eq!(from_frame.vec_flow.data, sample.inputs.vec_flow.data, "scene {i} {preset}");
            assert_eq!(from_frame.map_image.data, sample.inputs.map_image.data, "scene {i} {preset}");
            assert_eq!(from_frame.actors.data, sample.inputs.actors.data, "scene {i} {preset}");
            assert_eq!(from_frame.occl_actors.data, sample.inputs.occl_actors.data, "scene {i} {preset}");
        }
    }
}

/// The values of invalid states are never read: a frame may hold anything there (NaN included).
#[test]
fn invalid_states_may_hold_anything() {
    let s = &scenes()[3];
    let want = FrameInputs::new(&s.frame, Preset::Paper).unwrap();
    let mut f = s.frame.clone();
    let h = &mut f.agents.history;
    let mut changed = 0;
    for i in 0..h.valid.len() {
        if !h.valid[i] {
            (h.x[i], h.y[i], h.heading[i], h.length[i], h.width[i], h.vx[i], h.vy[i]) =
                (f64::NAN, 1e9, f32::NAN, 3.0, f32::INFINITY, 7.0, f32::NAN);
            changed += 1;
        }
    }
    assert!(changed > 0);
    let got = FrameInputs::new(&f, Preset::Paper).unwrap();
    assert_eq!(got.ogm_u8, want.ogm_u8);
    assert_eq!(got.map_rgb, want.map_rgb);
    assert_eq!(got.inputs.actors.data, want.inputs.actors.data);
    assert_eq!(got.inputs.occl_actors.data, want.inputs.occl_actors.data);
    assert_eq!(got.inputs.vec_flow.data, want.inputs.vec_flow.data);
}

fn problem(f: &Frame) -> (String, String) {
    match f.validate() {
        Err(Error::Frame { field, problem }) => (field, problem),
        other => panic!("expected a frame error, got {other:?}"),
    }
}

#[test]
fn bad_frames_are_named_errors() {
    let good = scenes()[3].frame.clone();
    good.validate().unwrap();
    let ego_now = good.agents.history.at(good.ego, CURRENT);

    let mut f = good.clone();
    f.agents.history.x[ego_now] = f64::NAN;
    let (field, p) = problem(&f);
    assert_eq!(field, "agents/x");
    assert!(p.contains(&format!("agent {} step {CURRENT}", good.ego)) && p.contains("NaN"), "{p}");

    let mut f = good.clone();
    f.agents.history.valid[ego_now] = false;
    assert_eq!(problem(&f).0, "ego");

    let mut f = good.clone();
    f.ego = f.agents.len();
    assert_eq!(problem(&f).0, "ego");

    let mut f = good.clone();
    f.agents.history.vy.pop();
    let (field, p) = problem(&f);
    assert_eq!(field, "agents/vy");
    assert!(p.contains("expected"), "{p}");

    let mut f = good.clone();
    f.agents.kind.push(ObjectType::Vehicle);
    assert_eq!(problem(&f).0, "agents/x");

    let mut f = good.clone();
    f.agents.history.width[ego_now] = -1.0;
    assert_eq!(problem(&f).0, "agents/width");

    let mut f = good.clone();
    f.map.kind[0] = 21;
    let (field, p) = problem(&f);
    assert_eq!(field, "map/type");
    assert!(p.contains("point 0 has type 21"), "{p}");

    let mut f = good.clone();
    f.map.id.pop();
    assert_eq!(problem(&f).0, "map/id");

    let mut f = good.clone();
    f.lights.state[0] = 9;
    assert_eq!(problem(&f).0, "lights/state");

    let mut f = good.clone();
    f.lights.y[0] = f64::INFINITY;
    assert_eq!(problem(&f).0, "lights/y");

    let mut f = good.clone();
    f.agents.history = Tracks::invalid(f.agents.len(), HISTORY - 1);
    assert_eq!(problem(&f).0, "agents");

    // The inputs refuse a bad frame with the same error.
    let mut f = good;
    f.agents.history.heading[ego_now] = f32::NAN;
    assert!(matches!(f.inputs(Preset::Paper), Err(Error::Frame { field, .. }) if field == "agents/heading"));
}

#[test]
fn world_cell_world_round_trips_to_a_millimetre() {
    let mut rng = Rng(7);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        // World frames as large as UTM coordinates.
        let (ex, ey) = (rng.range(-6e5, 6e5), rng.range(-6e6, 6e6));
        let heading = rng.range(-7.0, 7.0) as f32;
        for preset in [Preset::Paper, Preset::Challenge] {
            let g = Georef::from_pose(ex, ey, heading, preset);
            for grid in [Grid::Input, Grid::Output] {
                let (x, y) = (ex + rng.range(-120.0, 120.0), ey + rng.range(-120.0, 120.0));
                let cell = g.world_to_cell(grid, x, y);
                let (bx, by) = g.cell_to_world(grid, cell);
                worst = worst.max((bx - x).hypot(by - y));
                let back = g.world_to_cell(grid, bx, by);
                assert!((back.row - cell.row).abs() < 1e-6 && (back.col - cell.col).abs() < 1e-6);
            }
        }
    }
    println!("worst world -> cell -> world error: {worst:.3e} m");
    assert!(worst < 1e-3, "{worst} m");
}

#[test]
fn grid_axes_follow_the_ego() {
    // Ego at (100, 50) heading east (+x): forward is up the image (row decreasing), left is
    // towards column 0; 3.2 cells per metre.
    let g = Georef::from_pose(100.0, 50.0, 0.0, Preset::Paper);
    let at = |x: f64, y: f64| g.world_to_cell(Grid::Output, x, y);
    let near = |c: Cell, row: f64, col: f64| (c.row - row).abs() < 1e-5 && (c.col - col).abs() < 1e-5;
    assert!(near(at(100.0, 50.0), 192.0, 128.0));
    assert!(near(at(110.0, 50.0), 160.0, 128.0), "{:?}", at(110.0, 50.0));
    assert!(near(at(100.0, 60.0), 192.0, 96.0), "{:?}", at(100.0, 60.0));
    let c = Georef::from_pose(100.0, 50.0, 0.0, Preset::Challenge).world_to_cell(Grid::Input, 110.0, 50.0);
    assert!(near(c, 288.0, 256.0), "{c:?}");
    // A backward flow of -3.2 rows (the content came from 1 m ahead) is +1 m in x.
    let (dx, dy) = g.flow_to_world(0.0, -3.2);
    assert!((dx - 1.0).abs() < 1e-6 && dy.abs() < 1e-6, "{dx} {dy}");
}

/// The georeference and the pipeline agree: each vehicle's box centre at the end of each
/// waypoint, mapped to the output grid, lands on a cell its truth grid occupies.
#[test]
fn future_box_centres_land_on_occupied_truth_cells() {
    for (i, s) in scenes().iter().enumerate() {
        let g = Georef::new(&s.frame, Preset::Paper).unwrap();
        let truth = scene::truth(s);
        let (mut checked, mut missed) = (0, Vec::new());
        for a in 0..s.frame.agents.len() {
            if s.frame.agents.kind[a] != ObjectType::Vehicle {
                continue;
            }
            for k in 0..8 {
                let j = s.future.at(a, 9 + 10 * k);
                if !s.future.valid[j] {
                    continue;
                }
                let cell = g.world_to_cell(Grid::Output, s.future.x[j], s.future.y[j]);
                let (r, c) = (cell.row.round() as i64, cell.col.round() as i64);
                if !(0..256).contains(&r) || !(0..256).contains(&c) {
                    continue;
                }
                let n = (k * 256 + r as usize) * 256 + c as usize;
                checked += 1;
                if truth.observed_occupancy.data[n] == 0.0 && truth.occluded_occupancy.data[n] == 0.0 {
                    missed.push((a, k, r, c));
                }
            }
        }
        println!("scene {i}: {checked} vehicle centres in the grid, {} on empty cells", missed.len());
        assert!(checked > 20, "scene {i}: only {checked} centres checked");
        assert!(missed.is_empty(), "scene {i}: {missed:?}");
    }
}

/// Logits of one batch item with every waypoint's channels set by `f(row, col, channel)`.
fn outputs(f: impl Fn(usize, usize, usize) -> f32) -> Outputs {
    let mut data = vec![0.0; 256 * 256 * 32];
    for r in 0..256 {
        for c in 0..256 {
            for ch in 0..32 {
                data[(r * 256 + c) * 32 + ch] = f(r, c, ch % 4);
            }
        }
    }
    Outputs { logits: Array::new(&[1, 256, 256, 32], data), intermediates: Default::default() }
}

#[test]
fn occupancy_at_interpolates_the_probabilities_bilinearly() {
    let g = Georef::from_pose(1000.0, -2000.0, 1.1, Preset::Paper);
    // Observed vehicles certain in cell (100, 40) only, occluded at even probability everywhere.
    let out = outputs(|r, c, ch| match ch {
        0 if (r, c) == (100, 40) => 100.0,
        0 => -100.0,
        1 => 0.0,
        _ => 0.0,
    });
    let world = |row: f64, col: f64| {
        let (x, y) = g.cell_to_world(Grid::Output, Cell { row, col });
        [x, y]
    };
    let pts = [world(100.0, 40.0), world(100.5, 40.0), world(100.25, 39.75), world(-0.5, 10.0), world(-3.0, 10.0)];
    let occ = g.occupancy_at(&out, 0, 3, &pts).unwrap();
    let want_obs = [1.0, 0.5, 0.75 * 0.75, 0.0, 0.0];
    let want_occ = [0.5, 0.5, 0.5, 0.25, 0.0];
    for k in 0..pts.len() {
        assert!((occ.observed[k] - want_obs[k]).abs() < 1e-5, "point {k}: {:?}", occ.observed);
        assert!((occ.occluded[k] - want_occ[k]).abs() < 1e-5, "point {k}: {:?}", occ.occluded);
    }
    assert!(matches!(g.occupancy_at(&out, 0, 8, &pts), Err(Error::Config(_))));
    assert!(matches!(g.occupancy_at(&out, 1, 0, &pts), Err(Error::Config(_))));
    // The flow channels as world displacements: dx = 3.2 cells is 1 m to the ego's right.
    let flow = outputs(|_, _, ch| if ch == 2 { 3.2 } else { 0.0 });
    let d = g.flow_at(&flow, 0, 0, &pts[..1]).unwrap()[0];
    let right = g.flow_to_world(3.2, 0.0);
    assert!((d[0] - right.0).abs() < 1e-6 && (d[1] - right.1).abs() < 1e-6);
    assert!((right.0.hypot(right.1) - 1.0).abs() < 1e-6);
}
