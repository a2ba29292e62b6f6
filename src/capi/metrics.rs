//! The official occupancy-flow metrics of one scene, read and checked by the library's own
//! readers (`PredictionBatch` / `TruthBatch`, what `strajnet metrics` reads files with).

use super::error::{guard, write_out, Failure, StrajnetStatus};
use super::tensor::{file_of_tensors, Role, StrajnetTensor};
use crate::config::dims::{OUT, WAYPOINTS};
use crate::metrics::{self, Metric, PredictionBatch, TruthBatch, NUM_METRICS};
use std::ffi::{c_char, CString};
use std::sync::LazyLock;

/// The number of metrics (in the order of Waymo's `OccupancyFlowMetrics` proto:
/// observed AUC, occluded AUC, observed IoU, occluded IoU, flow EPE, flow-warped AUC, flow-warped IoU).
pub const STRAJNET_METRICS: usize = 7;
/// The number of waypoints (one second apart).
pub const STRAJNET_WAYPOINTS: usize = 8;

// Literals above, so that the header states the numbers; the library's own must agree.
const _: () = assert!(STRAJNET_METRICS == NUM_METRICS && STRAJNET_WAYPOINTS == WAYPOINTS);

/// What the official metrics give for one scene.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrajnetSceneMetrics {
    /// The seven scene values (index i is `strajnet_metric_name(i)`), each the mean over the
    /// waypoints it counts at, 0 where none counts.
    pub values: [f32; STRAJNET_METRICS],
    /// Per waypoint, each metric's value where that waypoint counts, NaN where it does not.
    pub per_waypoint: [[f32; STRAJNET_METRICS]; STRAJNET_WAYPOINTS],
    /// Waypoints with observed occupancy, with occluded occupancy, with flow.
    pub counts: [u32; 3],
}

static METRIC_NAMES: LazyLock<Vec<CString>> =
    LazyLock::new(|| Metric::ALL.iter().map(|m| super::error::c_string(m.name())).collect());

/// The scores of batch item `item` of the caller's prediction and truth tensors.
///
/// # Safety
/// As `file_of_tensors`.
unsafe fn score(tensors: *const StrajnetTensor, count: usize, item: usize) -> Result<StrajnetSceneMetrics, Failure> {
    // SAFETY: the caller's contract for `tensors`.
    let file = unsafe { file_of_tensors(tensors, count, "tensors", Role::Tensor) }?;
    let pred = PredictionBatch::from_file(&file)?;
    let truth = TruthBatch::from_file(&file, Some(pred.batch()))?;
    if item >= pred.batch() {
        return Err(Failure::Argument(format!("item {item} out of range: the tensors hold {} scenes", pred.batch())));
    }
    let scene = metrics::scene_metrics(&pred.scene(item), &truth.scene(item), WAYPOINTS, OUT, OUT)?;
    let mut per_waypoint = [[f32::NAN; STRAJNET_METRICS]; STRAJNET_WAYPOINTS];
    for (row, values) in per_waypoint.iter_mut().zip(&scene.per_waypoint) {
        for (cell, v) in row.iter_mut().zip(values) {
            *cell = v.unwrap_or(f32::NAN);
        }
    }
    Ok(StrajnetSceneMetrics { values: scene.values, per_waypoint, counts: scene.counts })
}

/// The official metrics of scene `item` of a batch, from `count` caller tensors named as
/// `strajnet metrics` reads them: the prediction `output.observed_occupancy`,
/// `output.occluded_occupancy` (probabilities in [0, 1], `[B,8,256,256]`, float) and
/// `output.flow` (`[B,8,256,256,2]`, cells) — e.g. the views of `strajnet_session_output` — and
/// the truth `truth.observed_occupancy`, `truth.occluded_occupancy`,
/// `truth.flow_origin_occupancy` (0/1 as U8, BOOL or F32) and `truth.flow` (as `strajnet scene`
/// writes them). A bad tensor is `STRAJNET_ERROR_TENSOR` naming it.
///
/// Ownership: the caller keeps the tensors (read during the call); `*out` is the caller's struct.
#[no_mangle]
pub unsafe extern "C" fn strajnet_scene_metrics(
    tensors: *const StrajnetTensor,
    count: usize,
    item: usize,
    out: *mut StrajnetSceneMetrics,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe { write_out(out, "out", score(tensors, count, item)?) })
}

/// The proto field name of metric `index` (0..STRAJNET_METRICS-1), e.g. `"vehicles_observed_auc"`.
///
/// Ownership: a static string; never free it.
#[no_mangle]
pub unsafe extern "C" fn strajnet_metric_name(index: usize, out: *mut *const c_char) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let name = METRIC_NAMES
            .get(index)
            .ok_or_else(|| Failure::Argument(format!("metric {index} out of range 0..{STRAJNET_METRICS}")))?;
        write_out(out, "out", name.as_ptr())
    })
}
