//! `strajnet.SubmissionWriter` / `strajnet.write_submission`: Waymo occupancy-flow challenge
//! submission shards, packed as `strajnet submit` packs them.

use crate::errors::{lib, to_py};
use crate::metrics::PredictionSource;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Mutex;
use strajnet::submit::{self, SubmissionHeader, SubmissionWriter};
use strajnet::Preset;

/// One shard `occupancy_flow_submission.binproto-KKKKK-of-00150`, written a batch at a time.
#[pyclass(name = "SubmissionWriter", module = "strajnet._strajnet")]
pub struct PySubmissionWriter {
    inner: Mutex<Option<SubmissionWriter>>,
}

fn closed() -> PyErr {
    PyValueError::new_err("this submission shard is already finished")
}

#[pymethods]
impl PySubmissionWriter {
    #[new]
    #[pyo3(signature = (directory, *, account_name, method_name, shard=0, authors=vec![], affiliation=String::new(),
        description=String::new(), method_link=String::new(), num_model_parameters=None, preset=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        directory: PathBuf,
        account_name: String,
        method_name: String,
        shard: usize,
        authors: Vec<String>,
        affiliation: String,
        description: String,
        method_link: String,
        num_model_parameters: Option<String>,
        preset: Option<&str>,
    ) -> PyResult<Self> {
        let num_model_parameters = match (num_model_parameters, preset) {
            (Some(n), _) => n,
            (None, Some(p)) => {
                let p: Preset = p.parse().map_err(to_py)?;
                submit::format_parameter_count(strajnet::weights::manifest::for_preset(p).map(|s| s.numel()).sum())
            }
            (None, None) => return Err(PyValueError::new_err(
                "give num_model_parameters (e.g. \"13.3M\"; the challenge server requires it) or the preset to derive it from",
            )),
        };
        let header = SubmissionHeader {
            account_name,
            unique_method_name: method_name,
            authors,
            affiliation,
            description,
            method_link,
            num_model_parameters,
        };
        let writer = lib(|| SubmissionWriter::new(&directory, header, shard))?;
        Ok(PySubmissionWriter { inner: Mutex::new(Some(writer)) })
    }

    /// Pack the scenes of `pred` (batch order) under `scenario_ids`.
    fn add(&self, py: Python<'_>, scenario_ids: Vec<String>, pred: &Bound<'_, PyAny>) -> PyResult<()> {
        let source = PredictionSource::from_py(pred)?;
        let mut guard = self.inner.lock().map_err(|_| closed())?;
        let writer = guard.as_mut().ok_or_else(closed)?;
        py.detach(|| {
            lib(|| {
                let batch = source.batch()?;
                if scenario_ids.len() != batch.batch() {
                    return Err(strajnet::Error::other(
                        "submission",
                        format!("{} scenario id(s) for a batch of {} prediction(s)", scenario_ids.len(), batch.batch()),
                    ));
                }
                for (b, id) in scenario_ids.iter().enumerate() {
                    let s = batch.scene(b);
                    writer.add(id, s.observed_occupancy, s.occluded_occupancy, s.flow)?;
                }
                Ok(())
            })
        })
    }

    /// Scenarios packed so far.
    fn __len__(&self) -> PyResult<usize> {
        Ok(self.inner.lock().map_err(|_| closed())?.as_ref().map_or(0, |w| w.len()))
    }

    /// Write the trailing fields and move the shard into place; returns its path.
    fn finish(&self, py: Python<'_>) -> PyResult<String> {
        let writer = self.inner.lock().map_err(|_| closed())?.take().ok_or_else(closed)?;
        py.detach(|| lib(|| writer.finish().map(|p| p.display().to_string())))
    }
}

/// `strajnet.pack_submission`: the gzip-compressed tar of a directory's shards.
#[pyfunction]
pub fn pack_submission(py: Python<'_>, directory: PathBuf, output: PathBuf) -> PyResult<Vec<String>> {
    py.detach(|| lib(|| submit::pack_archive(&directory, &output)))
}
