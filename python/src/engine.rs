//! `strajnet.Engine`: the model, loaded once, run on dicts of numpy arrays.
//!
//! An `Engine` holds one `strajnet::Model` (shared, immutable) and a pool of `Session`s: a run
//! takes a free session (or opens one), runs without the GIL and without any lock held, and
//! gives it back, so Python threads calling one engine run in parallel.

use crate::convert::{f32_array, tensor_file};
use crate::errors::{guarded, lib, to_py};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;
use strajnet::io::{Inputs, Outputs, ACTORS, MAP_IMAGE, OCCL_ACTORS, OGM, VEC_FLOW};
use strajnet::weights::Weights;
use strajnet::{Backend, CpuKernels, Model, ModelOptions, Precision, Preset, Session};

/// The `input.*` names the model reads.
pub const INPUT_NAMES: [&str; 5] = [OGM, MAP_IMAGE, VEC_FLOW, ACTORS, OCCL_ACTORS];

/// The model on one backend, with a pool of sessions (one per concurrent caller).
#[pyclass(name = "Engine", module = "strajnet._strajnet", frozen)]
pub struct PyEngine {
    model: Model,
    sessions: Mutex<Vec<Session>>,
    preset: Preset,
    description: String,
    weights: String,
    parameters: usize,
}

#[pymethods]
impl PyEngine {
    /// `options`: `(backend, precision, cpu_kernels)` as the Python `Engine` takes them.
    #[new]
    #[pyo3(signature = (weights=None, preset=None, seed=1, options=("auto".to_string(), "f32".to_string(), "auto".to_string())))]
    fn new(
        py: Python<'_>,
        weights: Option<PathBuf>,
        preset: Option<&str>,
        seed: u64,
        options: (String, String, String),
    ) -> PyResult<Self> {
        let (backend, precision, cpu_kernels) = options;
        let preset: Option<Preset> = preset.map(str::parse).transpose().map_err(to_py)?;
        let backend: Backend = backend.parse().map_err(to_py)?;
        let precision: Precision = precision.parse().map_err(to_py)?;
        let cpu_kernels: CpuKernels = cpu_kernels.parse().map_err(to_py)?;
        let (model, unused, origin, parameters) = py.detach(|| {
            lib(|| {
                // The preset rules of `strajnet run`, without an input grid.
                let w = Weights::resolve(weights.as_deref(), preset, seed, None)?;
                let (unused, origin, parameters) = (w.unused_warning(), w.origin.clone(), w.parameter_count());
                let opts = ModelOptions { backend, precision, cpu_kernels, ..Default::default() };
                Ok((Model::load(w, &opts)?, unused, origin, parameters))
            })
        })?;
        if let Some(msg) = unused {
            let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
            PyErr::warn(py, &category, &std::ffi::CString::new(msg).unwrap_or_default(), 1)?;
        }
        Ok(PyEngine {
            preset: model.preset(),
            description: model.describe(),
            model,
            sessions: Mutex::new(Vec::new()),
            weights: origin,
            parameters,
        })
    }

    /// One forward pass on the `input.*` arrays of `inputs` (other keys are ignored).
    fn run<'py>(&self, py: Python<'py>, inputs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let file = tensor_file(inputs, &INPUT_NAMES, "the inputs")?;
        let (logits, observed, occluded, flow) = py.detach(|| {
            guarded(|| {
                let inputs = Inputs::from_file(&file).map_err(to_py)?;
                drop(file);
                let free = self.sessions.lock().unwrap_or_else(|e| e.into_inner()).pop();
                let mut session = match free {
                    Some(s) => s,
                    None => self.model.session().map_err(to_py)?,
                };
                let out: Outputs = session.run(&inputs).map_err(to_py)?;
                self.sessions.lock().unwrap_or_else(|e| e.into_inner()).push(session);
                let (observed, occluded, flow) = (out.observed_occupancy(), out.occluded_occupancy(), out.flow());
                Ok((out.logits, observed, occluded, flow))
            })
        })?;
        let d = PyDict::new(py);
        d.set_item("output.logits", f32_array(py, logits)?)?;
        d.set_item("output.observed_occupancy", f32_array(py, observed)?)?;
        d.set_item("output.occluded_occupancy", f32_array(py, occluded)?)?;
        d.set_item("output.flow", f32_array(py, flow)?)?;
        Ok(d)
    }

    /// `paper` or `challenge`.
    #[getter]
    fn preset(&self) -> &'static str {
        self.preset.name()
    }

    /// The input grid side G of the preset (256 or 512).
    #[getter]
    fn grid(&self) -> usize {
        self.preset.grid()
    }

    /// `cpu` or the GPU adapter.
    #[getter]
    fn device(&self) -> &str {
        &self.description
    }

    /// Where the weights came from.
    #[getter]
    fn weights(&self) -> &str {
        &self.weights
    }

    /// Trainable parameters of the loaded weights.
    #[getter]
    fn parameters(&self) -> usize {
        self.parameters
    }

    fn __repr__(&self) -> String {
        format!("strajnet.Engine(preset={:?}, device={:?}, weights={:?})", self.preset.name(), self.description, self.weights)
    }
}
