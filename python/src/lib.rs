//! `strajnet._strajnet`, the native module behind the `strajnet` Python package
//! (python/strajnet/__init__.py holds the documented API over it).
//!
//! - [`engine`]: `Engine` (the only file that touches the library's engine API);
//! - [`scenes`]: `read_scenes`, `waypoint_grids`, `count_records` (TFRecords streamed as dicts);
//! - [`frames`]: `frame_inputs`, `read_frames`, `Georef` (a stack's frames as dicts, predictions
//!   at world points);
//! - [`metrics`]: `metrics_json`, `Aggregate` (the official metrics, exact sums);
//! - [`submit`]: `SubmissionWriter`, `pack_submission`;
//! - [`files`]: `load`, `save` (safetensors files as dicts);
//! - [`convert`]: numpy in (through the library's own file readers) and out (no copy);
//! - [`errors`]: library errors and panics as Python exceptions.

mod convert;
mod engine;
mod errors;
mod files;
mod frames;
mod metrics;
mod scenes;
mod submit;

use pyo3::prelude::*;

#[pymodule]
fn _strajnet(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("INPUT_NAMES", engine::INPUT_NAMES.to_vec())?;
    m.add_class::<engine::PyEngine>()?;
    m.add_class::<scenes::SceneIter>()?;
    m.add_class::<metrics::PyAggregate>()?;
    m.add_class::<submit::PySubmissionWriter>()?;
    m.add_class::<frames::FrameIter>()?;
    m.add_class::<frames::PyGeoref>()?;
    m.add_function(wrap_pyfunction!(frames::frame_inputs, m)?)?;
    m.add_function(wrap_pyfunction!(frames::read_frames, m)?)?;
    m.add_function(wrap_pyfunction!(scenes::read_scenes, m)?)?;
    m.add_function(wrap_pyfunction!(scenes::waypoint_grids, m)?)?;
    m.add_function(wrap_pyfunction!(scenes::count_records, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::metrics_json, m)?)?;
    m.add_function(wrap_pyfunction!(submit::pack_submission, m)?)?;
    m.add_function(wrap_pyfunction!(files::load, m)?)?;
    m.add_function(wrap_pyfunction!(files::save, m)?)?;
    Ok(())
}
