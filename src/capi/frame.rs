//! Frames and the world frame: a [`StrajnetFrame`] (flat C arrays) becomes a
//! [`crate::scene::Frame`], validated by the library; its model inputs, a forward pass on it,
//! and the georeference of its grids ([`StrajnetGeoref`]: world point to cell and back, the
//! predicted occupancy and flow at world points).

use super::error::{borrow, guard, guard_free, optional_c_str, write_out, Failure, StrajnetStatus};
use super::model::{preset_of_code, StrajnetPreset, StrajnetSession};
use super::tensor::{give_tensors, StrajnetTensors};
use crate::error::Error;
use crate::scene::frame::{Agents, Frame, Lights, MapPoints, ObjectType, Tracks, HISTORY};
use crate::scene::georef::{Cell, Georef, Grid};
use crate::tensors::TensorWriter;
use std::ffi::c_char;

/// History states per agent in a frame: 10 past ones and the current one (10 Hz, oldest first).
pub const STRAJNET_HISTORY: usize = 11;

// A literal above, so that the header states the number; the library's own must agree.
const _: () = assert!(STRAJNET_HISTORY == HISTORY);

/// The agents of a frame, `count` of them, no padding. Per-state arrays hold
/// `count * STRAJNET_HISTORY` values, agent-major: agent `a` at step `s` is element
/// `a * STRAJNET_HISTORY + s` (step 10 is the current one). Positions are world-frame metres
/// (f64: UTM-sized coordinates keep their centimetres), headings radians.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrajnetAgents {
    /// Number of agents.
    pub count: usize,
    /// `[count]` WOMD object types: 0 unset, 1 vehicle, 2 pedestrian, 3 cyclist, 4 other.
    pub object_type: *const i32,
    /// `[count]` track ids, or NULL.
    pub id: *const i64,
    /// World x of the box centre.
    pub x: *const f64,
    /// World y of the box centre.
    pub y: *const f64,
    /// Box heading in the world frame.
    pub heading: *const f32,
    /// Box length.
    pub length: *const f32,
    /// Box width.
    pub width: *const f32,
    /// Velocity x, m/s.
    pub vx: *const f32,
    /// Velocity y, m/s.
    pub vy: *const f32,
    /// 1 where the state was observed, 0 where not (the other fields of an invalid state are
    /// never read: they may hold anything).
    pub valid: *const u8,
    /// World z, or NULL.
    pub z: *const f64,
    /// Box height, or NULL.
    pub height: *const f32,
}

/// The road graph as points of polylines, `count` points: the points of one polyline
/// consecutive and in order, each with its polyline's type and id.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrajnetMapPoints {
    /// Number of points.
    pub count: usize,
    /// `[count]` world x.
    pub x: *const f64,
    /// `[count]` world y.
    pub y: *const f64,
    /// `[count]` world z, or NULL (0 everywhere: the model's raster is 2-D).
    pub z: *const f64,
    /// `[count]` WOMD road-graph types (1..3 lane centres, 6..13 road lines, 15/16 road edges,
    /// 17 stop signs, 18 crosswalks, 19 speed bumps, 20 driveways; 0..20 accepted).
    pub road_type: *const i32,
    /// `[count]` polyline ids.
    pub polyline_id: *const i64,
}

/// The traffic lights of the current step, `count` of them.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrajnetLights {
    /// Number of lights.
    pub count: usize,
    /// `[count]` world x of the stop point.
    pub x: *const f64,
    /// `[count]` world y of the stop point.
    pub y: *const f64,
    /// `[count]` WOMD signal states (0 unknown, 1..3 arrow stop/caution/go, 4..6
    /// stop/caution/go, 7/8 flashing stop/caution).
    pub state: *const i32,
}

/// One instant of a scene as a driving stack has it, world frame. Every array is the caller's,
/// read during the call only. A required array that is NULL while its count is not 0 is
/// `STRAJNET_ERROR_NULL` naming it; a bad value (NaN in a valid state, a type code out of range,
/// an ego that is not valid now, ...) is `STRAJNET_ERROR_FRAME` naming the field (`agents/x`,
/// `ego`, `map/type`, ...).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrajnetFrame {
    /// A name for messages (may be NULL).
    pub scenario_id: *const c_char,
    /// The agents and their history.
    pub agents: StrajnetAgents,
    /// The ego (self-driving car): an index into the agents, valid at the current step.
    pub ego: usize,
    /// The road graph.
    pub map: StrajnetMapPoints,
    /// The traffic lights.
    pub lights: StrajnetLights,
}

/// `len` values at `ptr` (named `name` when NULL) copied, or none when `optional` and NULL.
///
/// # Safety
/// `ptr` is NULL or valid for `len` values.
unsafe fn values<T: Copy>(ptr: *const T, len: usize, name: &str, optional: bool) -> Result<Vec<T>, Failure> {
    if len == 0 || (optional && ptr.is_null()) {
        return Ok(Vec::new());
    }
    if ptr.is_null() {
        return Err(Failure::Null(name.into(), format!("{len} values needed")));
    }
    // SAFETY: non-NULL and valid for `len` values by the caller's contract.
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) }.to_vec())
}

/// The library's agents of the C ones.
///
/// # Safety
/// Each array of `a` is NULL or valid for the length the struct documents.
unsafe fn agents(a: &StrajnetAgents) -> Result<Agents, Failure> {
    let n = a.count.checked_mul(HISTORY).ok_or_else(|| Failure::Argument(format!("{} agents overflow", a.count)))?;
    let f = "frame->agents.";
    // SAFETY: the caller's contract for every array.
    let (codes, id, history) = unsafe {
        let history = Tracks {
            steps: HISTORY,
            x: values(a.x, n, &format!("{f}x"), false)?,
            y: values(a.y, n, &format!("{f}y"), false)?,
            heading: values(a.heading, n, &format!("{f}heading"), false)?,
            length: values(a.length, n, &format!("{f}length"), false)?,
            width: values(a.width, n, &format!("{f}width"), false)?,
            vx: values(a.vx, n, &format!("{f}vx"), false)?,
            vy: values(a.vy, n, &format!("{f}vy"), false)?,
            valid: values(a.valid, n, &format!("{f}valid"), false)?.into_iter().map(|v| v != 0).collect(),
            z: values(a.z, n, &format!("{f}z"), true)?,
            height: values(a.height, n, &format!("{f}height"), true)?,
        };
        (
            values(a.object_type, a.count, &format!("{f}object_type"), false)?,
            values(a.id, a.count, &format!("{f}id"), true)?,
            history,
        )
    };
    let kind = codes
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            ObjectType::from_code(c.into()).ok_or_else(|| {
                Failure::Lib(Error::frame("agents/type", format!("agent {i} has type {c}, not a WOMD object type (0..=4)")))
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(Agents { kind, id, history })
}

/// The library's frame of the C one (not yet validated: every consumer validates).
///
/// # Safety
/// `f`'s strings and arrays are NULL or valid for what the struct documents.
pub(crate) unsafe fn frame(f: &StrajnetFrame) -> Result<Frame, Failure> {
    let (m, l) = (&f.map, &f.lights);
    // SAFETY: the caller's contract for every string and array.
    unsafe {
        let map = MapPoints {
            x: values(m.x, m.count, "frame->map.x", false)?,
            y: values(m.y, m.count, "frame->map.y", false)?,
            z: match values(m.z, m.count, "frame->map.z", true)? {
                z if z.is_empty() => vec![0.0; m.count],
                z => z,
            },
            kind: values(m.road_type, m.count, "frame->map.road_type", false)?,
            id: values(m.polyline_id, m.count, "frame->map.polyline_id", false)?,
        };
        let lights = Lights {
            x: values(l.x, l.count, "frame->lights.x", false)?,
            y: values(l.y, l.count, "frame->lights.y", false)?,
            state: values(l.state, l.count, "frame->lights.state", false)?,
        };
        Ok(Frame {
            scenario_id: optional_c_str(f.scenario_id, "frame->scenario_id")?.unwrap_or_default().to_string(),
            agents: agents(&f.agents)?,
            ego: f.ego,
            map,
            lights,
        })
    }
}

/// Check a frame as every consumer does (`Frame::validate`): `STRAJNET_OK`, or the first problem
/// as `STRAJNET_ERROR_FRAME` naming the field.
#[no_mangle]
pub unsafe extern "C" fn strajnet_frame_validate(frame: *const StrajnetFrame) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe { Ok(self::frame(borrow(frame, "frame")?)?.validate()?) })
}

/// The model inputs of a frame for `preset` (`STRAJNET_PRESET_PAPER` or `_CHALLENGE`), batch of
/// one: the five `input.*` tensors as `strajnet scene` writes them (`input.ogm` U8, the others
/// F32), bit for bit the inputs of the scene pipeline.
///
/// Ownership: `*out` is the caller's; free it with `strajnet_tensors_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_frame_inputs(
    frame: *const StrajnetFrame,
    preset: StrajnetPreset,
    out: *mut *mut StrajnetTensors,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let frame = self::frame(borrow(frame, "frame")?)?;
        let preset = preset_of_code(preset, false)?.expect("auto is refused");
        let mut w = TensorWriter::new();
        frame.inputs(preset)?.write_into(&mut w);
        give_tensors(out, "out", StrajnetTensors::from_writer(&w, "the frame's inputs")?)
    })
}

/// One forward pass on a frame: its inputs for the session's preset, then the run (the outputs
/// as `strajnet_session_run` leaves them).
#[no_mangle]
pub unsafe extern "C" fn strajnet_session_run_frame(
    session: *mut StrajnetSession,
    frame: *const StrajnetFrame,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let mut state = borrow(session, "session")?.lock()?;
        state.clear();
        let frame = self::frame(borrow(frame, "frame")?)?;
        let inputs = frame.inputs(state.preset())?;
        state.run(&inputs)
    })
}

/// Which grid a cell refers to.
pub type StrajnetGrid = u32;
/// The model's input grid (`input.ogm`, `input.vec_flow`): 256 or 512 cells a side.
pub const STRAJNET_GRID_INPUT: StrajnetGrid = 0;
/// The output grid (logits, truth): 256 cells a side, the ego at column 128, row 192.
pub const STRAJNET_GRID_OUTPUT: StrajnetGrid = 1;

/// A world point (metres) or a world displacement.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StrajnetPoint {
    /// World x.
    pub x: f64,
    /// World y.
    pub y: f64,
}

/// A fractional grid position, cell centres at integers (row down the grid; the ego heads
/// towards row 0).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StrajnetCell {
    /// Row (image y).
    pub row: f64,
    /// Column (image x).
    pub col: f64,
}

/// The georeference of a frame's grids: the ego's pose at the current step and the grids of a
/// preset. Opaque, immutable (any thread may use it).
pub struct StrajnetGeoref {
    georef: Georef,
}

/// Points at which to read a session's last outputs.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrajnetPointQuery {
    /// Batch item of the outputs (0 for a frame).
    pub item: usize,
    /// Waypoint 0..7: `waypoint + 1` seconds ahead.
    pub waypoint: usize,
    /// `[count]` world points.
    pub points: *const StrajnetPoint,
    /// Number of points.
    pub count: usize,
}

fn grid_of_code(code: StrajnetGrid) -> Result<Grid, Failure> {
    match code {
        STRAJNET_GRID_INPUT => Ok(Grid::Input),
        STRAJNET_GRID_OUTPUT => Ok(Grid::Output),
        _ => Err(Failure::Argument(format!("grid code {code} is not STRAJNET_GRID_INPUT (0) or _OUTPUT (1)"))),
    }
}

fn give_georef(out: *mut *mut StrajnetGeoref, georef: Georef) -> Result<(), Failure> {
    // SAFETY: the interface's pointer contract (docs/c.md) for `out`.
    unsafe { write_out(out, "out", Box::into_raw(Box::new(StrajnetGeoref { georef }))) }
}

/// The georeference of a frame's grids for `preset` (validates the frame).
///
/// Ownership: `*out` is the caller's; free it with `strajnet_georef_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_georef_new(
    frame: *const StrajnetFrame,
    preset: StrajnetPreset,
    out: *mut *mut StrajnetGeoref,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let frame = self::frame(borrow(frame, "frame")?)?;
        let preset = preset_of_code(preset, false)?.expect("auto is refused");
        give_georef(out, Georef::new(&frame, preset)?)
    })
}

/// The georeference of an ego at world `(x, y)` with world heading `heading` (radians), for `preset`.
///
/// Ownership: `*out` is the caller's; free it with `strajnet_georef_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_georef_from_pose(
    x: f64,
    y: f64,
    heading: f32,
    preset: StrajnetPreset,
    out: *mut *mut StrajnetGeoref,
) -> StrajnetStatus {
    guard(|| {
        let preset = preset_of_code(preset, false)?.expect("auto is refused");
        give_georef(out, Georef::from_pose(x, y, heading, preset))
    })
}

/// Free a georeference (NULL is a no-op).
#[no_mangle]
pub unsafe extern "C" fn strajnet_georef_free(georef: *mut StrajnetGeoref) {
    if georef.is_null() {
        return;
    }
    // SAFETY: a pointer this library returned, freed once (the caller's contract).
    guard_free(|| drop(unsafe { Box::from_raw(georef) }));
}

/// The (fractional) cell of world point `point` in `grid`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_georef_world_to_cell(
    georef: *const StrajnetGeoref,
    grid: StrajnetGrid,
    point: StrajnetPoint,
    out: *mut StrajnetCell,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let c = borrow(georef, "georef")?.georef.world_to_cell(grid_of_code(grid)?, point.x, point.y);
        write_out(out, "out", StrajnetCell { row: c.row, col: c.col })
    })
}

/// The world point of (fractional) cell `cell` of `grid`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_georef_cell_to_world(
    georef: *const StrajnetGeoref,
    grid: StrajnetGrid,
    cell: StrajnetCell,
    out: *mut StrajnetPoint,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let (x, y) = borrow(georef, "georef")?.georef.cell_to_world(grid_of_code(grid)?, Cell { row: cell.row, col: cell.col });
        write_out(out, "out", StrajnetPoint { x, y })
    })
}

/// A displacement in output-grid cells (`d_col`, `d_row`: the model's backward flow) as a
/// world-frame displacement in metres.
#[no_mangle]
pub unsafe extern "C" fn strajnet_georef_flow_to_world(
    georef: *const StrajnetGeoref,
    d_col: f64,
    d_row: f64,
    out: *mut StrajnetPoint,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let (x, y) = borrow(georef, "georef")?.georef.flow_to_world(d_col, d_row);
        write_out(out, "out", StrajnetPoint { x, y })
    })
}

/// The query's points as the library takes them.
///
/// # Safety
/// `q.points` is NULL or valid for `q.count` points.
unsafe fn query_points(q: &StrajnetPointQuery) -> Result<Vec<[f64; 2]>, Failure> {
    // SAFETY: the caller's contract for `q.points`.
    let points = unsafe { values(q.points, q.count, "query->points", false) }?;
    Ok(points.iter().map(|p| [p.x, p.y]).collect())
}

/// `count` values at `out` for the caller to receive.
///
/// # Safety
/// `out` is NULL or valid for writes of `count` values.
unsafe fn out_values<'a, T>(out: *mut T, count: usize, name: &str) -> Result<&'a mut [T], Failure> {
    if count == 0 {
        return Ok(&mut []);
    }
    if out.is_null() {
        return Err(Failure::Null(name.into(), format!("room for {count} values needed")));
    }
    // SAFETY: non-NULL and valid for `count` writes by the caller's contract.
    Ok(unsafe { std::slice::from_raw_parts_mut(out, count) })
}

/// The predicted observed and occluded vehicle occupancy at the query's world points, from the
/// session's last outputs: probabilities interpolated bilinearly between output-grid cell
/// centres, 0 outside the grid. A waypoint or item out of range is `STRAJNET_ERROR_CONFIG`.
///
/// Ownership: `observed` and `occluded` are the caller's arrays of `query->count` floats, filled here.
#[no_mangle]
pub unsafe extern "C" fn strajnet_occupancy_at(
    georef: *const StrajnetGeoref,
    session: *const StrajnetSession,
    query: *const StrajnetPointQuery,
    observed: *mut f32,
    occluded: *mut f32,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let (g, s, q) = (borrow(georef, "georef")?, borrow(session, "session")?, borrow(query, "query")?);
        let points = query_points(q)?;
        let (observed, occluded) = (out_values(observed, q.count, "observed")?, out_values(occluded, q.count, "occluded")?);
        let state = s.lock()?;
        let occupancy = g.georef.occupancy_at(state.outputs()?, q.item, q.waypoint, &points)?;
        observed.copy_from_slice(&occupancy.observed);
        occluded.copy_from_slice(&occupancy.occluded);
        Ok(())
    })
}

/// The predicted backward flow at the query's world points as world-frame displacements in
/// metres (where what occupies the point came from, one second earlier), interpolated
/// bilinearly in the output grid, 0 outside it.
///
/// Ownership: `flow` is the caller's array of `query->count` points, filled here.
#[no_mangle]
pub unsafe extern "C" fn strajnet_flow_at(
    georef: *const StrajnetGeoref,
    session: *const StrajnetSession,
    query: *const StrajnetPointQuery,
    flow: *mut StrajnetPoint,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let (g, s, q) = (borrow(georef, "georef")?, borrow(session, "session")?, borrow(query, "query")?);
        let points = query_points(q)?;
        let flow = out_values(flow, q.count, "flow")?;
        let state = s.lock()?;
        let world = g.georef.flow_at(state.outputs()?, q.item, q.waypoint, &points)?;
        for (out, w) in flow.iter_mut().zip(world) {
            *out = StrajnetPoint { x: w[0], y: w[1] };
        }
        Ok(())
    })
}
