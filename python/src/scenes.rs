//! `strajnet.read_scenes` and `strajnet.waypoint_grids`: Waymo Open Motion TFRecords streamed as
//! dicts of numpy arrays.
//!
//! A background thread reads the records (plain or gzip, both CRCs checked), builds a few at a
//! time in parallel (rayon) and hands them over a bounded channel, so memory stays at a few
//! scenes and building overlaps whatever the caller does with the previous scene. `__next__`
//! waits without the GIL. A bad record ends the stream with an exception after the records
//! before it; dropping the iterator stops the thread.

use crate::convert::{array, f32_array, occupancy_u8};
use crate::errors::{panic_error, to_py, to_py_in};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Mutex;
use strajnet::config::{dims, Preset};
use strajnet::scene::grids::{AgentBoxes, AgentType, GridConfig, WaypointGrids};
use strajnet::scene::{self, tfrecord, SceneSample};

/// What each record becomes.
#[derive(Clone, Copy)]
enum Build {
    /// Model inputs and vehicle truth (`read_scenes`).
    Scenes(Preset),
    /// Only the truth waypoint grids of one agent type (`waypoint_grids`).
    Grids(AgentType),
}

enum Item {
    Scene(Box<SceneSample>),
    Grids { scenario_id: String, grids: WaypointGrids },
}

type Msg = PyResult<Item>;

fn build(payload: &[u8], index: usize, how: Build) -> strajnet::Result<Item> {
    match how {
        Build::Scenes(preset) => Ok(Item::Scene(Box::new(scene::sample_from_record(payload, index, preset)?))),
        Build::Grids(ty) => {
            let scene = scene::decode_record(payload, index)?;
            let boxes = AgentBoxes::recorded(&scene);
            Ok(Item::Grids { scenario_id: scene.frame.scenario_id.clone(), grids: boxes.waypoints(&GridConfig::DEFAULT, ty) })
        }
    }
}

/// Which records: K, K+N, ... counted across all files in order, the first `limit` only.
#[derive(Clone, Copy)]
struct Selection {
    shard: (usize, usize),
    limit: Option<usize>,
}

/// The producer thread: read, select, build a chunk in parallel, send in order.
fn produce(paths: Vec<PathBuf>, how: Build, sel: Selection, tx: SyncSender<Msg>) {
    let chunk = 2 * rayon::current_num_threads().max(1);
    let (k, n) = sel.shard;
    let mut global = 0usize;
    let mut pending: Vec<(String, tfrecord::Record)> = Vec::with_capacity(chunk);
    // Build and send the pending records; false when the stream must stop.
    let flush = |pending: &mut Vec<(String, tfrecord::Record)>| -> bool {
        let built: Vec<Msg> = pending
            .par_iter()
            .map(|(origin, r)| match catch_unwind(AssertUnwindSafe(|| build(&r.payload, r.index, how))) {
                Ok(Ok(item)) => Ok(item),
                Ok(Err(e)) => Err(to_py_in(e, origin)),
                Err(p) => Err(panic_error(p.as_ref())),
            })
            .collect();
        pending.clear();
        for m in built {
            let failed = m.is_err();
            if tx.send(m).is_err() || failed {
                return false;
            }
        }
        true
    };
    for path in paths {
        let reader = match tfrecord::open(&path) {
            Ok(r) => r,
            Err(e) => {
                if flush(&mut pending) {
                    let _ = tx.send(Err(to_py(e)));
                }
                return;
            }
        };
        for rec in reader {
            if sel.limit.is_some_and(|l| global >= l) {
                flush(&mut pending);
                return;
            }
            let rec = match rec {
                Ok(r) => r,
                Err(e) => {
                    if flush(&mut pending) {
                        let _ = tx.send(Err(to_py(e.into())));
                    }
                    return;
                }
            };
            global += 1;
            if (global - 1) % n != k {
                continue;
            }
            pending.push((path.display().to_string(), rec));
            if pending.len() == chunk && !flush(&mut pending) {
                return;
            }
        }
    }
    flush(&mut pending);
}

/// An iterator of scene dicts (see `strajnet.read_scenes`).
#[pyclass(name = "SceneIterator", module = "strajnet._strajnet")]
pub struct SceneIter {
    rx: Mutex<Option<Receiver<Msg>>>,
}

impl SceneIter {
    fn start(paths: Vec<PathBuf>, how: Build, shard: Option<(usize, usize)>, limit: Option<usize>) -> PyResult<Self> {
        if paths.is_empty() {
            return Err(PyValueError::new_err("no TFRecord files given"));
        }
        let shard = shard.unwrap_or((0, 1));
        if shard.1 == 0 || shard.0 >= shard.1 {
            return Err(PyValueError::new_err(format!("shard {:?}: need (K, N) with 0 <= K < N", shard)));
        }
        let (tx, rx) = sync_channel(2 * rayon::current_num_threads().max(1));
        let sel = Selection { shard, limit };
        std::thread::Builder::new()
            .name("strajnet-scenes".into())
            .spawn(move || {
                let tx2 = tx.clone();
                if let Err(p) = catch_unwind(AssertUnwindSafe(|| produce(paths, how, sel, tx))) {
                    let _ = tx2.send(Err(panic_error(p.as_ref())));
                }
            })
            .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("cannot start the reader thread: {e}")))?;
        Ok(SceneIter { rx: Mutex::new(Some(rx)) })
    }
}

fn item_dict<'py>(py: Python<'py>, item: Item) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    match item {
        Item::Scene(s) => {
            let SceneSample { scenario_id, inputs, truth, ogm_u8, map_rgb } = *s;
            let g = inputs.grid();
            d.set_item("scenario_id", scenario_id)?;
            d.set_item(strajnet::io::OGM, array(py, ogm_u8, &[1, g, g, dims::STEPS, 2])?)?;
            d.set_item(strajnet::io::MAP_IMAGE, f32_array(py, inputs.map_image)?)?;
            d.set_item(strajnet::io::VEC_FLOW, f32_array(py, inputs.vec_flow)?)?;
            d.set_item(strajnet::io::ACTORS, f32_array(py, inputs.actors)?)?;
            d.set_item(strajnet::io::OCCL_ACTORS, f32_array(py, inputs.occl_actors)?)?;
            d.set_item(scene::MAP_RGB, array(py, map_rgb, &[1, dims::MAP, dims::MAP, 3])?)?;
            d.set_item(scene::TRUTH_OBSERVED, occupancy_u8(py, &truth.observed_occupancy)?)?;
            d.set_item(scene::TRUTH_OCCLUDED, occupancy_u8(py, &truth.occluded_occupancy)?)?;
            d.set_item(scene::TRUTH_FLOW_ORIGIN, occupancy_u8(py, &truth.flow_origin_occupancy)?)?;
            d.set_item(scene::TRUTH_FLOW, f32_array(py, truth.flow)?)?;
        }
        Item::Grids { scenario_id, grids } => {
            let occ = [1, grids.waypoints, grids.height, grids.width];
            let flow = [1, grids.waypoints, grids.height, grids.width, 2];
            d.set_item("scenario_id", scenario_id)?;
            d.set_item(scene::TRUTH_OBSERVED, array(py, grids.observed_occupancy, &occ)?)?;
            d.set_item(scene::TRUTH_OCCLUDED, array(py, grids.occluded_occupancy, &occ)?)?;
            d.set_item(scene::TRUTH_FLOW_ORIGIN, array(py, grids.flow_origin_occupancy, &occ)?)?;
            d.set_item(scene::TRUTH_FLOW, array(py, grids.flow, &flow)?)?;
        }
    }
    Ok(d)
}

#[pymethods]
impl SceneIter {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let mut guard = self.rx.lock().map_err(|_| PyValueError::new_err("the scene iterator failed earlier"))?;
        let slot: &mut Option<Receiver<Msg>> = &mut guard;
        let Some(rx) = slot.as_mut() else { return Ok(None) };
        let msg = py.detach(move || rx.recv());
        match msg {
            Ok(Ok(item)) => Ok(Some(item_dict(py, item)?)),
            Ok(Err(e)) => {
                *slot = None;
                Err(e)
            }
            // The producer finished (or stopped).
            _ => {
                *slot = None;
                Ok(None)
            }
        }
    }
}

fn agent_type(name: &str) -> PyResult<AgentType> {
    AgentType::ALL.into_iter().find(|t| t.name() == name).ok_or_else(|| {
        PyValueError::new_err(format!("agent_type `{name}`: expected \"vehicles\", \"pedestrians\" or \"cyclists\""))
    })
}

/// Native `read_scenes`: the wrapper normalises the paths.
#[pyfunction]
#[pyo3(signature = (paths, preset="paper", shard=None, limit=None))]
pub fn read_scenes(
    paths: Vec<PathBuf>,
    preset: &str,
    shard: Option<(usize, usize)>,
    limit: Option<usize>,
) -> PyResult<SceneIter> {
    let preset: Preset = preset.parse().map_err(to_py)?;
    SceneIter::start(paths, Build::Scenes(preset), shard, limit)
}

/// Native `waypoint_grids`.
#[pyfunction]
#[pyo3(signature = (paths, agent_type="vehicles", shard=None, limit=None))]
pub fn waypoint_grids(
    paths: Vec<PathBuf>,
    agent_type: &str,
    shard: Option<(usize, usize)>,
    limit: Option<usize>,
) -> PyResult<SceneIter> {
    SceneIter::start(paths, Build::Grids(self::agent_type(agent_type)?), shard, limit)
}

/// The number of records of TFRecord files (their framing and checksums are checked).
#[pyfunction]
pub fn count_records(py: Python<'_>, paths: Vec<PathBuf>) -> PyResult<usize> {
    py.detach(|| {
        crate::errors::lib(|| {
            let mut n = 0;
            for p in &paths {
                for rec in tfrecord::open(p)? {
                    rec?;
                    n += 1;
                }
            }
            Ok(n)
        })
    })
}
