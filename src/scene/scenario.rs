//! WOMD `Scenario` protos (`scenario.proto`, `map.proto`) into [`Scene`]s, by the rules of
//! Waymo's own converter (`ScenarioToExample` in `data_conversion/scenario_conversion.cc`) with
//! the configuration of the released `tf_example` files, so that a scenario gives the scene
//! that [`super::womd::decode`] gives on the `tf.Example` the converter makes of it, field for
//! field.
//!
//! What the converter does, and so what is done here:
//! - **Agents.** The current step is step 10 (11 past-and-current steps, 80 future ones),
//!   whatever `current_time_index` says. The modeled agents are the `tracks_to_predict` that
//!   are valid at the current step (at most 8), sorted by track id; then every other track,
//!   sorted by the converter's comparator (valid at the current step first, by distance to the
//!   SDC; then by number of valid states, most first) with libstdc++'s `std::sort`
//!   ([`super::cxx_sort`]: the sort is unstable and tied tracks come out in its order, not in
//!   track order); the rows stop at 128. A state is the `ObjectState` cast to f32 where it is
//!   valid (positions are f64 in a [`Scene`], holding those f32 values), -1 in every field where
//!   it is invalid, missing (a track shorter than 91 steps) or the track is `TYPE_UNSET`. Track
//!   ids are written as floats: an id is `id as f32`.
//! - **Road graph.** Features by type (lanes, road lines, stop signs, crosswalks, speed bumps,
//!   road edges, then the rest: driveways), each type in `map_features` order; polylines
//!   resampled every 0.5 m (linear or Catmull-Rom interpolation in f64, here the source points
//!   themselves since both spacings are 0.5 m) plus their last point unless within 1 cm; stop
//!   signs one point; polygons sampled along each side every metre or less and closed with
//!   their first vertex; everything cut at 20,000 samples; points cast to f32; type codes as
//!   in the released files (lanes 0..3, road lines 5..13, road edges 14..16, stop signs 17,
//!   crosswalks 18, speed bumps 19, driveways 20); the id is the feature's id.
//! - **Lights.** The first 16 lane states of the current step's `DynamicMapState`, in proto
//!   order: the stop point cast to f32, the state's enum value.
//!
//! `scenario.proto` is proto2: an enum field holding a value the enum lacks reads as the last
//! known value it was given, else its default (C++ keeps the unknown one aside), and strings
//! are not checked for UTF-8; both are read so here. A field sent with another wire type than
//! its declared one is skipped by C++ but is a decode error here.
//!
//! Where the converter fails (`ValidateScenarioProto`, its `CHECK`s, no modeled agent) or would
//! read out of bounds (fewer than 11 steps, an empty polygon), and where the `tf.Example` it
//! writes would be refused by [`super::womd::decode`] (a value that is not finite as an f32, an
//! SDC that is not among the rows or not valid now), the result is an error naming the record.

use super::cxx_sort::std_sort;
use super::frame::{Agents, Frame, Lights, MapPoints, ObjectType, Scene, Tracks, CURRENT, FUTURE, HISTORY};
use super::womd::{self, frame_error};
use crate::error::{Error, Result};
use prost::Message;

// ---------------------------------------------------------------------------------------------
// The protos (field numbers from scenario.proto and map.proto; fields the converter does not
// read are left out and skipped when decoding).

/// `waymo.open_dataset.Scenario`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Scenario {
    /// `timestamps_seconds` (1): one per step, 10 Hz.
    #[prost(double, repeated, packed = "false", tag = "1")]
    pub timestamps_seconds: Vec<f64>,
    /// `tracks` (2): every object, one state per timestamp each.
    #[prost(message, repeated, tag = "2")]
    pub tracks: Vec<Track>,
    /// `scenario_id` (5), as bytes (proto2 strings are not checked for UTF-8).
    #[prost(bytes = "vec", optional, tag = "5")]
    pub scenario_id: Option<Vec<u8>>,
    /// `sdc_track_index` (6): the self-driving car's index in `tracks`.
    #[prost(int32, optional, tag = "6")]
    pub sdc_track_index: Option<i32>,
    /// `dynamic_map_states` (7): the traffic lights, one entry per step.
    #[prost(message, repeated, tag = "7")]
    pub dynamic_map_states: Vec<DynamicMapState>,
    /// `map_features` (8): the static map.
    #[prost(message, repeated, tag = "8")]
    pub map_features: Vec<MapFeature>,
    /// `current_time_index` (10); the converter does not read it (its current step is 10).
    #[prost(int32, optional, tag = "10")]
    pub current_time_index: Option<i32>,
    /// `tracks_to_predict` (11).
    #[prost(message, repeated, tag = "11")]
    pub tracks_to_predict: Vec<RequiredPrediction>,
}

/// `waymo.open_dataset.Track`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Track {
    /// `id` (1).
    #[prost(int32, optional, tag = "1")]
    pub id: Option<i32>,
    /// `object_type` (2), `Track.ObjectType`: every value sent, read with [`closed_enum`]
    /// (unset 0, vehicle 1, pedestrian 2, cyclist 3, other 4).
    #[prost(int32, repeated, packed = "false", tag = "2")]
    pub object_type: Vec<i32>,
    /// `states` (3): one per timestamp.
    #[prost(message, repeated, tag = "3")]
    pub states: Vec<ObjectState>,
}

/// `waymo.open_dataset.ObjectState`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct ObjectState {
    /// `center_x` (2), metres.
    #[prost(double, optional, tag = "2")]
    pub center_x: Option<f64>,
    /// `center_y` (3), metres.
    #[prost(double, optional, tag = "3")]
    pub center_y: Option<f64>,
    /// `center_z` (4), metres.
    #[prost(double, optional, tag = "4")]
    pub center_z: Option<f64>,
    /// `length` (5), metres.
    #[prost(float, optional, tag = "5")]
    pub length: Option<f32>,
    /// `width` (6), metres.
    #[prost(float, optional, tag = "6")]
    pub width: Option<f32>,
    /// `height` (7), metres.
    #[prost(float, optional, tag = "7")]
    pub height: Option<f32>,
    /// `heading` (8), radians.
    #[prost(float, optional, tag = "8")]
    pub heading: Option<f32>,
    /// `velocity_x` (9), m/s.
    #[prost(float, optional, tag = "9")]
    pub velocity_x: Option<f32>,
    /// `velocity_y` (10), m/s.
    #[prost(float, optional, tag = "10")]
    pub velocity_y: Option<f32>,
    /// `valid` (11).
    #[prost(bool, optional, tag = "11")]
    pub valid: Option<bool>,
}

/// `waymo.open_dataset.DynamicMapState`: the traffic lights of one step.
#[derive(Clone, PartialEq, prost::Message)]
pub struct DynamicMapState {
    /// `lane_states` (1).
    #[prost(message, repeated, tag = "1")]
    pub lane_states: Vec<TrafficSignalLaneState>,
}

/// `waymo.open_dataset.TrafficSignalLaneState`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct TrafficSignalLaneState {
    /// `lane` (1): the controlled lane's feature id.
    #[prost(int64, optional, tag = "1")]
    pub lane: Option<i64>,
    /// `state` (2), `TrafficSignalLaneState.State` (0..=8): every value sent, read with
    /// [`closed_enum`].
    #[prost(int32, repeated, packed = "false", tag = "2")]
    pub state: Vec<i32>,
    /// `stop_point` (3).
    #[prost(message, optional, tag = "3")]
    pub stop_point: Option<MapPoint>,
}

/// `waymo.open_dataset.MapFeature`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct MapFeature {
    /// `id` (1).
    #[prost(int64, optional, tag = "1")]
    pub id: Option<i64>,
    /// The `feature_data` oneof.
    #[prost(oneof = "FeatureData", tags = "3, 4, 5, 7, 8, 9, 10")]
    pub feature_data: Option<FeatureData>,
}

/// The `feature_data` oneof of a [`MapFeature`].
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum FeatureData {
    /// `lane` (3).
    #[prost(message, tag = "3")]
    Lane(LaneCenter),
    /// `road_line` (4).
    #[prost(message, tag = "4")]
    RoadLine(RoadLine),
    /// `road_edge` (5).
    #[prost(message, tag = "5")]
    RoadEdge(RoadEdge),
    /// `stop_sign` (7).
    #[prost(message, tag = "7")]
    StopSign(StopSign),
    /// `crosswalk` (8).
    #[prost(message, tag = "8")]
    Crosswalk(Polygon),
    /// `speed_bump` (9).
    #[prost(message, tag = "9")]
    SpeedBump(Polygon),
    /// `driveway` (10).
    #[prost(message, tag = "10")]
    Driveway(Polygon),
}

/// `waymo.open_dataset.LaneCenter` (the parts the converter reads).
#[derive(Clone, PartialEq, prost::Message)]
pub struct LaneCenter {
    /// `type` (2), `LaneCenter.LaneType` (0..=3), read with [`closed_enum`].
    #[prost(int32, repeated, packed = "false", tag = "2")]
    pub r#type: Vec<i32>,
    /// `polyline` (8).
    #[prost(message, repeated, tag = "8")]
    pub polyline: Vec<MapPoint>,
}

/// `waymo.open_dataset.RoadLine`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct RoadLine {
    /// `type` (1), `RoadLine.RoadLineType` (0..=8), read with [`closed_enum`].
    #[prost(int32, repeated, packed = "false", tag = "1")]
    pub r#type: Vec<i32>,
    /// `polyline` (2).
    #[prost(message, repeated, tag = "2")]
    pub polyline: Vec<MapPoint>,
}

/// `waymo.open_dataset.RoadEdge`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct RoadEdge {
    /// `type` (1), `RoadEdge.RoadEdgeType` (0..=2), read with [`closed_enum`].
    #[prost(int32, repeated, packed = "false", tag = "1")]
    pub r#type: Vec<i32>,
    /// `polyline` (2).
    #[prost(message, repeated, tag = "2")]
    pub polyline: Vec<MapPoint>,
}

/// `waymo.open_dataset.StopSign` (the parts the converter reads).
#[derive(Clone, PartialEq, prost::Message)]
pub struct StopSign {
    /// `position` (2).
    #[prost(message, optional, tag = "2")]
    pub position: Option<MapPoint>,
}

/// `waymo.open_dataset.Crosswalk`, `SpeedBump` and `Driveway`: one polygon each.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Polygon {
    /// `polygon` (1): the vertices, not closed.
    #[prost(message, repeated, tag = "1")]
    pub polygon: Vec<MapPoint>,
}

/// `waymo.open_dataset.MapPoint`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct MapPoint {
    /// `x` (1), metres.
    #[prost(double, optional, tag = "1")]
    pub x: Option<f64>,
    /// `y` (2), metres.
    #[prost(double, optional, tag = "2")]
    pub y: Option<f64>,
    /// `z` (3), metres.
    #[prost(double, optional, tag = "3")]
    pub z: Option<f64>,
}

/// `waymo.open_dataset.RequiredPrediction` (the part the converter reads).
#[derive(Clone, PartialEq, prost::Message)]
pub struct RequiredPrediction {
    /// `track_index` (1): an index into `tracks`.
    #[prost(int32, optional, tag = "1")]
    pub track_index: Option<i32>,
}

/// The value of a proto2 (closed) enum field of `0..=max` that was sent as `values`: the last
/// value in range (C++ sets aside an unknown value as an unknown field, leaving the field as it
/// was), else the default, 0.
pub fn closed_enum(values: &[i32], max: i32) -> i32 {
    values.iter().rev().copied().find(|v| (0..=max).contains(v)).unwrap_or(0)
}

// ---------------------------------------------------------------------------------------------
// The converter's configuration (`MotionExampleConversionConfig` of the released files).

/// Agent rows (`max_num_agents`).
pub const MAX_NUM_AGENTS: usize = womd::AGENTS;
/// Modeled agents at most (`max_num_modeled_agents`).
pub const MAX_NUM_MODELED_AGENTS: usize = 8;
/// Steps written per agent: 11 past and current (`num_past_steps`), 80 future
/// (`num_future_steps`); the current step is step 10.
pub const NUM_STEPS: usize = HISTORY + FUTURE;
/// Road-graph samples at most (`max_roadgraph_samples`).
pub const MAX_ROADGRAPH_SAMPLES: usize = womd::ROADGRAPH;
/// Spacing of the source polylines, metres (`source_polyline_spacing`).
pub const SOURCE_POLYLINE_SPACING: f64 = 0.5;
/// Spacing of the resampled polylines, metres (`polyline_sample_spacing`).
pub const POLYLINE_SAMPLE_SPACING: f64 = 0.5;
/// Largest spacing of polygon side samples, metres (`polygon_sample_spacing`).
pub const POLYGON_SAMPLE_SPACING: f64 = 1.0;
/// Traffic-light lane states per step (`max_traffic_light_control_points_per_step`).
pub const MAX_TRAFFIC_LIGHTS: usize = womd::LIGHTS;

const _: () = assert!(HISTORY == 11 && CURRENT == 10 && FUTURE == 80);

// ---------------------------------------------------------------------------------------------
// Decoding.

/// Decode a serialized `Scenario` into a scene; `index` names the record in errors.
pub fn decode(payload: &[u8], index: usize) -> Result<Scene> {
    let scenario = Scenario::decode(payload)
        .map_err(|e| Error::format_record("", index as u64, format!("not a valid WOMD `Scenario` proto: {e}")))?;
    to_scene(&scenario, index)
}

/// The scene of a decoded `Scenario` (see the module documentation); `index` names the record
/// in errors.
pub fn to_scene(scenario: &Scenario, index: usize) -> Result<Scene> {
    let at = RecordIndex(index);
    let sdc = check_scenario(scenario, &at)?;
    let rows = agent_rows(scenario, sdc, &at)?;
    let tracks: Vec<&Track> = rows.iter().map(|&r| &scenario.tracks[r]).collect();
    let ego = rows.iter().position(|&r| r == sdc).ok_or_else(|| {
        at.err(format!(
            "the SDC (track {sdc}) is not among the {MAX_NUM_AGENTS} agent rows the converter keeps (it is not valid at \
             the current step, and no more valid states than the tracks kept)"
        ))
    })?;
    let agents = Agents {
        kind: tracks.iter().map(|t| object_type(t)).collect(),
        id: tracks.iter().map(|t| t.id() as f32 as i64).collect(),
        history: agent_states(&tracks, 0, HISTORY),
    };
    let future = agent_states(&tracks, HISTORY, FUTURE);
    check_finite_states(&agents, &future, &at)?;
    let frame = Frame {
        scenario_id: String::from_utf8_lossy(scenario.scenario_id.as_deref().unwrap_or_default()).into_owned(),
        agents,
        ego,
        map: road_graph(&scenario.map_features, &at)?,
        lights: lights(scenario, &at)?,
    };
    let scene = Scene { frame, future };
    scene.validate().map_err(|e| frame_error(e, index))?;
    Ok(scene)
}

/// The record being decoded, for errors.
struct RecordIndex(usize);

impl RecordIndex {
    fn err(&self, problem: impl std::fmt::Display) -> Error {
        Error::record("", self.0 as u64, format!("Scenario: {problem}"))
    }
}

/// The checks of the converter's `ValidateScenarioProto` and `CHECK`s, and the steps it reads
/// without checking; returns the SDC's track index.
fn check_scenario(s: &Scenario, at: &RecordIndex) -> Result<usize> {
    let steps = s.timestamps_seconds.len();
    if steps == 0 {
        return Err(at.err("no `timestamps_seconds` (an empty scenario)"));
    }
    if s.tracks.is_empty() {
        return Err(at.err("no tracks"));
    }
    let n = s.tracks.len();
    let sdc = s.sdc_track_index();
    let sdc = usize::try_from(sdc)
        .ok()
        .filter(|&i| i < n)
        .ok_or_else(|| at.err(format!("`sdc_track_index` is {sdc}, not the index of one of its {n} tracks")))?;
    for (k, t) in s.tracks.iter().enumerate() {
        if t.states.len() != steps {
            return Err(at.err(format!(
                "track {k} (id {}) has {} states, but the scenario has {steps} timestamps",
                t.id(),
                t.states.len()
            )));
        }
    }
    if steps <= CURRENT {
        return Err(at.err(format!(
            "{steps} time steps; the converter reads step {CURRENT} as the current one ({HISTORY} steps at least)"
        )));
    }
    for (k, p) in s.tracks_to_predict.iter().enumerate() {
        let t = p.track_index();
        if usize::try_from(t).ok().filter(|&i| i < n).is_none() {
            return Err(at.err(format!("`tracks_to_predict[{k}]` names track {t}, but the scenario has {n} tracks")));
        }
    }
    Ok(sdc)
}

/// A track's type, as the converter reads the proto2 enum.
fn object_type(t: &Track) -> ObjectType {
    ObjectType::from_code(closed_enum(&t.object_type, 4) as i64).unwrap_or(ObjectType::Unset)
}

/// Whether track `t`'s state at step `s` is valid in the proto (what the agent order reads).
fn valid_at(t: &Track, s: usize) -> bool {
    t.states.get(s).is_some_and(|st| st.valid())
}

/// How the converter's comparator sees a context agent.
#[derive(Clone, Copy)]
struct ContextKey {
    track: usize,
    valid_now: bool,
    /// Distance to the SDC at the current step (read only where both agents are valid now).
    distance: f64,
    valid_states: usize,
}

/// The converter's context-agent comparator: agents valid at the current step first, the
/// closer to the SDC the earlier; the others by number of valid states, most first.
fn context_before(a: &ContextKey, b: &ContextKey) -> bool {
    match (a.valid_now, b.valid_now) {
        (true, true) => a.distance < b.distance,
        (true, false) => true,
        (false, true) => false,
        (false, false) => a.valid_states > b.valid_states,
    }
}

/// The tracks of the agent rows, in row order: the modeled agents (the tracks to predict valid
/// at the current step, at most 8) by id, then the context agents in the converter's
/// `std::sort` order, 128 rows at most.
fn agent_rows(s: &Scenario, sdc: usize, at: &RecordIndex) -> Result<Vec<usize>> {
    let mut modeled: Vec<usize> = Vec::new();
    for p in &s.tracks_to_predict {
        // Every index is in range (check_scenario).
        let Some(k) = usize::try_from(p.track_index()).ok().filter(|&k| k < s.tracks.len()) else { continue };
        if valid_at(&s.tracks[k], CURRENT) && modeled.len() < MAX_NUM_MODELED_AGENTS && !modeled.contains(&k) {
            modeled.push(k);
        }
    }
    if modeled.is_empty() {
        return Err(at.err(format!(
            "no track to predict is valid at the current step (step {CURRENT}); the converter needs one (\"No valid \
             modeled agents\")"
        )));
    }
    // The converter sorts a hash set's elements; ids only tie between duplicated track ids.
    std_sort(&mut modeled, &|&a: &usize, &b: &usize| s.tracks[a].id() < s.tracks[b].id());

    let sdc_now = s.tracks[sdc].states.get(CURRENT).cloned().unwrap_or_default();
    let mut context: Vec<ContextKey> = (0..s.tracks.len())
        .filter(|k| !modeled.contains(k))
        .map(|k| {
            let t = &s.tracks[k];
            let now = t.states.get(CURRENT).cloned().unwrap_or_default();
            ContextKey {
                track: k,
                valid_now: now.valid(),
                distance: (now.center_x() - sdc_now.center_x()).hypot(now.center_y() - sdc_now.center_y()),
                valid_states: t.states.iter().filter(|st| st.valid()).count(),
            }
        })
        .collect();
    std_sort(&mut context, &context_before);
    context.truncate(MAX_NUM_AGENTS - modeled.len());
    modeled.extend(context.iter().map(|c| c.track));
    Ok(modeled)
}

/// The states of `tracks` at steps `first..first + steps`, as the converter writes them: the
/// proto values cast to f32 where the state is valid, -1 everywhere where it is invalid or
/// missing or the track is `TYPE_UNSET`.
fn agent_states(tracks: &[&Track], first: usize, steps: usize) -> Tracks {
    let mut out = Tracks::invalid(tracks.len(), steps);
    out.z = vec![-1.0; tracks.len() * steps];
    out.height = vec![-1.0; tracks.len() * steps];
    for (a, t) in tracks.iter().enumerate() {
        if object_type(t) == ObjectType::Unset {
            continue;
        }
        for s in 0..steps {
            let Some(st) = t.states.get(first + s).filter(|st| st.valid()) else { continue };
            let i = out.at(a, s);
            out.x[i] = st.center_x() as f32 as f64;
            out.y[i] = st.center_y() as f32 as f64;
            out.z[i] = st.center_z() as f32 as f64;
            out.heading[i] = st.heading();
            out.length[i] = st.length();
            out.width[i] = st.width();
            out.height[i] = st.height();
            out.vx[i] = st.velocity_x();
            out.vy[i] = st.velocity_y();
            out.valid[i] = true;
        }
    }
    out
}

/// Every state value finite, as `womd::decode` requires of the converted example (a double
/// beyond the f32 range becomes infinite in the cast).
fn check_finite_states(agents: &Agents, future: &Tracks, at: &RecordIndex) -> Result<()> {
    for (tracks, first) in [(&agents.history, 0), (future, HISTORY)] {
        let fields: [(&str, Vec<f64>); 9] = [
            ("center_x", tracks.x.clone()),
            ("center_y", tracks.y.clone()),
            ("center_z", tracks.z.clone()),
            ("heading", tracks.heading.iter().map(|&v| v as f64).collect()),
            ("length", tracks.length.iter().map(|&v| v as f64).collect()),
            ("width", tracks.width.iter().map(|&v| v as f64).collect()),
            ("height", tracks.height.iter().map(|&v| v as f64).collect()),
            ("velocity_x", tracks.vx.iter().map(|&v| v as f64).collect()),
            ("velocity_y", tracks.vy.iter().map(|&v| v as f64).collect()),
        ];
        for (field, values) in &fields {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                let (row, step) = (i / tracks.steps, first + i % tracks.steps);
                let id = agents.id.get(row).copied().unwrap_or_default();
                return Err(at.err(format!(
                    "track id {id} (agent row {row}), step {step}: `{field}` is {} as a float (not finite)",
                    values[i]
                )));
            }
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The road graph.

/// The kinds of `feature_data`, in the converter's priority order.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum FeatureKind {
    Lane,
    RoadLine,
    StopSign,
    Crosswalk,
    SpeedBump,
    RoadEdge,
    Driveway,
}

/// The feature kinds sampled first, in this order (`GetFeaturePriorityList`); the others follow
/// in `map_features` order.
const PRIORITY: [FeatureKind; 6] = [
    FeatureKind::Lane,
    FeatureKind::RoadLine,
    FeatureKind::StopSign,
    FeatureKind::Crosswalk,
    FeatureKind::SpeedBump,
    FeatureKind::RoadEdge,
];

fn feature_kind(f: &MapFeature) -> Option<FeatureKind> {
    Some(match f.feature_data.as_ref()? {
        FeatureData::Lane(_) => FeatureKind::Lane,
        FeatureData::RoadLine(_) => FeatureKind::RoadLine,
        FeatureData::RoadEdge(_) => FeatureKind::RoadEdge,
        FeatureData::StopSign(_) => FeatureKind::StopSign,
        FeatureData::Crosswalk(_) => FeatureKind::Crosswalk,
        FeatureData::SpeedBump(_) => FeatureKind::SpeedBump,
        FeatureData::Driveway(_) => FeatureKind::Driveway,
    })
}

/// The road-graph samples of the map features, in the converter's order and number.
fn road_graph(features: &[MapFeature], at: &RecordIndex) -> Result<MapPoints> {
    let mut map = MapPoints::default();
    let prioritised = PRIORITY.iter().flat_map(|&kind| features.iter().filter(move |f| feature_kind(f) == Some(kind)));
    let others = features.iter().filter(|f| !feature_kind(f).is_some_and(|k| PRIORITY.contains(&k)));
    for f in prioritised.chain(others) {
        add_feature(f, &mut map, at)?;
    }
    Ok(map)
}

/// Append the samples of one feature (`AddRoadgraphSample`), up to the sample cap.
fn add_feature(f: &MapFeature, map: &mut MapPoints, at: &RecordIndex) -> Result<()> {
    let count = map.len();
    if count >= MAX_ROADGRAPH_SAMPLES {
        return Ok(());
    }
    let polygon = |what: &str, p: &Polygon| {
        polygon_samples(&points(&p.polygon), count)
            .ok_or_else(|| at.err(format!("map feature {}: the {what} polygon has no points", f.id())))
    };
    let (kind, samples) = match &f.feature_data {
        None => return Ok(()),
        Some(FeatureData::Lane(l)) => (closed_enum(&l.r#type, 3), polyline_samples(&points(&l.polyline), count)),
        Some(FeatureData::RoadLine(l)) => (5 + closed_enum(&l.r#type, 8), polyline_samples(&points(&l.polyline), count)),
        Some(FeatureData::RoadEdge(e)) => (14 + closed_enum(&e.r#type, 2), polyline_samples(&points(&e.polyline), count)),
        Some(FeatureData::StopSign(s)) => (17, polyline_samples(&[point(&s.position.clone().unwrap_or_default())], count)),
        Some(FeatureData::Crosswalk(p)) => (18, polygon("crosswalk", p)?),
        Some(FeatureData::SpeedBump(p)) => (19, polygon("speed bump", p)?),
        Some(FeatureData::Driveway(p)) => (20, polygon("driveway", p)?),
    };
    for (k, p) in samples.iter().enumerate() {
        let xyz = p.map(|v| v as f32 as f64);
        if let Some(v) = xyz.iter().find(|v| !v.is_finite()) {
            return Err(at.err(format!("map feature {}: sample {k} has a coordinate that is {v} as a float", f.id())));
        }
        map.push_polyline(f.id(), kind, &[xyz]);
    }
    Ok(())
}

fn point(p: &MapPoint) -> [f64; 3] {
    [p.x(), p.y(), p.z()]
}

fn points(ps: &[MapPoint]) -> Vec<[f64; 3]> {
    ps.iter().map(point).collect()
}

// Vec3d arithmetic, one operation per component in the converter's order.
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn squared_length(a: [f64; 3]) -> f64 {
    a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
}

/// `static_cast<int>(v)` as g++ compiles it on x86-64 (`cvttsd2si`): truncation, and
/// `INT_MIN` (the "integer indefinite") for NaN and values out of the int range.
fn cvtt_i32(v: f64) -> i32 {
    if v > -2_147_483_649.0 && v < 2_147_483_648.0 {
        v as i32
    } else {
        i32::MIN
    }
}

/// The Catmull-Rom point between `p1` and `p2` at `alpha` (`InterpolateCubicSpline`).
fn catmull_rom([p0, p1, p2, p3]: [[f64; 3]; 4], alpha: f64) -> [f64; 3] {
    let a = scale(add(sub(add(scale(p0, -1.0), scale(p1, 3.0)), scale(p2, 3.0)), p3), 0.5);
    let b = scale(sub(add(sub(scale(p0, 2.0), scale(p1, 5.0)), scale(p2, 4.0)), p3), 0.5);
    let c = scale(add(scale(p0, -1.0), p2), 0.5);
    add(p1, scale(add(c, scale(add(b, scale(a, alpha)), alpha)), alpha))
}

/// A polyline resampled at the sample spacing (`AddInterpolatedRoadGraphSamples`), given the
/// `count` samples already taken: linear interpolation on the first and last source segments,
/// Catmull-Rom between; then the last source point unless within 1 cm of the last sample.
fn polyline_samples(src: &[[f64; 3]], mut count: usize) -> Vec<[f64; 3]> {
    let Some(&last) = src.last() else { return Vec::new() };
    let n = src.len() as i64;
    let mut out = Vec::new();
    let mut k: i64 = 0;
    while count < MAX_ROADGRAPH_SAMPLES {
        let distance = k as f64 * POLYLINE_SAMPLE_SPACING;
        let left = cvtt_i32(distance / SOURCE_POLYLINE_SPACING) as i64;
        if left >= n - 1 {
            break;
        }
        let alpha = (distance - left as f64 * SOURCE_POLYLINE_SPACING) / SOURCE_POLYLINE_SPACING;
        // 0 <= left < n - 1: the indices below are in range.
        let l = left as usize;
        let p = if left < 1 || left > n - 3 {
            add(src[l], scale(sub(src[l + 1], src[l]), alpha))
        } else {
            catmull_rom([src[l - 1], src[l], src[l + 1], src[l + 2]], alpha)
        };
        out.push(p);
        count += 1;
        k += 1;
    }
    if count < MAX_ROADGRAPH_SAMPLES {
        // Added unless the squared distance is at most 1 cm squared (a NaN one is not added).
        if out.last().is_none_or(|&p| squared_length(sub(last, p)) > 0.01 * 0.01) {
            out.push(last);
        }
    }
    out
}

/// A polygon sampled along its sides (`AddPolygonSamples`), given the `count` samples already
/// taken: each side from its start, n = max(int(1 + length / spacing), 2) points per side less
/// its end; the closing side; the first vertex again. `None` for a polygon without vertices
/// (where the converter reads before the start of the list).
fn polygon_samples(src: &[[f64; 3]], mut count: usize) -> Option<Vec<[f64; 3]>> {
    let (&first, &last) = (src.first()?, src.last()?);
    let mut out = Vec::new();
    for side in src.windows(2) {
        side_samples(side[0], side[1], &mut count, &mut out);
        if count >= MAX_ROADGRAPH_SAMPLES {
            break;
        }
    }
    side_samples(last, first, &mut count, &mut out);
    if count < MAX_ROADGRAPH_SAMPLES {
        out.push(first);
    }
    Some(out)
}

/// The samples of one polygon side, its end excluded (`AddSampledPolygonSegment`).
fn side_samples(start: [f64; 3], end: [f64; 3], count: &mut usize, out: &mut Vec<[f64; 3]>) {
    if *count >= MAX_ROADGRAPH_SAMPLES {
        return;
    }
    let ray = sub(end, start);
    let n = cvtt_i32(1.0 + squared_length(ray).sqrt() / POLYGON_SAMPLE_SPACING).max(2) as i64;
    let mut j: i64 = 0;
    while j < n - 1 && *count < MAX_ROADGRAPH_SAMPLES {
        let along = [0, 1, 2].map(|c| ray[c] * j as f64 / (n - 1) as f64);
        out.push(add(start, along));
        *count += 1;
        j += 1;
    }
}

// ---------------------------------------------------------------------------------------------
// Traffic lights.

/// The lights of the current step: its first 16 lane states.
fn lights(s: &Scenario, at: &RecordIndex) -> Result<Lights> {
    let mut lights = Lights::default();
    let Some(now) = s.dynamic_map_states.get(CURRENT) else { return Ok(lights) };
    for (k, lane) in now.lane_states.iter().take(MAX_TRAFFIC_LIGHTS).enumerate() {
        let p = point(&lane.stop_point.clone().unwrap_or_default());
        let (x, y) = (p[0] as f32 as f64, p[1] as f32 as f64);
        if !(x.is_finite() && y.is_finite()) {
            return Err(at.err(format!("lane state {k} of step {CURRENT}: the stop point ({x}, {y}) is not finite as floats")));
        }
        lights.x.push(x);
        lights.y.push(y);
        lights.state.push(closed_enum(&lane.state, 8));
    }
    Ok(lights)
}
