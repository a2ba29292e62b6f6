//! Predictions and truth as the CLI reads them from safetensors files: `output.*` (the model's
//! outputs, see `io::Outputs::write_into`) and `truth.*` (written by `strajnet scene`), batch
//! axis first. Every problem is an error naming the tensor.

use super::{Prediction, Truth};
use crate::config::dims::{OUT, WAYPOINTS};
use crate::error::{Error, Result};
use crate::tensors::{check_finite, check_shape, Array, DType, TensorFile};

/// Predicted observed-occupancy probabilities `[B,8,256,256]` (sigmoid of the logits).
pub const OUTPUT_OBSERVED: &str = "output.observed_occupancy";
/// Predicted occluded-occupancy probabilities `[B,8,256,256]`.
pub const OUTPUT_OCCLUDED: &str = "output.occluded_occupancy";
/// Predicted backward flow `[B,8,256,256,2]`, in cells.
pub const OUTPUT_FLOW: &str = "output.flow";
/// True observed occupancy `[B,8,256,256]`, 0/1.
pub const TRUTH_OBSERVED: &str = "truth.observed_occupancy";
/// True occluded occupancy `[B,8,256,256]`, 0/1.
pub const TRUTH_OCCLUDED: &str = "truth.occluded_occupancy";
/// True flow-origin occupancy `[B,8,256,256]`, 0/1.
pub const TRUTH_FLOW_ORIGIN: &str = "truth.flow_origin_occupancy";
/// True backward flow `[B,8,256,256,2]`, in cells.
pub const TRUTH_FLOW: &str = "truth.flow";

/// Predicted probabilities `[B,8,256,256]` and flow `[B,8,256,256,2]`.
#[derive(Clone, Debug)]
pub struct PredictionBatch {
    /// `output.observed_occupancy`, probabilities in `[0, 1]`.
    pub observed_occupancy: Array,
    /// `output.occluded_occupancy`, probabilities in `[0, 1]`.
    pub occluded_occupancy: Array,
    /// `output.flow`, `(dx, dy)` in cells.
    pub flow: Array,
}

/// True occupancies `[B,8,256,256]` (0/1 as f32) and flow `[B,8,256,256,2]`.
#[derive(Clone, Debug)]
pub struct TruthBatch {
    /// `truth.observed_occupancy`.
    pub observed_occupancy: Array,
    /// `truth.occluded_occupancy`.
    pub occluded_occupancy: Array,
    /// `truth.flow_origin_occupancy`.
    pub flow_origin_occupancy: Array,
    /// `truth.flow`, `(dx, dy)` in cells.
    pub flow: Array,
}

/// Shape `[B,8,256,256]` or, with `pair`, `[B,8,256,256,2]`; the batch must be `batch` (the
/// prediction's or the first tensor's) if known.
fn check_grid(name: &str, a: &Array, pair: bool, batch: Option<usize>) -> Result<()> {
    let mut expected = vec![None, Some(WAYPOINTS), Some(OUT), Some(OUT)];
    if pair {
        expected.push(Some(2));
    }
    check_shape(name, &a.shape, &expected)?;
    match batch {
        Some(b) if a.shape[0] != b => {
            Err(Error::tensor(name, format!("batch size {} differs from the prediction's {b}", a.shape[0])))
        }
        _ if a.shape[0] == 0 => Err(Error::tensor(name, "batch size 0")),
        _ => Ok(()),
    }
}

/// A 0/1 occupancy grid stored as U8, BOOL or F32.
fn read_occupancy(file: &TensorFile, name: &str, batch: Option<usize>) -> Result<Array> {
    let a = file.f32_of(name, &[DType::U8, DType::BOOL, DType::F32])?;
    check_grid(name, &a, false, batch)?;
    if let Some(i) = a.data.iter().position(|&v| v != 0.0 && v != 1.0) {
        return Err(Error::tensor(name, format!("value {} at flat index {i} is not 0 or 1", a.data[i])));
    }
    Ok(a)
}

fn read_float(file: &TensorFile, name: &str, pair: bool, batch: Option<usize>) -> Result<Array> {
    let a = file.f32(name)?;
    check_grid(name, &a, pair, batch)?;
    check_finite(name, &a)?;
    Ok(a)
}

impl PredictionBatch {
    /// Read and check the `output.*` tensors: shapes, one batch size, finite values, occupancies
    /// in `[0, 1]`.
    pub fn from_file(file: &TensorFile) -> Result<Self> {
        let observed = read_float(file, OUTPUT_OBSERVED, false, None)?;
        let b = Some(observed.shape[0]);
        let occluded = read_float(file, OUTPUT_OCCLUDED, false, b)?;
        for (name, a) in [(OUTPUT_OBSERVED, &observed), (OUTPUT_OCCLUDED, &occluded)] {
            if let Some(i) = a.data.iter().position(|v| !(0.0..=1.0).contains(v)) {
                return Err(Error::tensor(
                    name,
                    format!("value {} at flat index {i} is not a probability in [0, 1] (logits instead of sigmoid?)", a.data[i]),
                ));
            }
        }
        let flow = read_float(file, OUTPUT_FLOW, true, b)?;
        Ok(PredictionBatch { observed_occupancy: observed, occluded_occupancy: occluded, flow })
    }

    /// Batch size `B`.
    pub fn batch(&self) -> usize {
        self.observed_occupancy.shape[0]
    }

    /// Scene `i` of the batch.
    pub fn scene(&self, i: usize) -> Prediction<'_> {
        Prediction {
            observed_occupancy: item(&self.observed_occupancy, i),
            occluded_occupancy: item(&self.occluded_occupancy, i),
            flow: item(&self.flow, i),
        }
    }
}

impl TruthBatch {
    /// Read the `truth.*` tensors; `batch` (the prediction's) must match when given.
    pub fn from_file(file: &TensorFile, batch: Option<usize>) -> Result<Self> {
        let observed = read_occupancy(file, TRUTH_OBSERVED, batch)?;
        let b = Some(observed.shape[0]);
        Ok(TruthBatch {
            occluded_occupancy: read_occupancy(file, TRUTH_OCCLUDED, b)?,
            flow_origin_occupancy: read_occupancy(file, TRUTH_FLOW_ORIGIN, b)?,
            flow: read_float(file, TRUTH_FLOW, true, b)?,
            observed_occupancy: observed,
        })
    }

    /// Whether a file holds truth at all (`truth.observed_occupancy` present).
    pub fn present(file: &TensorFile) -> bool {
        file.contains(TRUTH_OBSERVED)
    }

    /// Batch size `B`.
    pub fn batch(&self) -> usize {
        self.observed_occupancy.shape[0]
    }

    /// Scene `i` of the batch.
    pub fn scene(&self, i: usize) -> Truth<'_> {
        Truth {
            observed_occupancy: item(&self.observed_occupancy, i),
            occluded_occupancy: item(&self.occluded_occupancy, i),
            flow_origin_occupancy: item(&self.flow_origin_occupancy, i),
            flow: item(&self.flow, i),
        }
    }
}

/// Batch item `i` of an array, borrowed.
fn item(a: &Array, i: usize) -> &[f32] {
    let n: usize = a.shape[1..].iter().product();
    &a.data[i * n..(i + 1) * n]
}
