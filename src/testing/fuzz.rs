//! The bodies of the fuzz targets in `fuzz/` (cargo-fuzz, see docs/fuzzing.md): one function per
//! parser that takes outside bytes. Each feeds arbitrary bytes to the parser and to what the
//! pipeline does next with its result; an `Err` is the expected outcome, a panic, an abort or
//! an unbounded allocation is the bug the fuzzer looks for.
//!
//! They live in the library so that `tests/fuzz_regressions.rs` replays every kept crash input
//! through exactly the code the fuzzer ran. To add a target: a function here, its name in
//! [`TARGETS`], and a three-line `fuzz/fuzz_targets/NAME.rs` with its `[[bin]]` in
//! `fuzz/Cargo.toml`.

/// A fuzz target's body: arbitrary bytes in, nothing out (errors are fine, panics are not).
pub type Target = fn(&[u8]);

/// Every target, by the name of its `fuzz/fuzz_targets/NAME.rs` (and of its folder of kept
/// inputs in `tests/fuzz/`).
pub const TARGETS: &[(&str, Target)] = &[
    ("safetensors", safetensors),
    #[cfg(feature = "scene")]
    ("tfrecord", tfrecord),
    #[cfg(feature = "scene")]
    ("tf_example", tf_example),
    #[cfg(feature = "scene")]
    ("scenario", scenario),
    #[cfg(feature = "scene")]
    ("frame", frame),
    #[cfg(feature = "tf-import")]
    ("tf_index", tf_index),
    #[cfg(feature = "tf-import")]
    ("tf_bundle", tf_bundle),
    #[cfg(feature = "eval")]
    ("eval_part", eval_part),
    #[cfg(feature = "submit")]
    ("submission", submission),
];

/// A safetensors file (weights, inputs, predictions, scene files): parsed, then read as model
/// inputs, as weights of both presets, and every tensor as f32.
pub fn safetensors(data: &[u8]) {
    let Ok(file) = crate::tensors::TensorFile::from_bytes(data, "fuzz") else { return };
    let _ = crate::io::Inputs::from_file(&file);
    for preset in [crate::Preset::Paper, crate::Preset::Challenge] {
        let _ = crate::weights::check_fit(&file, preset);
    }
    for name in file.tensors.keys() {
        let _ = file.f32(name);
    }
}

/// TFRecord framing, plain or gzip: every record until the first error.
#[cfg(feature = "scene")]
pub fn tfrecord(data: &[u8]) {
    use crate::scene::tfrecord;
    let Ok(reader) = tfrecord::maybe_gunzip(std::io::Cursor::new(data.to_vec())) else { return };
    for record in tfrecord::RecordReader::new(reader, "fuzz").take(1000) {
        if record.is_err() {
            break;
        }
    }
}

/// A `tf.Example` record payload: decoded and built into model inputs and truth (both presets'
/// grids are built from the same decoding).
#[cfg(feature = "scene")]
pub fn tf_example(data: &[u8]) {
    let _ = crate::scene::womd::scenario_id(data, 0);
    let _ = crate::scene::sample_from_record(data, 0, crate::Preset::Paper);
}

/// A WOMD `Scenario` record payload: decoded by the converter's rules and built into model
/// inputs and truth.
#[cfg(feature = "scene")]
pub fn scenario(data: &[u8]) {
    if let Ok(scene) = crate::scene::scenario::decode(data, 0) {
        let _ = crate::scene::sample(&scene, crate::Preset::Paper);
    }
}

/// A frame as a driving stack would hand it over (the Rust, Python and C entry points all end
/// in `Frame::validate`): the bytes give the counts, the codes, the validity and every value
/// (NaN, infinities and huge ones included), possibly inconsistent lengths; a frame that
/// validates is built into inputs for both presets and georeferenced.
#[cfg(feature = "scene")]
pub fn frame(data: &[u8]) {
    let Some(frame) = frame_of_bytes(data) else { return };
    if frame.validate().is_err() {
        return;
    }
    for preset in [crate::Preset::Paper, crate::Preset::Challenge] {
        let _ = crate::scene::FrameInputs::new(&frame, preset);
        if let Ok(g) = crate::scene::georef::Georef::new(&frame, preset) {
            let c = g.world_to_cell(crate::scene::georef::Grid::Input, 1.0, 2.0);
            let _ = g.cell_to_world(crate::scene::georef::Grid::Output, c);
        }
    }
}

/// A frame from fuzz bytes: a header of counts (agents, map points, lights, the ego, flags for
/// ragged arrays), then values read cyclically from the rest.
#[cfg(feature = "scene")]
fn frame_of_bytes(data: &[u8]) -> Option<crate::scene::Frame> {
    use crate::scene::frame::{Agents, Lights, MapPoints, ObjectType, Tracks, HISTORY};
    let (header, body) = data.split_first_chunk::<6>()?;
    if body.len() < 8 {
        return None;
    }
    let (n, m, l) = (header[0] as usize % 48, header[1] as usize * 4, header[2] as usize % 20);
    let ragged = header[4];
    let mut at = 0usize;
    let mut f64s = || {
        let i = at % (body.len() - 7);
        at += 8;
        f64::from_le_bytes(body[i..i + 8].try_into().expect("8 bytes"))
    };
    let steps = if ragged & 1 == 1 { HISTORY - 1 } else { HISTORY };
    let k = n * steps - usize::from(ragged & 2 == 2 && n > 0);
    let mut floats = |count: usize| -> Vec<f32> { (0..count).map(|_| f64s() as f32).collect() };
    let (heading, length, width, vx, vy) = (floats(k), floats(k), floats(k), floats(k), floats(k));
    let mut f64s_vec = |count: usize| -> Vec<f64> { (0..count).map(|_| f64s()).collect() };
    let (x, y) = (f64s_vec(k), f64s_vec(n * steps));
    let (mx, my, mz) = (f64s_vec(m), f64s_vec(m), f64s_vec(m));
    let (lx, ly) = (f64s_vec(l), f64s_vec(l));
    let byte = |i: usize| body[i % body.len()];
    let history = Tracks {
        steps,
        x,
        y,
        heading,
        length,
        width,
        vx,
        vy,
        valid: (0..n * steps).map(|i| byte(i) & 1 == 1 || i % steps == steps - 1).collect(),
        ..Tracks::default()
    };
    let kind = (0..n).map(|a| ObjectType::from_code(i64::from(byte(a) % 5)).unwrap_or(ObjectType::Other)).collect();
    let map = MapPoints {
        x: mx,
        y: my,
        z: mz,
        kind: (0..m).map(|i| i32::from(byte(3 * i) % 24)).collect(),
        id: (0..m).map(|i| i64::from(byte(i) / 16)).collect(),
    };
    let lights = Lights { x: lx, y: ly, state: (0..l).map(|i| i32::from(byte(7 * i) % 10)).collect() };
    let agents = Agents { kind, id: Vec::new(), history };
    Some(crate::scene::Frame { scenario_id: String::new(), agents, ego: header[3] as usize % (n + 1), map, lights })
}

/// A TF checkpoint's `.index` file: the table and every entry decoded and checked.
#[cfg(feature = "tf-import")]
pub fn tf_index(data: &[u8]) {
    let _ = crate::weights::tf_import::bundle::Bundle::from_index(data, "fuzz.tf".into(), "fuzz.tf.index");
}

/// A TF checkpoint: `u16` length `L` (little-endian), then `L` bytes of index, then the data
/// shard; every entry of shard 0 is read and checked against its CRC.
#[cfg(feature = "tf-import")]
pub fn tf_bundle(data: &[u8]) {
    use crate::weights::tf_import::bundle::{read_entry, Bundle};
    let Some((len, rest)) = data.split_first_chunk::<2>() else { return };
    let split = (u16::from_le_bytes(*len) as usize).min(rest.len());
    let (index, shard) = rest.split_at(split);
    let Ok(bundle) = Bundle::from_index(index, "fuzz.tf".into(), "fuzz.tf.index") else { return };
    let mut shard = std::io::Cursor::new(shard);
    for e in bundle.entries.values().filter(|e| e.shard == 0) {
        let _ = read_entry(&mut shard, e, "fuzz.tf.data-00000-of-00001");
    }
}

/// An eval part file: parsed, checked, merged with itself as shard 0 of 1, summarised; the same
/// bytes as a progress file (`eval --resume`).
#[cfg(feature = "eval")]
pub fn eval_part(data: &[u8]) {
    if let Ok(p) = crate::eval::ProgressFile::from_json(data, "fuzz") {
        let _ = p.key.differences(&p.key);
        let _ = p.aggregate.summary();
    }
    let Ok(mut part) = crate::eval::Part::from_json(data, "fuzz") else { return };
    let _ = part.aggregate.summary().to_json();
    part.shard = 0;
    part.shards = 1;
    if let Ok(agg) = crate::eval::merge(&[("a".into(), part.clone())]) {
        let _ = agg.summary();
    }
    let mut twice = part.aggregate.clone();
    let _ = twice.merge(&part.aggregate);
}

/// A submission shard: decoded, every waypoint of the first scenarios inflated and size-checked
/// (a few: more inflate the same code again, slowly).
#[cfg(feature = "submit")]
pub fn submission(data: &[u8]) {
    let Ok(sub) = crate::submit::decode_submission(data, "fuzz") else { return };
    for p in sub.scenario_predictions.iter().take(4) {
        for w in &p.waypoints {
            let _ = crate::submit::unpack_waypoint(w);
        }
    }
}
