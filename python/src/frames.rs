//! `strajnet.frame_inputs`, `strajnet.read_frames` and `strajnet.Georef`: frames (the scene as a
//! driving stack has it, `strajnet::scene::Frame`) as dicts of numpy arrays.
//!
//! The Python wrapper hands over each array already in its dtype (float64 positions, float32
//! the rest, int64 codes, bool validity; a copy only where the caller's dtype differs); this
//! module checks the shapes, naming the key, and the library's `Frame::validate` the values.

use crate::convert::array;
use crate::errors::{guarded, to_py, to_py_in};
use numpy::{Element, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::io::Read;
use std::path::PathBuf;
use strajnet::config::{dims, Preset};
use strajnet::scene::frame::{Agents, Lights, MapPoints, ObjectType, Tracks, HISTORY};
use strajnet::scene::georef::{Cell, Georef, Grid};
use strajnet::scene::{self, tfrecord, Frame, FrameInputs, Scene};

fn frame_error(key: &str, problem: impl std::fmt::Display) -> PyErr {
    to_py(strajnet::Error::frame(key, problem))
}

/// The array under `key` (the wrapper has given it this dtype), with its shape checked against
/// `shape` (`None`: any length).
fn take<'py, T: Element>(d: &Bound<'py, PyDict>, key: &str, shape: &[Option<usize>]) -> PyResult<PyReadonlyArrayDyn<'py, T>> {
    let value = d.get_item(key)?.ok_or_else(|| frame_error(key, "missing"))?;
    let a = value.cast::<PyArrayDyn<T>>().map_err(|_| frame_error(key, "has the wrong dtype"))?;
    let got = a.shape().to_vec();
    let fits = got.len() == shape.len() && got.iter().zip(shape).all(|(g, s)| s.is_none_or(|s| *g == s));
    if !fits {
        let want: Vec<String> = shape.iter().map(|s| s.map_or("N".to_string(), |v| v.to_string())).collect();
        return Err(frame_error(key, format!("has shape {got:?}, expected [{}]", want.join(", "))));
    }
    a.try_readonly().map_err(|e| frame_error(key, format!("cannot be read: {e}")))
}

fn vec_of<T: Element + Copy>(a: &PyReadonlyArrayDyn<'_, T>) -> Vec<T> {
    match a.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => a.as_array().iter().copied().collect(),
    }
}

/// An optional per-agent-and-step field: its values, or none.
fn optional<T: Element + Copy>(d: &Bound<'_, PyDict>, key: &str, n: usize) -> PyResult<Vec<T>> {
    if d.get_item(key)?.is_none() {
        return Ok(Vec::new());
    }
    Ok(vec_of(&take::<T>(d, key, &[Some(n), Some(HISTORY)])?))
}

/// The agents of a frame dict.
fn agents(d: &Bound<'_, PyDict>) -> PyResult<Agents> {
    let codes = take::<i64>(d, "agents/type", &[None])?;
    let n = codes.shape()[0];
    let kind = vec_of(&codes)
        .into_iter()
        .enumerate()
        .map(|(a, c)| {
            ObjectType::from_code(c)
                .ok_or_else(|| frame_error("agents/type", format!("agent {a} has type {c}, not a WOMD object type (0..=4)")))
        })
        .collect::<PyResult<Vec<_>>>()?;
    let steps = [Some(n), Some(HISTORY)];
    let f32s = |key: &str| take::<f32>(d, key, &steps).map(|a| vec_of(&a));
    let history = Tracks {
        steps: HISTORY,
        x: vec_of(&take::<f64>(d, "agents/x", &steps)?),
        y: vec_of(&take::<f64>(d, "agents/y", &steps)?),
        heading: f32s("agents/heading")?,
        length: f32s("agents/length")?,
        width: f32s("agents/width")?,
        vx: f32s("agents/vx")?,
        vy: f32s("agents/vy")?,
        valid: vec_of(&take::<bool>(d, "agents/valid", &steps)?),
        z: optional::<f64>(d, "agents/z", n)?,
        height: optional::<f32>(d, "agents/height", n)?,
    };
    let id = if d.get_item("agents/id")?.is_some() { vec_of(&take::<i64>(d, "agents/id", &[Some(n)])?) } else { Vec::new() };
    Ok(Agents { kind, id, history })
}

/// The map of a frame dict.
fn map(d: &Bound<'_, PyDict>) -> PyResult<MapPoints> {
    let xyz = take::<f64>(d, "map/xyz", &[None, Some(3)])?;
    let m = xyz.shape()[0];
    let xyz = vec_of(&xyz);
    let kind = vec_of(&take::<i64>(d, "map/type", &[Some(m)])?);
    let kind = kind
        .iter()
        .enumerate()
        .map(|(i, &t)| i32::try_from(t).map_err(|_| frame_error("map/type", format!("point {i} has type {t}"))))
        .collect::<PyResult<Vec<_>>>()?;
    Ok(MapPoints {
        x: xyz.iter().step_by(3).copied().collect(),
        y: xyz.iter().skip(1).step_by(3).copied().collect(),
        z: xyz.iter().skip(2).step_by(3).copied().collect(),
        kind,
        id: vec_of(&take::<i64>(d, "map/id", &[Some(m)])?),
    })
}

/// The traffic lights of a frame dict.
fn lights(d: &Bound<'_, PyDict>) -> PyResult<Lights> {
    let state = take::<i64>(d, "lights/state", &[None])?;
    let l = state.shape()[0];
    let state = vec_of(&state)
        .iter()
        .enumerate()
        .map(|(i, &s)| i32::try_from(s).map_err(|_| frame_error("lights/state", format!("light {i} has state {s}"))))
        .collect::<PyResult<Vec<_>>>()?;
    Ok(Lights { x: vec_of(&take::<f64>(d, "lights/x", &[Some(l)])?), y: vec_of(&take::<f64>(d, "lights/y", &[Some(l)])?), state })
}

/// A validated frame from a dict whose arrays have the frame's dtypes.
fn frame_of(d: &Bound<'_, PyDict>) -> PyResult<Frame> {
    let ego = d.get_item("ego")?.ok_or_else(|| frame_error("ego", "missing"))?;
    let ego: usize = ego.extract().map_err(|_| frame_error("ego", format!("must be a non-negative integer, not {ego}")))?;
    let scenario_id = match d.get_item("scenario_id")? {
        Some(v) => v.extract::<String>().map_err(|_| frame_error("scenario_id", "must be a string"))?,
        None => String::new(),
    };
    let frame = Frame { scenario_id, agents: agents(d)?, ego, map: map(d)?, lights: lights(d)? };
    frame.validate().map_err(to_py)?;
    Ok(frame)
}

fn preset_of(preset: &str) -> PyResult<Preset> {
    preset.parse().map_err(to_py)
}

/// Native `frame_inputs`: the five `input.*` arrays of a frame, batch of one.
#[pyfunction]
#[pyo3(signature = (frame, preset="paper"))]
pub fn frame_inputs<'py>(py: Python<'py>, frame: &Bound<'py, PyDict>, preset: &str) -> PyResult<Bound<'py, PyDict>> {
    let preset = preset_of(preset)?;
    let frame = frame_of(frame)?;
    let built = py.detach(|| guarded(|| FrameInputs::new(&frame, preset).map_err(to_py)))?;
    let FrameInputs { inputs, ogm_u8, .. } = built;
    let g = inputs.grid();
    let d = PyDict::new(py);
    d.set_item(strajnet::io::OGM, array(py, ogm_u8, &[1, g, g, dims::STEPS, 2])?)?;
    for (name, a) in [
        (strajnet::io::MAP_IMAGE, inputs.map_image),
        (strajnet::io::VEC_FLOW, inputs.vec_flow),
        (strajnet::io::ACTORS, inputs.actors),
        (strajnet::io::OCCL_ACTORS, inputs.occl_actors),
    ] {
        d.set_item(name, array(py, a.data, &a.shape)?)?;
    }
    Ok(d)
}

/// A frame as a dict (the keys `frame_inputs` reads, plus `scenario_id` and `step`).
fn frame_dict<'py>(py: Python<'py>, f: Frame, step: usize) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let n = f.agents.len();
    let steps = [n, HISTORY];
    let h = f.agents.history;
    d.set_item("scenario_id", f.scenario_id)?;
    d.set_item("step", step)?;
    d.set_item("ego", f.ego)?;
    d.set_item("agents/type", array(py, f.agents.kind.iter().map(|k| k.code() as i64).collect(), &[n])?)?;
    if !f.agents.id.is_empty() {
        d.set_item("agents/id", array(py, f.agents.id, &[n])?)?;
    }
    d.set_item("agents/x", array(py, h.x, &steps)?)?;
    d.set_item("agents/y", array(py, h.y, &steps)?)?;
    for (key, v) in [
        ("agents/heading", h.heading),
        ("agents/length", h.length),
        ("agents/width", h.width),
        ("agents/vx", h.vx),
        ("agents/vy", h.vy),
    ] {
        d.set_item(key, array(py, v, &steps)?)?;
    }
    d.set_item("agents/valid", array(py, h.valid, &steps)?)?;
    if !h.z.is_empty() {
        d.set_item("agents/z", array(py, h.z, &steps)?)?;
    }
    if !h.height.is_empty() {
        d.set_item("agents/height", array(py, h.height, &steps)?)?;
    }
    let m = f.map.len();
    let xyz: Vec<f64> = (0..m).flat_map(|i| [f.map.x[i], f.map.y[i], f.map.z[i]]).collect();
    d.set_item("map/xyz", array(py, xyz, &[m, 3])?)?;
    d.set_item("map/type", array(py, f.map.kind.iter().map(|&t| t as i64).collect(), &[m])?)?;
    d.set_item("map/id", array(py, f.map.id, &[m])?)?;
    let l = f.lights.len();
    d.set_item("lights/x", array(py, f.lights.x, &[l])?)?;
    d.set_item("lights/y", array(py, f.lights.y, &[l])?)?;
    d.set_item("lights/state", array(py, f.lights.state.iter().map(|&s| s as i64).collect(), &[l])?)?;
    Ok(d)
}

/// What the frame iterator reads and holds.
struct FrameSource {
    paths: std::vec::IntoIter<PathBuf>,
    reader: Option<(String, tfrecord::RecordReader<Box<dyn Read>>)>,
    /// The recorded scene being replayed and its next step (replay mode).
    replaying: Option<(Scene, usize)>,
    replay: bool,
}

impl FrameSource {
    /// The next frame and its step, `None` at the end. Records are read with the GIL held
    /// (the reader is not `Send`) and decoded without it.
    fn next_frame(&mut self, py: Python<'_>) -> PyResult<Option<(Frame, usize)>> {
        loop {
            if let Some((scene, step)) = self.replaying.as_mut() {
                if let Some(f) = scene.frame_at(*step) {
                    *step += 1;
                    return Ok(Some((f, *step - 1)));
                }
                self.replaying = None;
            }
            let Some((origin, reader)) = self.reader.as_mut() else {
                let Some(path) = self.paths.next() else { return Ok(None) };
                let origin = path.display().to_string();
                self.reader = Some((origin, tfrecord::open(&path).map_err(to_py)?));
                continue;
            };
            let Some(rec) = reader.next() else {
                self.reader = None;
                continue;
            };
            let rec = rec.map_err(|e| to_py(e.into()))?;
            let decoded =
                py.detach(|| guarded(|| scene::decode_record(&rec.payload, rec.index).map_err(|e| to_py_in(e, origin))));
            let scene = decoded?;
            let first = *scene.replay_steps().start();
            if !self.replay {
                return Ok(Some((scene.frame, first)));
            }
            self.replaying = Some((scene, first));
        }
    }
}

/// An iterator of frame dicts (see `strajnet.read_frames`); used from the thread that made it.
#[pyclass(name = "FrameIterator", module = "strajnet._strajnet", unsendable)]
pub struct FrameIter {
    source: FrameSource,
}

#[pymethods]
impl FrameIter {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let next = guarded(|| self.source.next_frame(py))?;
        next.map(|(f, step)| frame_dict(py, f, step)).transpose()
    }
}

/// Native `read_frames`: the wrapper normalises the paths.
#[pyfunction]
#[pyo3(signature = (paths, replay=false))]
pub fn read_frames(paths: Vec<PathBuf>, replay: bool) -> PyResult<FrameIter> {
    if paths.is_empty() {
        return Err(PyValueError::new_err("no TFRecord files given"));
    }
    let source = FrameSource { paths: paths.into_iter(), reader: None, replaying: None, replay };
    Ok(FrameIter { source })
}

fn grid_of(grid: &str) -> PyResult<Grid> {
    match grid {
        "input" => Ok(Grid::Input),
        "output" => Ok(Grid::Output),
        other => Err(PyValueError::new_err(format!("grid `{other}`: expected \"input\" or \"output\""))),
    }
}

/// `[K, 2]` float64 points as pairs.
fn pairs(a: &PyReadonlyArrayDyn<'_, f64>, what: &str) -> PyResult<Vec<[f64; 2]>> {
    match a.shape() {
        [_, 2] => Ok(vec_of(a).chunks_exact(2).map(|p| [p[0], p[1]]).collect()),
        s => Err(PyValueError::new_err(format!("{what}: has shape {s:?}, expected [K, 2]"))),
    }
}

fn pairs_array<'py>(py: Python<'py>, v: Vec<[f64; 2]>) -> PyResult<Bound<'py, PyAny>> {
    let k = v.len();
    array(py, v.into_iter().flatten().collect(), &[k, 2])
}

/// The `output.logits` of an outputs dict, borrowed.
fn logits<'py>(outputs: &Bound<'py, PyDict>) -> PyResult<PyReadonlyArrayDyn<'py, f32>> {
    let name = "output.logits";
    let v = outputs.get_item(name)?.ok_or_else(|| to_py(strajnet::Error::tensor(name, "missing")))?;
    let a = v.cast::<PyArrayDyn<f32>>().map_err(|_| to_py(strajnet::Error::tensor(name, "must be a float32 array")))?;
    a.try_readonly().map_err(|e| to_py(strajnet::Error::tensor(name, format!("cannot be read: {e}"))))
}

/// Native `Georef`.
#[pyclass(name = "Georef", module = "strajnet._strajnet")]
pub struct PyGeoref {
    inner: Georef,
}

#[pymethods]
impl PyGeoref {
    #[new]
    #[pyo3(signature = (frame, preset="paper"))]
    fn new(frame: &Bound<'_, PyDict>, preset: &str) -> PyResult<Self> {
        let preset = preset_of(preset)?;
        let frame = frame_of(frame)?;
        Ok(PyGeoref { inner: Georef::new(&frame, preset).map_err(to_py)? })
    }

    fn world_to_cell<'py>(&self, py: Python<'py>, xy: PyReadonlyArrayDyn<'py, f64>, grid: &str) -> PyResult<Bound<'py, PyAny>> {
        let grid = grid_of(grid)?;
        let cells = pairs(&xy, "xy")?
            .iter()
            .map(|p| {
                let c = self.inner.world_to_cell(grid, p[0], p[1]);
                [c.row, c.col]
            })
            .collect();
        pairs_array(py, cells)
    }

    fn cell_to_world<'py>(&self, py: Python<'py>, rc: PyReadonlyArrayDyn<'py, f64>, grid: &str) -> PyResult<Bound<'py, PyAny>> {
        let grid = grid_of(grid)?;
        let world = pairs(&rc, "rc")?
            .iter()
            .map(|c| {
                let (x, y) = self.inner.cell_to_world(grid, Cell { row: c[0], col: c[1] });
                [x, y]
            })
            .collect();
        pairs_array(py, world)
    }

    fn occupancy_at<'py>(
        &self,
        py: Python<'py>,
        outputs: &Bound<'py, PyDict>,
        waypoint: usize,
        xy: PyReadonlyArrayDyn<'py, f64>,
        item: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let points = pairs(&xy, "xy")?;
        let logits = logits(outputs)?;
        let data = logits.as_slice().map_err(|_| to_py(strajnet::Error::tensor("output.logits", "must be C-contiguous")))?;
        let occ = self.inner.occupancy_in(data, item, waypoint, &points).map_err(to_py)?;
        let (k, d) = (points.len(), PyDict::new(py));
        d.set_item("observed", array(py, occ.observed, &[k])?)?;
        d.set_item("occluded", array(py, occ.occluded, &[k])?)?;
        Ok(d)
    }

    fn flow_at<'py>(
        &self,
        py: Python<'py>,
        outputs: &Bound<'py, PyDict>,
        waypoint: usize,
        xy: PyReadonlyArrayDyn<'py, f64>,
        item: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let points = pairs(&xy, "xy")?;
        let logits = logits(outputs)?;
        let data = logits.as_slice().map_err(|_| to_py(strajnet::Error::tensor("output.logits", "must be C-contiguous")))?;
        pairs_array(py, self.inner.flow_in(data, item, waypoint, &points).map_err(to_py)?)
    }
}
