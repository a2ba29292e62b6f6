//! The Waymo Open Motion Dataset `tf.Example` features, checked against the fixed shapes
//! `occupancy_flow_data.parse_tf_example` declares and decoded into a [`Scene`].
//!
//! Every feature of that schema must be present with the right list type and length (as
//! TensorFlow's `FixedLenFeature` parser requires); other features are ignored. The 128 agent
//! rows become the frame's agents (in row order, WOMD's padding rows left out), past (10) and
//! current (1) states their history, the 80 future states the scene's future; the valid
//! road-graph samples become the map, the current step's valid lights the lights.

use super::example::{Example, Kind};
use super::frame::{Agents, Frame, Lights, MapPoints, ObjectType, Scene, Tracks, FUTURE, MAX_LIGHT_STATE, MAX_ROAD_TYPE};
use crate::error::{Error, Result};
use prost::Message;

/// Agent slots per scenario (`state/*` features are `[128, steps]`).
pub const AGENTS: usize = 128;
/// History steps before the current one (10 Hz, so 1 s).
pub const PAST: usize = 10;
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

/// The features of one example, checked against the schema.
struct Checked<'a> {
    index: usize,
    ex: &'a Example,
}

impl Checked<'_> {
    fn err(&self, name: &str, problem: impl std::fmt::Display) -> Error {
        Error::record("", self.index as u64, format!("feature `{name}`: {problem}"))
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
    /// A per-agent-and-step field of every agent row over the history (past, current) or the
    /// future, laid out `[row][step]`.
    fn steps<T: Copy>(&self, field: &str, future: bool, get: impl Fn(&Self, &str) -> Result<Vec<T>>) -> Result<Vec<T>> {
        if future {
            return get(self, &format!("state/future/{field}"));
        }
        let past = get(self, &format!("state/past/{field}"))?;
        let current = get(self, &format!("state/current/{field}"))?;
        let mut out = Vec::with_capacity(AGENTS * (PAST + 1));
        for a in 0..AGENTS {
            out.extend_from_slice(&past[a * PAST..(a + 1) * PAST]);
            out.push(current[a]);
        }
        Ok(out)
    }

    /// The tracks of the agent rows `rows` over the history or the future.
    fn tracks(&self, rows: &[usize], future: bool) -> Result<Tracks> {
        let steps = if future { FUTURE } else { PAST + 1 };
        let f = |c: &Checked, n: &str| c.finite(n).map(|v| v.to_vec());
        let keep =
            |v: Vec<f32>| -> Vec<f32> { rows.iter().flat_map(|&r| v[r * steps..(r + 1) * steps].iter().copied()).collect() };
        let wide = |v: Vec<f32>| -> Vec<f64> { keep(v).into_iter().map(f64::from).collect() };
        let valid = self.steps("valid", future, |c, n| Ok(c.ints(n).to_vec()))?;
        Ok(Tracks {
            steps,
            x: wide(self.steps("x", future, f)?),
            y: wide(self.steps("y", future, f)?),
            z: wide(self.steps("z", future, f)?),
            heading: keep(self.steps("bbox_yaw", future, f)?),
            length: keep(self.steps("length", future, f)?),
            width: keep(self.steps("width", future, f)?),
            height: keep(self.steps("height", future, f)?),
            vx: keep(self.steps("velocity_x", future, f)?),
            vy: keep(self.steps("velocity_y", future, f)?),
            valid: rows.iter().flat_map(|&r| valid[r * steps..(r + 1) * steps].iter().map(|&v| v != 0)).collect(),
        })
    }

    /// The agent rows that are agents (not WOMD's padding: type -1, never valid) with their
    /// types, and the SDC's position among them.
    fn agent_rows(&self) -> Result<(Vec<usize>, Vec<ObjectType>, usize)> {
        let types = self.finite("state/type")?;
        let valid_any = |r: usize| {
            ["state/past/valid", "state/current/valid", "state/future/valid"].iter().any(|n| {
                let v = self.ints(n);
                let steps = v.len() / AGENTS;
                v[r * steps..(r + 1) * steps].iter().any(|&x| x != 0)
            })
        };
        let (mut rows, mut kinds) = (Vec::new(), Vec::new());
        for (r, &t) in types.iter().enumerate() {
            if t == -1.0 {
                if valid_any(r) {
                    return Err(self.err("state/type", format!("row {r} is -1 (padding) but has valid states")));
                }
                continue;
            }
            match ObjectType::from_code(t as i64).filter(|k| k.code() as f32 == t) {
                Some(k) => {
                    rows.push(r);
                    kinds.push(k);
                }
                None => return Err(self.err("state/type", format!("row {r} is {t}, not a WOMD object type (0..=4)"))),
            }
        }
        let is_sdc = self.ints("state/is_sdc");
        let sdcs: Vec<usize> = (0..AGENTS).filter(|&a| is_sdc[a] == 1).collect();
        let sdc = match sdcs[..] {
            [a] => a,
            [] => return Err(self.err("state/is_sdc", "no agent is the SDC")),
            _ => return Err(self.err("state/is_sdc", format!("{} agents are marked as the SDC (rows {sdcs:?})", sdcs.len()))),
        };
        let ego = rows.iter().position(|&r| r == sdc).ok_or_else(|| self.err("state/is_sdc", format!("row {sdc} is padding")))?;
        Ok((rows, kinds, ego))
    }

    /// The valid road-graph samples.
    fn map(&self) -> Result<MapPoints> {
        let xyz = self.finite("roadgraph_samples/xyz")?;
        let (kind, id, valid) =
            (self.ints("roadgraph_samples/type"), self.ints("roadgraph_samples/id"), self.ints("roadgraph_samples/valid"));
        let mut map = MapPoints::default();
        for i in (0..ROADGRAPH).filter(|&i| valid[i] != 0) {
            let t = i32::try_from(kind[i])
                .ok()
                .filter(|t| (0..=MAX_ROAD_TYPE).contains(t))
                .ok_or_else(|| self.err("roadgraph_samples/type", format!("sample {i} is {}, not a road-graph type", kind[i])))?;
            map.push_polyline(id[i], t, &[[xyz[3 * i] as f64, xyz[3 * i + 1] as f64, xyz[3 * i + 2] as f64]]);
        }
        Ok(map)
    }

    /// The valid traffic lights of the current step.
    fn lights(&self) -> Result<Lights> {
        let (x, y) = (self.floats("traffic_light_state/current/x"), self.floats("traffic_light_state/current/y"));
        let (state, valid) = (self.ints("traffic_light_state/current/state"), self.ints("traffic_light_state/current/valid"));
        let mut lights = Lights::default();
        for k in (0..LIGHTS).filter(|&k| valid[k] != 0) {
            let s = i32::try_from(state[k]).ok().filter(|s| (0..=MAX_LIGHT_STATE).contains(s)).ok_or_else(|| {
                self.err("traffic_light_state/current/state", format!("light {k} is {}, not a signal state", state[k]))
            })?;
            for (name, v) in [("x", x[k]), ("y", y[k])] {
                if !v.is_finite() {
                    return Err(self.err(&format!("traffic_light_state/current/{name}"), format!("light {k} is {v}")));
                }
            }
            lights.x.push(x[k] as f64);
            lights.y.push(y[k] as f64);
            lights.state.push(s);
        }
        Ok(lights)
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
        return Err(Error::format_record(
            "",
            index as u64,
            format!(
                "this is a WOMD `Scenario` record{id}, not a `tf.Example`: read it with `scene::scenario::decode` \
                 (`scene::decode_record` and `strajnet scene` read both kinds), or use the Waymo Open Motion Dataset's \
                 `tf_example/` files (e.g. `uncompressed/tf_example/validation/validation_tfexample.tfrecord-00000-of-00150`)"
            ),
        ));
    }
    Example::decode(payload).map_err(|e| Error::format_record("", index as u64, format!("not a valid tf.Example: {e}")))
}

/// Decode a serialized `tf.Example` into a [`Scene`]; `index` (the record's position) names it
/// in errors. Agent rows keep their order, without WOMD's padding rows; the map keeps the valid
/// road-graph samples in order; the lights are the current step's valid ones. A WOMD `Scenario`
/// record is a named error ([`scenario_record_id`]; [`super::scenario::decode`] reads it, and
/// [`super::decode_record`] reads either kind).
pub fn decode(payload: &[u8], index: usize) -> Result<Scene> {
    let ex = decode_example(payload, index)?;
    let c = Checked { index, ex: &ex };
    for (name, ty, n) in schema() {
        c.check(&name, ty, n)?;
    }
    let scenario_id = match c.kind("scenario/id")? {
        Kind::BytesList(b) => String::from_utf8_lossy(&b.value[0]).into_owned(),
        _ => unreachable!("checked above"),
    };
    let (rows, kind, ego) = c.agent_rows()?;
    let ids = c.finite("state/id")?;
    let agents = Agents { id: rows.iter().map(|&r| ids[r] as i64).collect(), kind, history: c.tracks(&rows, false)? };
    let frame = Frame { scenario_id, agents, ego, map: c.map()?, lights: c.lights()? };
    let scene = Scene { frame, future: c.tracks(&rows, true)? };
    scene.validate().map_err(|e| frame_error(e, index))?;
    Ok(scene)
}

/// A frame problem of record `index` as a record error.
pub(crate) fn frame_error(e: Error, index: usize) -> Error {
    match e {
        Error::Frame { field, problem } => Error::record("", index as u64, format!("{field}: {problem}")),
        e => e,
    }
}

/// Only the `scenario/id` of a serialized example (checked as in [`decode`]).
pub fn scenario_id(payload: &[u8], index: usize) -> Result<String> {
    let ex = decode_example(payload, index)?;
    let c = Checked { index, ex: &ex };
    c.check("scenario/id", Ty::Bytes, 1)?;
    match c.kind("scenario/id")? {
        Kind::BytesList(b) => Ok(String::from_utf8_lossy(&b.value[0]).into_owned()),
        _ => unreachable!("checked above"),
    }
}
