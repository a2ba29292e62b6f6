//! WOMD `Scenario` protos (tests/golden/scenes/scenario/): the scene of Waymo's test scenario
//! equals, field for field, the scene of the `tf.Example` that Waymo's converter makes of it;
//! the converter's `std::sort` order of tied agents (libstdc++'s, checked against g++ 12 on
//! tests/golden/cxx_sort/); its failures as named errors; mutated protos never panic; and
//! `strajnet eval` on the Scenario file gives the metrics it gives on the converted file.
//!
//! The mutation seed is printed; set STRAJNET_FUZZ_SEED to replay one.

use prost::Message;
use std::path::PathBuf;
use std::sync::OnceLock;
use strajnet::config::Preset;
use strajnet::scene::cxx_sort::{heap_sort, std_sort};
use strajnet::scene::frame::{Tracks, CURRENT};
use strajnet::scene::scenario::{self, FeatureData, MapPoint, Polygon, Scenario};
use strajnet::scene::{self, tfrecord, womd, Scene};

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name)
}

fn only_payload(name: &str) -> Vec<u8> {
    let mut it = tfrecord::open(&golden(name)).unwrap();
    let p = it.next().unwrap().unwrap().payload;
    assert!(it.next().is_none(), "{name}: one record");
    p
}

/// Waymo's test `Scenario` (serialized) and its decoded proto.
fn scenario_payload() -> &'static [u8] {
    static P: OnceLock<Vec<u8>> = OnceLock::new();
    P.get_or_init(|| only_payload("scenes/scenario/motion_data_one_scenario.tfrecord.gz"))
}

fn scenario_proto() -> &'static Scenario {
    static S: OnceLock<Scenario> = OnceLock::new();
    S.get_or_init(|| Scenario::decode(scenario_payload()).unwrap())
}

/// The scene of the `tf.Example` Waymo's converter made of it.
fn converted_scene() -> &'static Scene {
    static S: OnceLock<Scene> = OnceLock::new();
    S.get_or_init(|| womd::decode(&only_payload("scenes/scenario/converted.tfrecord.gz"), 0).unwrap())
}

/// The first field where two track sets differ, as `name[row, step]: a vs b`.
fn tracks_difference(name: &str, a: &Tracks, b: &Tracks, ids: &[i64]) -> Option<String> {
    if a.steps != b.steps {
        return Some(format!("{name}.steps: {} vs {}", a.steps, b.steps));
    }
    let at = |i: usize| {
        let row = i / a.steps.max(1);
        format!("{name}[row {row} (track id {:?}), step {}]", ids.get(row), i % a.steps.max(1))
    };
    let f64s = [("x", &a.x, &b.x), ("y", &a.y, &b.y), ("z", &a.z, &b.z)];
    for (field, u, v) in f64s {
        if u.len() != v.len() {
            return Some(format!("{name}.{field}: {} vs {} values", u.len(), v.len()));
        }
        if let Some(i) = (0..u.len()).find(|&i| u[i] != v[i]) {
            return Some(format!("{}.{field}: {} vs {}", at(i), u[i], v[i]));
        }
    }
    let f32s = [
        ("heading", &a.heading, &b.heading),
        ("length", &a.length, &b.length),
        ("width", &a.width, &b.width),
        ("height", &a.height, &b.height),
        ("vx", &a.vx, &b.vx),
        ("vy", &a.vy, &b.vy),
    ];
    for (field, u, v) in f32s {
        if u.len() != v.len() {
            return Some(format!("{name}.{field}: {} vs {} values", u.len(), v.len()));
        }
        if let Some(i) = (0..u.len()).find(|&i| u[i] != v[i]) {
            return Some(format!("{}.{field}: {} vs {}", at(i), u[i], v[i]));
        }
    }
    if a.valid.len() != b.valid.len() {
        return Some(format!("{name}.valid: {} vs {} values", a.valid.len(), b.valid.len()));
    }
    (0..a.valid.len()).find(|&i| a.valid[i] != b.valid[i]).map(|i| format!("{}.valid: {} vs {}", at(i), a.valid[i], b.valid[i]))
}

/// The first difference between two slices, as `name[i]: a vs b` (or their lengths).
fn slice_difference<T: PartialEq + std::fmt::Debug>(name: &str, a: &[T], b: &[T]) -> Option<String> {
    if let Some(i) = (0..a.len().min(b.len())).find(|&i| a[i] != b[i]) {
        return Some(format!("{name}[{i}]: {:?} vs {:?}", a[i], b[i]));
    }
    (a.len() != b.len()).then(|| format!("{name}: {} vs {} values", a.len(), b.len()))
}

/// The first difference between two scenes, field by field (None when they are equal).
fn scene_difference(a: &Scene, b: &Scene) -> Option<String> {
    let (fa, fb) = (&a.frame, &b.frame);
    if fa.scenario_id != fb.scenario_id {
        return Some(format!("scenario_id: {:?} vs {:?}", fa.scenario_id, fb.scenario_id));
    }
    slice_difference("agents.id", &fa.agents.id, &fb.agents.id)
        .or_else(|| slice_difference("agents.kind", &fa.agents.kind, &fb.agents.kind))
        .or_else(|| (fa.ego != fb.ego).then(|| format!("ego: {} vs {}", fa.ego, fb.ego)))
        .or_else(|| tracks_difference("history", &fa.agents.history, &fb.agents.history, &fa.agents.id))
        .or_else(|| tracks_difference("future", &a.future, &b.future, &fa.agents.id))
        .or_else(|| slice_difference("map.id", &fa.map.id, &fb.map.id))
        .or_else(|| slice_difference("map.kind", &fa.map.kind, &fb.map.kind))
        .or_else(|| slice_difference("map.x", &fa.map.x, &fb.map.x))
        .or_else(|| slice_difference("map.y", &fa.map.y, &fb.map.y))
        .or_else(|| slice_difference("map.z", &fa.map.z, &fb.map.z))
        .or_else(|| slice_difference("lights.x", &fa.lights.x, &fb.lights.x))
        .or_else(|| slice_difference("lights.y", &fa.lights.y, &fb.lights.y))
        .or_else(|| slice_difference("lights.state", &fa.lights.state, &fb.lights.state))
}

fn assert_scenes_equal(ours: &Scene, theirs: &Scene, what: &str) {
    if let Some(d) = scene_difference(ours, theirs) {
        panic!("{what}: first difference (ours vs the converter's): {d}");
    }
    // Everything else (a field the report does not walk) through PartialEq.
    assert!(ours == theirs, "{what}: the scenes differ outside the fields compared above");
}

/// The acceptance test: our reading of the `Scenario` is the scene of Waymo's converter output.
#[test]
fn scenario_scene_equals_the_scene_of_the_converted_example() {
    let ours = scenario::decode(scenario_payload(), 0).unwrap();
    let theirs = converted_scene();
    assert_scenes_equal(&ours, theirs, "Scenario vs converted tf.Example");
    // The dispatching entry point reads it as a Scenario too.
    assert!(scene::decode_record(scenario_payload(), 0).unwrap() == ours);
    // The README's counts: 3 modeled agents and 80 others (45 padding rows are not agents), the
    // SDC at row 3; 20,000 road-graph samples, the last of them from road edge 138 (cut).
    let f = &ours.frame;
    assert_eq!((f.scenario_id.as_str(), f.agents.len(), f.ego), ("637f20cafde22ff8", 83, 3));
    assert_eq!((f.map.len(), f.map.id.last().copied(), f.map.kind.last().copied()), (20_000, Some(138), Some(15)));
    assert_eq!(f.lights.len(), 12);
    // Positions hold f32 values; ids too.
    assert!(f.agents.history.x.iter().chain(&f.map.x).all(|&v| v as f32 as f64 == v));
}

/// The converter's comparator, for a stable sort to compare with: (valid now, distance to the
/// SDC, number of valid states).
fn stable_context_order(s: &Scenario, modeled: &[i64]) -> Vec<i64> {
    let sdc = &s.tracks[s.sdc_track_index() as usize].states[CURRENT];
    let mut keys: Vec<(bool, f64, usize, i64)> = s
        .tracks
        .iter()
        .filter(|t| !modeled.contains(&(t.id() as i64)))
        .map(|t| {
            let now = &t.states[CURRENT];
            let d = (now.center_x() - sdc.center_x()).hypot(now.center_y() - sdc.center_y());
            (now.valid(), d, t.states.iter().filter(|st| st.valid()).count(), t.id() as i64)
        })
        .collect();
    keys.sort_by(|a, b| {
        use std::cmp::Ordering::*;
        match (a.0, b.0) {
            (true, true) => a.1.partial_cmp(&b.1).unwrap(),
            (true, false) => Less,
            (false, true) => Greater,
            (false, false) => b.2.cmp(&a.2),
        }
    });
    keys.iter().map(|k| k.3).collect()
}

/// The five tied pairs of the README come out in `std::sort`'s order, which a stable sort
/// reverses; the rest of the order agrees with the stable one.
#[test]
fn tied_context_agents_follow_std_sort_not_a_stable_sort() {
    let ours = scenario::decode(scenario_payload(), 0).unwrap();
    let ids = &ours.frame.agents.id;
    assert_eq!(ids, &converted_scene().frame.agents.id, "agent rows differ from the converter's");
    let stable = stable_context_order(scenario_proto(), &ids[..3]);
    assert_eq!(stable.len(), 80);
    let row = |order: &[i64], id: i64| order.iter().position(|&x| x == id).unwrap_or_else(|| panic!("track {id} missing"));
    let pairs = [(1706, 1703), (2356, 1690), (1712, 1707), (2351, 1696), (1682, 1658)];
    for (a, b) in pairs {
        assert!(row(ids, a) < row(ids, b), "std::sort puts {a} before {b}");
        assert!(row(&stable, a) > row(&stable, b), "a stable sort puts {b} before {a}");
    }
    // Swapping those pairs back gives the stable order.
    let mut swapped = ids[3..].to_vec();
    for (a, b) in pairs {
        let (i, j) = (row(&swapped, a), row(&swapped, b));
        swapped.swap(i, j);
    }
    assert_eq!(swapped, stable);
}

/// `std_sort` and `heap_sort` leave ties in the order GCC 12's libstdc++ does, on the cases
/// that tests/golden/cxx_sort/libstdcxx_sort.cc wrote with g++ 12.2 (ties in runs of 16 and
/// 17 elements, 40 to 1000 elements, and McIlroy's adversary, which exhausts the depth limit).
#[test]
fn std_sort_orders_ties_as_libstdcxx() {
    let text = std::fs::read_to_string(golden("cxx_sort/libstdcxx12-sort.txt")).unwrap();
    let (mut cases, mut unstable) = (0, 0);
    for line in text.lines() {
        let (head, perm) = line.split_once(" | ").unwrap();
        let mut words = head.split(' ');
        let function = words.next().unwrap();
        let keys: Vec<i64> = words.map(|w| w.parse().unwrap()).collect();
        let want: Vec<usize> = perm.split(' ').map(|w| w.parse().unwrap()).collect();
        let mut got: Vec<usize> = (0..keys.len()).collect();
        let less = |&a: &usize, &b: &usize| keys[a] < keys[b];
        match function {
            "std::sort" => std_sort(&mut got, &less),
            "std::partial_sort" => heap_sort(&mut got, &less),
            f => panic!("unknown function {f}"),
        }
        assert_eq!(got, want, "{function} of {} keys", keys.len());
        let mut stable: Vec<usize> = (0..keys.len()).collect();
        stable.sort_by_key(|&i| keys[i]);
        unstable += (stable != want) as usize;
        cases += 1;
    }
    assert_eq!(cases, 17);
    assert!(unstable >= 14, "the cases should tell an unstable sort from a stable one ({unstable} do)");
}

// ---------------------------------------------------------------------------------------------
// The converter's failures and its other rules, on edited copies of the test scenario.

fn decode_err(s: &Scenario, index: usize) -> String {
    match scenario::decode(&s.encode_to_vec(), index) {
        Ok(_) => panic!("decoded, expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn what_the_converter_refuses_is_a_named_error() {
    let base = scenario_proto();
    let edit = |f: &dyn Fn(&mut Scenario)| {
        let mut s = base.clone();
        f(&mut s);
        s
    };
    let cases: Vec<(Scenario, &str)> = vec![
        (edit(&|s| s.tracks.clear()), "record 7: Scenario: no tracks"),
        (edit(&|s| s.timestamps_seconds.clear()), "no `timestamps_seconds`"),
        (edit(&|s| s.sdc_track_index = Some(83)), "`sdc_track_index` is 83, not the index of one of its 83 tracks"),
        (edit(&|s| s.sdc_track_index = Some(-1)), "`sdc_track_index` is -1"),
        (edit(&|s| s.tracks[5].states.pop().map(drop).unwrap()), "has 90 states, but the scenario has 91 timestamps"),
        (edit(&|s| s.tracks_to_predict[1].track_index = Some(400)), "`tracks_to_predict[1]` names track 400"),
        (edit(&|s| s.tracks_to_predict.clear()), "no track to predict is valid at the current step"),
        (
            edit(&|s| {
                let ks: Vec<usize> = s.tracks_to_predict.iter().map(|p| p.track_index() as usize).collect();
                ks.into_iter().for_each(|k| s.tracks[k].states[CURRENT].valid = Some(false));
            }),
            "no track to predict is valid at the current step",
        ),
        (
            edit(&|s| {
                s.timestamps_seconds.truncate(10);
                s.tracks.iter_mut().for_each(|t| t.states.truncate(10));
            }),
            "10 time steps; the converter reads step 10 as the current one",
        ),
        (
            edit(&|s| {
                let f = s.map_features.iter_mut().find(|f| matches!(f.feature_data, Some(FeatureData::Crosswalk(_)))).unwrap();
                f.feature_data = Some(FeatureData::Crosswalk(Polygon { polygon: vec![] }));
            }),
            "the crosswalk polygon has no points",
        ),
        (
            edit(&|s| {
                let sdc = s.sdc_track_index() as usize;
                s.tracks[sdc].states[CURRENT].valid = Some(false);
            }),
            "ego: agent",
        ),
        (
            // 130 more tracks valid throughout, an SDC valid at step 0 only: it sorts after
            // them all and the rows end before it.
            edit(&|s| {
                let sdc = s.sdc_track_index() as usize;
                s.tracks[sdc].states.iter_mut().skip(1).for_each(|st| st.valid = Some(false));
                let mut copy = s.tracks[0].clone();
                copy.states.iter_mut().for_each(|st| st.valid = Some(true));
                s.tracks.extend((0..130).map(|k| scenario::Track { id: Some(100_000 + k), ..copy.clone() }));
            }),
            "the SDC (track 82) is not among the 128 agent rows the converter keeps",
        ),
        (
            edit(&|s| {
                let sdc = s.sdc_track_index() as usize;
                s.tracks[sdc].states[4].center_x = Some(1e300);
            }),
            "step 4: `center_x` is inf as a float (not finite)",
        ),
        (
            edit(&|s| {
                s.tracks[0].states.iter_mut().for_each(|st| st.length = Some(f32::NAN));
            }),
            "`length` is NaN",
        ),
        (
            edit(&|s| {
                let f = s.map_features.iter_mut().find(|f| matches!(f.feature_data, Some(FeatureData::Lane(_)))).unwrap();
                if let Some(FeatureData::Lane(l)) = &mut f.feature_data {
                    l.polyline[0].y = Some(-1e39);
                }
            }),
            "sample 0 has a coordinate that is -inf as a float",
        ),
    ];
    for (s, want) in cases {
        let got = decode_err(&s, 7);
        println!("{got}");
        assert!(got.contains(want) && got.contains("record 7"), "`{got}` lacks `{want}`");
    }
    // Not a Scenario at all.
    let e = scenario::decode(b"\x0a\x05", 3).unwrap_err().to_string();
    assert!(e.contains("record 3: not a valid WOMD `Scenario` proto"), "{e}");
    // The tf.Example decoder still names a Scenario record as such.
    let e = womd::decode(scenario_payload(), 2).unwrap_err().to_string();
    assert!(e.contains("record 2: this is a WOMD `Scenario` record (scenario `637f20cafde22ff8`)"), "{e}");
}

/// A test-split scenario (11 steps: no future) reads as the same history, map and lights, with
/// an invalid future.
#[test]
fn an_eleven_step_scenario_has_the_history_and_an_invalid_future() {
    let mut s = scenario_proto().clone();
    s.timestamps_seconds.truncate(11);
    s.tracks.iter_mut().for_each(|t| t.states.truncate(11));
    s.dynamic_map_states.truncate(11);
    let short = scenario::to_scene(&s, 0).unwrap();
    let full = converted_scene();
    // Context agents invalid now sort by their number of valid states, which the cut changes:
    // compare agent by agent through the ids.
    assert_eq!(short.frame.ego, full.frame.ego);
    assert_eq!(short.frame.map, full.frame.map);
    assert_eq!(short.frame.lights, full.frame.lights);
    let (hs, hf) = (&short.frame.agents.history, &full.frame.agents.history);
    for (a, id) in short.frame.agents.id.iter().enumerate() {
        let b = full.frame.agents.id.iter().position(|x| x == id).unwrap();
        let (ra, rb) = (hs.at(a, 0)..hs.at(a, 0) + 11, hf.at(b, 0)..hf.at(b, 0) + 11);
        assert_eq!(hs.x[ra.clone()], hf.x[rb.clone()], "track {id}");
        assert_eq!(hs.valid[ra], hf.valid[rb], "track {id}");
        assert_eq!(short.frame.agents.kind[a], full.frame.agents.kind[b]);
    }
    assert_eq!(short.frame.agents.len(), full.frame.agents.len());
    assert_eq!(short.future.steps, 80);
    assert!(short.future.valid.iter().all(|&v| !v) && short.future.x.iter().all(|&x| x == -1.0));
    // And the whole pipeline runs on it.
    scene::sample(&short, Preset::Paper).unwrap();
}

/// proto2 enums: an unknown value leaves the field at the last known one (or its default), as
/// C++ parses it; a `TYPE_UNSET` track is all invalid.
#[test]
fn enum_values_are_read_as_proto2_does() {
    assert_eq!(scenario::closed_enum(&[2, 9], 4), 2);
    assert_eq!(scenario::closed_enum(&[9], 4), 0);
    assert_eq!(scenario::closed_enum(&[], 8), 0);
    assert_eq!(scenario::closed_enum(&[3, -1, 8], 8), 8);
    let mut s = scenario_proto().clone();
    let base = scenario::to_scene(&s, 0).unwrap();
    // Row 5's track, given an unknown type after its own: unchanged.
    let id = base.frame.agents.id[5];
    let k = s.tracks.iter().position(|t| t.id() as i64 == id).unwrap();
    s.tracks[k].object_type.push(17);
    assert!(scenario::to_scene(&s, 0).unwrap() == base);
    // Only an unknown type: TYPE_UNSET, every state -1 and invalid (the row order, which reads
    // the proto's valid flags, stays).
    s.tracks[k].object_type = vec![17];
    let unset = scenario::to_scene(&s, 0).unwrap();
    assert_eq!(unset.frame.agents.id, base.frame.agents.id);
    assert_eq!(unset.frame.agents.kind[5], scene::frame::ObjectType::Unset);
    let h = &unset.frame.agents.history;
    assert!((0..11).all(|t| !h.valid[h.at(5, t)] && h.x[h.at(5, t)] == -1.0 && h.width[h.at(5, t)] == -1.0));
}

/// Polygons: a crosswalk's sides sampled at most 1 m apart, closed by its first vertex.
#[test]
fn polygon_sides_are_sampled_every_metre_and_closed() {
    let mut s = scenario_proto().clone();
    s.map_features.retain(|f| !matches!(f.feature_data, Some(FeatureData::Lane(_))));
    let p = |x: f64, y: f64| MapPoint { x: Some(x), y: Some(y), z: Some(0.5) };
    let square = Polygon { polygon: vec![p(0.0, 0.0), p(2.5, 0.0), p(2.5, 1.0), p(0.0, 1.0)] };
    s.map_features[0].feature_data = Some(FeatureData::SpeedBump(square));
    s.map_features[0].id = Some(4242);
    let map = scenario::to_scene(&s, 0).unwrap().frame.map;
    let at: Vec<usize> = (0..map.len()).filter(|&i| map.id[i] == 4242).collect();
    let xy: Vec<(f64, f64)> = at.iter().map(|&i| (map.x[i], map.y[i])).collect();
    // Sides of 2.5, 1, 2.5 and 1 m: int(1 + L / 1.0) = 3, 2, 3, 2 points, each side's end left
    // to the next side; then the first vertex again.
    let want = [(0.0, 0.0), (1.25, 0.0), (2.5, 0.0), (2.5, 1.0), (1.25, 1.0), (0.0, 1.0), (0.0, 0.0)];
    assert_eq!(xy, want);
    assert!(at.iter().all(|&i| map.kind[i] == 19 && map.z[i] == 0.5));
    // Speed bumps come after road lines, stop signs and crosswalks, before road edges.
    let first_edge = (0..map.len()).find(|&i| (15..=16).contains(&map.kind[i])).unwrap();
    assert!(at[0] < first_edge && map.kind[at[0] - 1] <= 18);
}

// ---------------------------------------------------------------------------------------------
// Robustness.

/// xorshift64*: small, seedable, good enough to pick mutations.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn seed() -> u64 {
    std::env::var("STRAJNET_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or_else(|| {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(1) | 1
    })
}

/// Truncated, byte-flipped and cut Scenario payloads through the record dispatcher: a scene or
/// an error naming the record, never a panic.
#[test]
fn mutated_scenario_payloads_never_panic() {
    let seed = seed();
    println!("seed {seed} (STRAJNET_FUZZ_SEED={seed} to replay)");
    let mut rng = Rng(seed);
    let base = scenario_payload();
    let (mut decoded, mut rejected, mut full) = (0, 0, 0);
    for n in 0..300 {
        let mut p = base.to_vec();
        match rng.below(3) {
            0 => {
                for _ in 0..1 + rng.below(8) {
                    let i = rng.below(p.len());
                    p[i] = rng.next() as u8;
                }
            }
            1 => p.truncate(rng.below(p.len())),
            _ => {
                let i = rng.below(p.len());
                let j = (i + rng.below(64)).min(p.len());
                p.drain(i..j);
            }
        }
        match scene::decode_record(&p, n) {
            Ok(w) => {
                decoded += 1;
                if decoded % 20 == 1 && full < 5 {
                    full += 1;
                    let _ = scene::sample(&w, Preset::Paper);
                }
            }
            Err(e) => {
                rejected += 1;
                assert!(e.to_string().contains(&format!("record {n}")), "{e}");
            }
        }
        // The Scenario decoder itself, whatever the dispatcher took the bytes for.
        if let Err(e) = scenario::decode(&p, n) {
            assert!(e.to_string().contains(&format!("record {n}")), "{e}");
        }
    }
    println!("{decoded} decoded, {rejected} rejected, {full} run through the whole pipeline");
    assert!(rejected > 0 && decoded > 0);
}

/// Structural edits of the decoded proto: fields dropped, lists cut, indices and values made
/// extreme; each gives a scene or a named error, never a panic.
#[test]
fn mutated_scenario_fields_never_panic() {
    let seed = seed();
    println!("seed {seed} (STRAJNET_FUZZ_SEED={seed} to replay)");
    let mut rng = Rng(seed);
    let base = scenario_proto();
    let extreme = [f64::NAN, f64::INFINITY, -f64::INFINITY, f64::MAX, 1e39, -1e-300, 0.0, 3e38];
    let ints = [i32::MIN, i32::MAX, -1, 0, 1, 2, 3, 9, 82, 83, 84];
    let (mut errors, mut scenes, mut samples) = (0, 0, 0);
    for n in 0..120 {
        let mut s = base.clone();
        for _ in 0..1 + rng.below(3) {
            let t = rng.below(s.tracks.len());
            let v = extreme[rng.below(extreme.len())];
            let i = ints[rng.below(ints.len())];
            match rng.below(12) {
                0 => s.tracks.truncate(rng.below(4)),
                1 => {
                    let k = rng.below(92);
                    if let Some(tr) = s.tracks.get_mut(t) {
                        tr.states.truncate(k);
                    }
                }
                2 => s.sdc_track_index = if rng.below(2) == 0 { None } else { Some(i) },
                3 => {
                    let k = rng.below(s.tracks_to_predict.len() + 1);
                    s.tracks_to_predict.truncate(k);
                    if let Some(p) = s.tracks_to_predict.first_mut() {
                        p.track_index = Some(i);
                    }
                }
                4 => {
                    let k = rng.below(92);
                    s.timestamps_seconds.truncate(k);
                    s.tracks.iter_mut().for_each(|tr| tr.states.truncate(k));
                }
                5 => {
                    if let Some(st) = s.tracks.get_mut(t).and_then(|tr| tr.states.get_mut(CURRENT)) {
                        match rng.below(4) {
                            0 => st.center_x = Some(v),
                            1 => st.center_y = None,
                            2 => st.heading = Some(v as f32),
                            _ => st.valid = Some(rng.below(2) == 0),
                        }
                    }
                }
                6 => {
                    if let Some(tr) = s.tracks.get_mut(t) {
                        tr.object_type = vec![i];
                        tr.id = Some(i);
                    }
                }
                7 => {
                    let k = rng.below(s.map_features.len());
                    s.map_features.truncate(k);
                }
                8 => {
                    let k = rng.below(s.map_features.len());
                    if let Some(f) = s.map_features.get_mut(k) {
                        let pts = |m: usize| (0..m).map(|_| MapPoint { x: Some(v), y: Some(0.0), z: None }).collect::<Vec<_>>();
                        f.feature_data = match rng.below(4) {
                            0 => None,
                            1 => Some(FeatureData::Driveway(Polygon { polygon: pts(rng.below(3)) })),
                            2 => Some(FeatureData::Crosswalk(Polygon { polygon: pts(1 + rng.below(3)) })),
                            _ => Some(FeatureData::StopSign(scenario::StopSign { position: None })),
                        };
                    }
                }
                9 => {
                    let k = rng.below(12);
                    s.dynamic_map_states.truncate(k);
                }
                10 => {
                    for d in s.dynamic_map_states.iter_mut() {
                        for l in d.lane_states.iter_mut() {
                            l.state = vec![i];
                            l.stop_point = if rng.below(2) == 0 { None } else { Some(MapPoint { x: Some(v), y: None, z: None }) };
                        }
                    }
                }
                _ => s.scenario_id = Some(vec![0xff, 0xfe, b'a']),
            }
        }
        match scenario::decode(&s.encode_to_vec(), n) {
            Ok(w) => {
                scenes += 1;
                if samples < 4 && rng.below(6) == 0 {
                    samples += 1;
                    let sample = scene::sample(&w, Preset::Paper).unwrap();
                    assert!(sample.inputs.actors.data.iter().all(|v| v.is_finite()));
                }
            }
            Err(e) => {
                errors += 1;
                let msg = e.to_string();
                assert!(msg.contains(&format!("record {n}")), "{msg}");
            }
        }
    }
    println!("{errors} named errors, {scenes} scenes, {samples} run through the whole pipeline");
    assert!(errors > 0 && scenes > 0);
}

/// `strajnet eval` reads the Scenario file as it reads the converted one: the same metrics.
#[test]
fn eval_on_the_scenario_file_equals_eval_on_the_converted_file() {
    let run = |name: &str| -> serde_json::Value {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_strajnet"))
            .args(["eval", golden(name).to_str().unwrap(), "--backend", "cpu", "--json"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let from_scenario = run("scenes/scenario/motion_data_one_scenario.tfrecord.gz");
    let from_converted = run("scenes/scenario/converted.tfrecord.gz");
    assert_eq!(from_scenario["scenes"], 1);
    assert!(from_scenario["vehicles_observed_auc"].as_f64().unwrap().is_finite());
    assert_eq!(from_scenario, from_converted);
}
