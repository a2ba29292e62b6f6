//! `strajnet.metrics` and `strajnet.Aggregate`: Waymo's occupancy-flow metrics on dicts of numpy
//! arrays, summed with the library's exact fixed-point sums (the sums of `eval --shard` /
//! `eval --merge`).

use crate::convert::{has, tensor_file};
use crate::errors::{guarded, lib};
use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use strajnet::config::dims::{LOGITS, OUT, WAYPOINTS};
use strajnet::metrics::files::{
    OUTPUT_FLOW, OUTPUT_OBSERVED, OUTPUT_OCCLUDED, TRUTH_FLOW, TRUTH_FLOW_ORIGIN, TRUTH_OBSERVED, TRUTH_OCCLUDED,
};
use strajnet::metrics::{self, Aggregate, PredictionBatch, TruthBatch};
use strajnet::tensors::{check_finite, check_shape, DType};

pub const LOGITS_NAME: &str = "output.logits";
const PREDICTION_NAMES: [&str; 3] = [OUTPUT_OBSERVED, OUTPUT_OCCLUDED, OUTPUT_FLOW];
const TRUTH_NAMES: [&str; 4] = [TRUTH_OBSERVED, TRUTH_OCCLUDED, TRUTH_FLOW_ORIGIN, TRUTH_FLOW];

/// What a prediction dict holds, copied out of Python (so the work can run without the GIL).
pub enum PredictionSource {
    /// `output.observed_occupancy`, `output.occluded_occupancy`, `output.flow`.
    Grids(strajnet::tensors::TensorFile),
    /// `output.logits` alone `[B,256,256,32]`, turned into the three as `strajnet submit` does.
    Logits(strajnet::tensors::TensorFile),
}

impl PredictionSource {
    pub fn from_py(pred: &Bound<'_, PyAny>) -> PyResult<Self> {
        if !has(pred, OUTPUT_OBSERVED)? && has(pred, LOGITS_NAME)? {
            Ok(PredictionSource::Logits(tensor_file(pred, &[LOGITS_NAME], "the prediction")?))
        } else {
            Ok(PredictionSource::Grids(tensor_file(pred, &PREDICTION_NAMES, "the prediction")?))
        }
    }

    /// Checked as `strajnet metrics` checks a prediction file.
    pub fn batch(self) -> strajnet::Result<PredictionBatch> {
        match self {
            PredictionSource::Grids(f) => PredictionBatch::from_file(&f),
            PredictionSource::Logits(f) => {
                let logits = f.f32_of(LOGITS_NAME, &[DType::F32, DType::F16])?;
                check_shape(LOGITS_NAME, &logits.shape, &[None, Some(OUT), Some(OUT), Some(LOGITS)])?;
                check_finite(LOGITS_NAME, &logits)?;
                if logits.shape[0] == 0 {
                    return Err(strajnet::Error::tensor(LOGITS_NAME, "batch size 0"));
                }
                let out = strajnet::io::Outputs { logits, intermediates: Default::default() };
                Ok(PredictionBatch {
                    observed_occupancy: out.observed_occupancy(),
                    occluded_occupancy: out.occluded_occupancy(),
                    flow: out.flow(),
                })
            }
        }
    }
}

/// Score every scene of a prediction batch against the truth and add it to `agg`, with the
/// library's readers (every dtype, shape and value rule of `strajnet metrics`).
fn add_batch(agg: &mut Aggregate, pred: PredictionSource, truth: strajnet::tensors::TensorFile) -> strajnet::Result<()> {
    let pred = pred.batch()?;
    let truth = TruthBatch::from_file(&truth, Some(pred.batch()))?;
    for b in 0..pred.batch() {
        let scene = metrics::scene_metrics(&pred.scene(b), &truth.scene(b), WAYPOINTS, OUT, OUT)
            .map_err(|e| strajnet::Error::other(format!("scene {b} of the batch"), e))?;
        agg.add(&scene)?;
    }
    Ok(())
}

/// A truth occupancy as numpy holds it.
enum Occupancy<'py> {
    U8(PyReadonlyArrayDyn<'py, u8>),
    Bool(PyReadonlyArrayDyn<'py, bool>),
}

/// The dict's arrays borrowed in place, when they are already in the layout the metrics read
/// (float32 predictions and flow, uint8 or bool truth occupancies, C order, the expected
/// shapes): the common case, scored without copying the predictions.
struct Borrowed<'py> {
    pred: [PyReadonlyArrayDyn<'py, f32>; 3],
    truth: [Occupancy<'py>; 3],
    truth_flow: PyReadonlyArrayDyn<'py, f32>,
    batch: usize,
}

fn borrow_f32<'py>(m: &Bound<'py, PyAny>, name: &str, shape: &[usize]) -> PyResult<Option<PyReadonlyArrayDyn<'py, f32>>> {
    if !has(m, name)? {
        return Ok(None);
    }
    let v = m.get_item(name)?;
    Ok(match v.cast::<PyArrayDyn<f32>>() {
        Ok(a) if a.is_c_contiguous() && a.shape() == shape => a.try_readonly().ok(),
        _ => None,
    })
}

fn borrow_occupancy<'py>(m: &Bound<'py, PyAny>, name: &str, shape: &[usize]) -> PyResult<Option<Occupancy<'py>>> {
    if !has(m, name)? {
        return Ok(None);
    }
    let v = m.get_item(name)?;
    if let Ok(a) = v.cast::<PyArrayDyn<u8>>() {
        if a.is_c_contiguous() && a.shape() == shape {
            return Ok(a.try_readonly().ok().map(Occupancy::U8));
        }
    } else if let Ok(a) = v.cast::<PyArrayDyn<bool>>() {
        if a.is_c_contiguous() && a.shape() == shape {
            return Ok(a.try_readonly().ok().map(Occupancy::Bool));
        }
    }
    Ok(None)
}

impl<'py> Borrowed<'py> {
    fn try_new(pred: &Bound<'py, PyAny>, truth: &Bound<'py, PyAny>) -> PyResult<Option<Self>> {
        let Some(first) = (if has(pred, OUTPUT_OBSERVED)? { Some(pred.get_item(OUTPUT_OBSERVED)?) } else { None }) else {
            return Ok(None);
        };
        let Ok(first) = first.cast::<PyUntypedArray>() else { return Ok(None) };
        let batch = match first.shape() {
            [b, ..] if *b > 0 => *b,
            _ => return Ok(None),
        };
        let grid = [batch, WAYPOINTS, OUT, OUT];
        let pair = [batch, WAYPOINTS, OUT, OUT, 2];
        let (Some(o), Some(c), Some(f)) = (
            borrow_f32(pred, OUTPUT_OBSERVED, &grid)?,
            borrow_f32(pred, OUTPUT_OCCLUDED, &grid)?,
            borrow_f32(pred, OUTPUT_FLOW, &pair)?,
        ) else {
            return Ok(None);
        };
        let (Some(to), Some(tc), Some(tg), Some(tf)) = (
            borrow_occupancy(truth, TRUTH_OBSERVED, &grid)?,
            borrow_occupancy(truth, TRUTH_OCCLUDED, &grid)?,
            borrow_occupancy(truth, TRUTH_FLOW_ORIGIN, &grid)?,
            borrow_f32(truth, TRUTH_FLOW, &pair)?,
        ) else {
            return Ok(None);
        };
        Ok(Some(Borrowed { pred: [o, c, f], truth: [to, tc, tg], truth_flow: tf, batch }))
    }

    /// Score into `agg` without the GIL. `None`: some value breaks a rule (a probability out of
    /// range, a non-finite value, a truth cell not 0 or 1); the library's readers then say which.
    fn score(&self, py: Python<'_>, agg: &mut Aggregate) -> Option<strajnet::Result<()>> {
        let pred: Vec<&[f32]> = self.pred.iter().map(|a| a.as_slice().ok()).collect::<Option<_>>()?;
        // A numpy bool is one byte, 0 or 1: the metrics read both dtypes as u8 occupancies.
        let truth: Vec<&[u8]> = self
            .truth
            .iter()
            .map(|t| match t {
                Occupancy::U8(a) => a.as_slice().ok(),
                Occupancy::Bool(a) => a.as_slice().ok().map(bytemuck::cast_slice::<bool, u8>),
            })
            .collect::<Option<_>>()?;
        let truth_flow = self.truth_flow.as_slice().ok()?;
        let batch = self.batch;
        py.detach(move || {
            let guarded =
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| score_batch(agg, batch, &pred, &truth, truth_flow)));
            guarded.unwrap_or(None)
        })
    }
}

fn score_batch(
    agg: &mut Aggregate,
    batch: usize,
    pred: &[&[f32]],
    truth: &[&[u8]],
    truth_flow: &[f32],
) -> Option<strajnet::Result<()>> {
    let n = WAYPOINTS * OUT * OUT;
    let mut sum = agg.clone();
    for b in 0..batch {
        let p = metrics::Prediction {
            observed_occupancy: &pred[0][b * n..(b + 1) * n],
            occluded_occupancy: &pred[1][b * n..(b + 1) * n],
            flow: &pred[2][2 * b * n..2 * (b + 1) * n],
        };
        let t = metrics::Truth {
            observed_occupancy: &truth[0][b * n..(b + 1) * n],
            occluded_occupancy: &truth[1][b * n..(b + 1) * n],
            flow_origin_occupancy: &truth[2][b * n..(b + 1) * n],
            flow: &truth_flow[2 * b * n..2 * (b + 1) * n],
        };
        // A value the rules reject: let the library's readers report it.
        let scene = metrics::scene_metrics(&p, &t, WAYPOINTS, OUT, OUT).ok()?;
        if let Err(e) = sum.add(&scene) {
            return Some(Err(e));
        }
    }
    *agg = sum;
    Some(Ok(()))
}

/// Score a batch into `agg`: in place when the arrays allow it, else through the library's
/// readers (copies, conversions, and the library's error for any bad tensor).
fn add_py(py: Python<'_>, agg: &mut Aggregate, pred: &Bound<'_, PyAny>, truth: &Bound<'_, PyAny>) -> PyResult<()> {
    if let Some(borrowed) = Borrowed::try_new(pred, truth)? {
        if let Some(result) = borrowed.score(py, agg) {
            return result.map_err(crate::errors::to_py);
        }
    }
    let pred = PredictionSource::from_py(pred)?;
    let truth = tensor_file(truth, &TRUTH_NAMES, "the truth")?;
    let mut sum = agg.clone();
    let sum = py.detach(move || {
        lib(|| {
            add_batch(&mut sum, pred, truth)?;
            Ok(sum)
        })
    })?;
    *agg = sum;
    Ok(())
}

fn summary_json(agg: &Aggregate) -> String {
    agg.summary().to_json().to_string()
}

/// Mergeable metric sums of any number of scenes.
#[pyclass(name = "Aggregate", module = "strajnet._strajnet")]
#[derive(Clone)]
pub struct PyAggregate {
    agg: Aggregate,
}

#[pymethods]
impl PyAggregate {
    #[new]
    fn new() -> Self {
        PyAggregate { agg: Aggregate::new(WAYPOINTS) }
    }

    /// Score every scene of `pred` against `truth` and add them (nothing is added on an error).
    fn add(&mut self, py: Python<'_>, pred: &Bound<'_, PyAny>, truth: &Bound<'_, PyAny>) -> PyResult<()> {
        add_py(py, &mut self.agg, pred, truth)
    }

    /// Add another aggregate's sums.
    fn merge(&mut self, other: &PyAggregate) -> PyResult<()> {
        let mut agg = self.agg.clone();
        lib(|| agg.merge(&other.agg))?;
        self.agg = agg;
        Ok(())
    }

    /// Scenes added.
    #[getter]
    fn scenes(&self) -> u64 {
        self.agg.scenes
    }

    /// The means as JSON text (the object `strajnet metrics --json` prints).
    fn summary_json(&self) -> String {
        summary_json(&self.agg)
    }

    /// The exact sums as JSON text (the `aggregate` of an `eval --shard` part file).
    fn to_json(&self) -> PyResult<String> {
        guarded(|| serde_json::to_string(&self.agg).map_err(|e| PyValueError::new_err(e.to_string())))
    }

    /// Sums from [`to_json`]'s text, or from a whole `eval --shard` part file's text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| PyValueError::new_err(format!("aggregate JSON: {e}")))?;
        let value = match value.get("aggregate") {
            Some(inner) if value.get("format").is_some() => inner.clone(),
            _ => value,
        };
        let agg: Aggregate = serde_json::from_value(value).map_err(|e| PyValueError::new_err(format!("aggregate JSON: {e}")))?;
        lib(|| agg.validate("aggregate JSON"))?;
        Ok(PyAggregate { agg })
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<PyAggregate>().is_ok_and(|o| o.borrow().agg == self.agg)
    }

    fn __repr__(&self) -> String {
        format!("strajnet.Aggregate(scenes={})", self.agg.scenes)
    }
}

/// Native `metrics`: the summary JSON of one batch.
#[pyfunction]
pub fn metrics_json(py: Python<'_>, pred: &Bound<'_, PyAny>, truth: &Bound<'_, PyAny>) -> PyResult<String> {
    let mut agg = Aggregate::new(WAYPOINTS);
    add_py(py, &mut agg, pred, truth)?;
    Ok(summary_json(&agg))
}
