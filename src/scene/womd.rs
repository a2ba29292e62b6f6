//! The Waymo Open Motion Dataset `tf.Example` features, decoded and checked against the fixed
//! shapes `occupancy_flow_data.parse_tf_example` declares.
//!
//! Every feature of that schema must be present with the right list type and length (as
//! TensorFlow's `FixedLenFeature` parser requires); other features are ignored. The fields the
//! scene pipeline uses are kept, agent states concatenated over past (10), current (1) and future
//! (80) steps.

use super::example::{Example, Kind};
use crate::error::{Error, Result};
use prost::Message;

/// Agent slots per scenario (`state/*` features are `[128, steps]`).
pub const AGENTS: usize = 128;
/// History steps before the current one (10 Hz, so 1 s).
pub const PAST: usize = 10;
/// Future steps after the current one (10 Hz, so 8 s).
pub const FUTURE: usize = 80;
/// Past + current + future steps; step 10 is the current one.
pub const STEPS: usize = PAST + 1 + FUTURE;
/// Index of the current step in the concatenated steps.
pub const CURRENT: usize = PAST;
/// Road-graph samples per scenario (`roadgraph_samples/*`).
pub const ROADGRAPH: usize = 20_000;
/// Traffic-light slots per step (`traffic_light_state/*`).
pub const LIGHTS: usize = 16;

/// The value type a feature must have.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Ty {
    Bytes,
    Float,
    Int,
}

impl Ty {
    fn name(self) -> &'static str {
        match self {
            Ty::Bytes => "bytes_list",
            Ty::Float => "float_list",
            Ty::Int => "int64_list",
        }
    }
}

/// The per-step agent fields of the schema and their types.
const STATE_FIELDS: [(&str, Ty); 12] = [
    ("bbox_yaw", Ty::Float),
    ("height", Ty::Float),
    ("length", Ty::Float),
    ("timestamp_micros", Ty::Int),
    ("valid", Ty::Int),
    ("vel_yaw", Ty::Float),
    ("velocity_x", Ty::Float),
    ("velocity_y", Ty::Float),
    ("width", Ty::Float),
    ("x", Ty::Float),
    ("y", Ty::Float),
    ("z", Ty::Float),
];

/// The whole schema: (name, type, number of values).
fn schema() -> Vec<(String, Ty, usize)> {
    let mut s: Vec<(String, Ty, usize)> = vec![
        ("scenario/id".into(), Ty::Bytes, 1),
        ("roadgraph_samples/dir".into(), Ty::Float, ROADGRAPH * 3),
        ("roadgraph_samples/id".into(), Ty::Int, ROADGRAPH),
        ("roadgraph_samples/type".into(), Ty::Int, ROADGRAPH),
        ("roadgraph_samples/valid".into(), Ty::Int, ROADGRAPH),
        ("roadgraph_samples/xyz".into(), Ty::Float, ROADGRAPH * 3),
        ("state/id".into(), Ty::Float, AGENTS),
        ("state/type".into(), Ty::Float, AGENTS),
        ("state/is_sdc".into(), Ty::Int, AGENTS),
        ("state/tracks_to_predict".into(), Ty::Int, AGENTS),
    ];
    for (time, steps) in [("current", 1), ("future", FUTURE), ("past", PAST)] {
        for (field, ty) in STATE_FIELDS {
            s.push((format!("state/{time}/{field}"), ty, AGENTS * steps));
        }
    }
    for (time, steps) in [("current", 1), ("past", PAST)] {
        for (field, ty) in [("state", Ty::Int), ("valid", Ty::Int), ("x", Ty::Float), ("y", Ty::Float), ("z", Ty::Float)] {
            s.push((format!("traffic_light_state/{time}/{field}"), ty, LIGHTS * steps));
        }
    }
    s
}

/// One decoded scenario (only what the scene pipeline reads).
#[derive(Clone, Debug)]
pub struct Womd {
    /// `scenario/id`.
    pub scenario_id: String,
    /// `state/type` (1 vehicle, 2 pedestrian, 3 cyclist, 4 other, -1 padding).
    pub agent_type: Vec<f32>,
    /// `state/is_sdc` per agent (1 for the self-driving car).
    pub is_sdc: Vec<i64>,
    /// World x, metres. Like every per-agent-and-step field: `[AGENTS * STEPS]`, index
    /// `agent * STEPS + step`.
    pub x: Vec<f32>,
    /// World y, metres.
    pub y: Vec<f32>,
    /// World z, metres.
    pub z: Vec<f32>,
    /// Box heading, radians (world frame).
    pub bbox_yaw: Vec<f32>,
    /// Box length, metres.
    pub length: Vec<f32>,
    /// Box width, metres.
    pub width: Vec<f32>,
    /// Velocity x, m/s (world frame).
    pub velocity_x: Vec<f32>,
    /// Velocity y, m/s (world frame).
    pub velocity_y: Vec<f32>,
    /// Validity of the state (1 valid, 0 padding).
    pub valid: Vec<i64>,
    /// `roadgraph_samples/xyz`, metres, `[20000,3]`.
    pub rg_xyz: Vec<f32>,
    /// `roadgraph_samples/dir`, unit direction to the next sample, `[20000,3]`.
    pub rg_dir: Vec<f32>,
    /// `roadgraph_samples/type` (lane, road line, edge, ... codes), `[20000]`.
    pub rg_type: Vec<i64>,
    /// `roadgraph_samples/id`, the polyline a sample belongs to, `[20000]`.
    pub rg_id: Vec<i64>,
    /// `roadgraph_samples/valid` (1 valid), `[20000]`.
    pub rg_valid: Vec<i64>,
    /// `traffic_light_state/current/x`, metres. The `tl_*` fields are the current step's `[16]`
    /// light slots.
    pub tl_x: Vec<f32>,
    /// `traffic_light_state/current/y`, metres.
    pub tl_y: Vec<f32>,
    /// `traffic_light_state/current/state` (signal state code).
    pub tl_state: Vec<i64>,
    /// `traffic_light_state/current/valid` (1 valid).
    pub tl_valid: Vec<i64>,
}

/// The features of one example, checked against the schema.
struct Checked<'a> {
    index: usize,
    ex: &'a Example,
}

impl Checked<'_> {
    fn err(&self, name: &str, problem: impl std::fmt::Display) -> Error {
        Error::bad_record("", self.index as u64, format!("feature `{name}`: {problem}"))
    }
    fn kind(&self, name: &str) -> Result<&Kind> {
        self.ex
            .features
            .as_ref()
            .and_then(|f| f.feature.get(name))
            .and_then(|f| f.kind.as_ref())
            .ok_or_else(|| self.err(name, "missing"))
    }
    fn check(&self, name: &str, ty: Ty, n: usize) -> Result<()> {
        let kind = self.kind(name)?;
        let len = match (kind, ty) {
            (Kind::BytesList(b), Ty::Bytes) => b.value.len(),
            (Kind::FloatList(f), Ty::Float) => f.value.len(),
            (Kind::Int64List(i), Ty::Int) => i.value.len(),
            (k, _) => return Err(self.err(name, format!("is a {}, expected a {}", k.name(), ty.name()))),
        };
        if len != n {
            return Err(self.err(name, format!("has {len} values, expected {n}")));
        }
        Ok(())
    }
    fn floats(&self, name: &str) -> &[f32] {
        match self.kind(name) {
            Ok(Kind::FloatList(f)) => &f.value,
            _ => &[],
        }
    }
    fn ints(&self, name: &str) -> &[i64] {
        match self.kind(name) {
            Ok(Kind::Int64List(i)) => &i.value,
            _ => &[],
        }
    }
    /// Finite floats (the pipeline's arithmetic must not see NaN or infinity).
    fn finite(&self, name: &str) -> Result<&[f32]> {
        let v = self.floats(name);
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(self.err(name, format!("value {i} is {} (not finite)", v[i])));
        }
        Ok(v)
    }
    /// A state field over past, current and future, laid out `[agent][step]`.
    fn state<T: Copy + Default>(&self, field: &str, get: impl Fn(&Self, &str) -> Result<Vec<T>>) -> Result<Vec<T>> {
        let past = get(self, &format!("state/past/{field}"))?;
        let current = get(self, &format!("state/current/{field}"))?;
        let future = get(self, &format!("state/future/{field}"))?;
        let mut out = vec![T::default(); AGENTS * STEPS];
        for a in 0..AGENTS {
            let row = &mut out[a * STEPS..(a + 1) * STEPS];
            row[..PAST].copy_from_slice(&past[a * PAST..(a + 1) * PAST]);
            row[PAST] = current[a];
            row[PAST + 1..].copy_from_slice(&future[a * FUTURE..(a + 1) * FUTURE]);
        }
        Ok(out)
    }
}

/// Read a protobuf varint at `*i`.
fn varint(b: &[u8], i: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let c = *b.get(*i)?;
        *i += 1;
        v |= ((c & 0x7f) as u64) << shift;
        if c < 0x80 {
            return Some(v);
        }
    }
    None
}

/// If `payload` is a serialized WOMD `Scenario` (`scenario.proto`) rather than a `tf.Example`,
/// its `scenario_id` (empty if it has none).
///
/// The test reads the message's top-level fields without decoding them: a `tf.Example` has one
/// field, 1 (`features`, length-delimited). A `Scenario` record parses as a sequence of
/// well-formed fields whose known numbers carry their declared wire types (1 `timestamps_seconds`
/// fixed64 or packed, 2 `tracks`, 5 `scenario_id`, 7 / 8 / 11 / 12 / 13 messages, 4
/// `objects_of_interest` varint or packed, 6 `sdc_track_index` and 10 `current_time_index`
/// varints) and holds `tracks` or `scenario_id`.
pub fn scenario_record_id(payload: &[u8]) -> Option<String> {
    let (mut i, mut id, mut scenario_fields) = (0usize, None, false);
    while i < payload.len() {
        let tag = varint(payload, &mut i)?;
        let (field, wire) = (tag >> 3, (tag & 7) as u8);
        let allowed: &[u8] = match field {
            0 => return None,
            1 => &[1, 2],
            2 | 3 | 5 | 7 | 8 | 11 | 12 | 13 => &[2],
            4 => &[0, 2],
            6 | 10 => &[0],
            _ => &[0, 1, 2, 5],
        };
        if !allowed.contains(&wire) {
            return None;
        }
        match wire {
            0 => {
                varint(payload, &mut i)?;
            }
            1 => i = i.checked_add(8).filter(|&e| e <= payload.len())?,
            5 => i = i.checked_add(4).filter(|&e| e <= payload.len())?,
            _ => {
                let len = varint(payload, &mut i)? as usize;
                let end = i.checked_add(len).filter(|&e| e <= payload.len())?;
                if field == 5 {
                    id = Some(String::from_utf8_lossy(&payload[i..end]).into_owned());
                }
                i = end;
            }
        }
        scenario_fields |= field == 2 || field == 5;
    }
    scenario_fields.then(|| id.unwrap_or_default())
}

/// Decode the payload as a `tf.Example`, or say what else it is.
fn decode_example(payload: &[u8], index: usize) -> Result<Example> {
    if let Some(id) = scenario_record_id(payload) {
        let id = if id.is_empty() { String::new() } else { format!(" (scenario `{id}`)") };
        return Err(Error::record(
            "",
            index as u64,
            format!(
                "this is a WOMD `Scenario` record{id}, not a `tf.Example`: strajnet reads the Waymo Open Motion \
                 Dataset's `tf_example/` files (e.g. `uncompressed/tf_example/validation/validation_tfexample.tfrecord-00000-of-00150`), \
                 not the `scenario/` ones"
            ),
        ));
    }
    Example::decode(payload).map_err(|e| Error::record("", index as u64, format!("not a valid tf.Example: {e}")))
}

impl Womd {
    /// Decode a serialized `tf.Example`; `index` (the record's position) names it in errors. A WOMD
    /// `Scenario` record is a named error ([`scenario_record_id`]).
    pub fn decode(payload: &[u8], index: usize) -> Result<Womd> {
        let ex = decode_example(payload, index)?;
        let c = Checked { index, ex: &ex };
        for (name, ty, n) in schema() {
            c.check(&name, ty, n)?;
        }
        let scenario_id = match c.kind("scenario/id")? {
            Kind::BytesList(b) => String::from_utf8_lossy(&b.value[0]).into_owned(),
            _ => unreachable!("checked above"),
        };
        let f = |c: &Checked, n: &str| c.finite(n).map(|v| v.to_vec());
        let i = |c: &Checked, n: &str| Ok(c.ints(n).to_vec());
        Ok(Womd {
            scenario_id,
            agent_type: c.finite("state/type")?.to_vec(),
            is_sdc: c.ints("state/is_sdc").to_vec(),
            x: c.state("x", f)?,
            y: c.state("y", f)?,
            z: c.state("z", f)?,
            bbox_yaw: c.state("bbox_yaw", f)?,
            length: c.state("length", f)?,
            width: c.state("width", f)?,
            velocity_x: c.state("velocity_x", f)?,
            velocity_y: c.state("velocity_y", f)?,
            valid: c.state("valid", i)?,
            rg_xyz: c.finite("roadgraph_samples/xyz")?.to_vec(),
            rg_dir: c.floats("roadgraph_samples/dir").to_vec(),
            rg_type: c.ints("roadgraph_samples/type").to_vec(),
            rg_id: c.ints("roadgraph_samples/id").to_vec(),
            rg_valid: c.ints("roadgraph_samples/valid").to_vec(),
            tl_x: c.floats("traffic_light_state/current/x").to_vec(),
            tl_y: c.floats("traffic_light_state/current/y").to_vec(),
            tl_state: c.ints("traffic_light_state/current/state").to_vec(),
            tl_valid: c.ints("traffic_light_state/current/valid").to_vec(),
        })
    }

    /// Only the `scenario/id` of a serialized example (checked as in [`Womd::decode`]).
    pub fn scenario_id(payload: &[u8], index: usize) -> Result<String> {
        let ex = decode_example(payload, index)?;
        let c = Checked { index, ex: &ex };
        c.check("scenario/id", Ty::Bytes, 1)?;
        match c.kind("scenario/id")? {
            Kind::BytesList(b) => Ok(String::from_utf8_lossy(&b.value[0]).into_owned()),
            _ => unreachable!("checked above"),
        }
    }

    /// The slot of the self-driving car (`state/is_sdc == 1`); exactly one is required.
    pub fn sdc_index(&self, index: usize) -> Result<usize> {
        let sdcs: Vec<usize> = (0..AGENTS).filter(|&a| self.is_sdc[a] == 1).collect();
        match sdcs[..] {
            [a] => Ok(a),
            [] => Err(Error::bad_record("", index as u64, "feature `state/is_sdc`: no agent is the SDC")),
            _ => Err(Error::bad_record(
                "",
                index as u64,
                format!("feature `state/is_sdc`: {} agents are marked as the SDC (slots {sdcs:?})", sdcs.len()),
            )),
        }
    }

    /// Index of `(agent, step)` in the per-agent-and-step fields (`agent * STEPS + step`).
    pub fn at(&self, agent: usize, step: usize) -> usize {
        agent * STEPS + step
    }
}
