//! The Waymo Open Dataset occupancy-flow metrics (vehicles), computed the way the official
//! `occupancy_flow_metrics.compute_occupancy_flow_metrics` computes them, without TensorFlow.
//!
//! The module knows nothing of the model: it scores waypoint grids (predicted probabilities and
//! flow against the true grids) of one scene at a time ([`scene_metrics`]), and [`aggregate`]
//! combines scenes into mergeable sums so that many processes can share a large evaluation.
//!
//! Per scene and waypoint k (see the golden data's README, "Behaviour of the official tools"):
//! - observed / occluded [`auc`] (Keras PR-AUC, 100 thresholds, interpolation) and soft [`iou`],
//!   counted only where the true observed / occluded grid of k has an occupied cell;
//! - flow [`epe`] over the cells with non-zero true flow, and the flow-grounded AUC and IoU of
//!   `clip(pred_obs + pred_occ, 0, 1) * warp(true_flow_origin, pred_flow)` ([`warp`]) against
//!   `clip(true_obs + true_occ, 0, 1)`, counted where (observed at k and k-1) or (occluded at k
//!   and k-1), with k = -1 counting as true;
//! - each of the seven scene values is the f32 mean over its counted waypoints, 0 if none count.

pub mod aggregate;
pub mod auc;
pub mod epe;
pub mod files;
pub mod iou;
pub mod warp;
mod waypoint;

pub use aggregate::{Aggregate, Summary};
pub use files::{PredictionBatch, TruthBatch};

use crate::error::{Error, Result};

/// The metrics' tests' fixed-seed random numbers in [0, 1) (a linear congruential generator).
#[cfg(test)]
fn test_uniform(seed: u32) -> impl FnMut() -> f32 {
    let mut state = seed;
    move || {
        state = state.wrapping_mul(1664525).wrapping_add(1013904223);
        (state >> 8) as f32 / (1u32 << 24) as f32
    }
}

/// The seven metrics, in the order of Waymo's `OccupancyFlowMetrics` proto.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Metric {
    /// PR-AUC of observed occupancy.
    ObservedAuc,
    /// PR-AUC of occluded occupancy.
    OccludedAuc,
    /// Soft IoU of observed occupancy.
    ObservedIou,
    /// Soft IoU of occluded occupancy.
    OccludedIou,
    /// End-point error of the flow, in cells, over cells with non-zero true flow.
    FlowEpe,
    /// PR-AUC of the flow-warped occupancy.
    FlowWarpedOccupancyAuc,
    /// Soft IoU of the flow-warped occupancy.
    FlowWarpedOccupancyIou,
}

/// Number of [`Metric`]s.
pub const NUM_METRICS: usize = 7;

impl Metric {
    /// Every metric, in proto order (`ALL[m.index()] == m`).
    pub const ALL: [Metric; NUM_METRICS] = [
        Metric::ObservedAuc,
        Metric::OccludedAuc,
        Metric::ObservedIou,
        Metric::OccludedIou,
        Metric::FlowEpe,
        Metric::FlowWarpedOccupancyAuc,
        Metric::FlowWarpedOccupancyIou,
    ];

    /// Position in [`Metric::ALL`] and in [`SceneMetrics::values`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The proto field name, e.g. `vehicles_observed_auc`.
    pub fn name(self) -> &'static str {
        match self {
            Metric::ObservedAuc => "vehicles_observed_auc",
            Metric::OccludedAuc => "vehicles_occluded_auc",
            Metric::ObservedIou => "vehicles_observed_iou",
            Metric::OccludedIou => "vehicles_occluded_iou",
            Metric::FlowEpe => "vehicles_flow_epe",
            Metric::FlowWarpedOccupancyAuc => "vehicles_flow_warped_occupancy_auc",
            Metric::FlowWarpedOccupancyIou => "vehicles_flow_warped_occupancy_iou",
        }
    }

    /// The name without the `vehicles_` prefix (the `per_waypoint` keys of the golden JSON).
    pub fn short_name(self) -> &'static str {
        &self.name()["vehicles_".len()..]
    }

    /// Which waypoint-inclusion rule decides whether waypoint k counts for this metric.
    pub fn rule(self) -> Inclusion {
        match self {
            Metric::ObservedAuc | Metric::ObservedIou => Inclusion::Observed,
            Metric::OccludedAuc | Metric::OccludedIou => Inclusion::Occluded,
            _ => Inclusion::Flow,
        }
    }
}

/// The three waypoint-inclusion rules (and the three `num_waypoints_with_*` counts).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Inclusion {
    /// Waypoint `k` counts if its true observed grid has an occupied cell.
    Observed,
    /// Waypoint `k` counts if its true occluded grid has an occupied cell.
    Occluded,
    /// Waypoint `k` counts if (observed at `k` and `k-1`) or (occluded at `k` and `k-1`), `k = -1`
    /// counting as true.
    Flow,
}

impl Inclusion {
    /// The three rules, in the order of [`SceneMetrics::counts`].
    pub const ALL: [Inclusion; 3] = [Inclusion::Observed, Inclusion::Occluded, Inclusion::Flow];
    /// `num_waypoints_with_observed_occupancy` etc.
    pub fn count_name(self) -> &'static str {
        match self {
            Inclusion::Observed => "num_waypoints_with_observed_occupancy",
            Inclusion::Occluded => "num_waypoints_with_occluded_occupancy",
            Inclusion::Flow => "num_waypoints_with_flow",
        }
    }
}

/// One scene's predicted waypoint grids, borrowed: `[K,H,W]` probabilities and `[K,H,W,2]`
/// backward flow in cells (dx = columns, dy = rows), waypoint first.
#[derive(Clone, Copy, Debug)]
pub struct Prediction<'a> {
    /// Observed-occupancy probabilities, `[K,H,W]`.
    pub observed_occupancy: &'a [f32],
    /// Occluded-occupancy probabilities, `[K,H,W]`.
    pub occluded_occupancy: &'a [f32],
    /// Backward flow `(dx, dy)` in cells, `[K,H,W,2]`.
    pub flow: &'a [f32],
}

/// One scene's true waypoint grids, borrowed: occupancies `[K,H,W]`, flow `[K,H,W,2]`. The
/// occupancies are 0/1 as `f32` (any finite value is scored as it is) or as `u8` (0 or 1), see
/// [`Occupancy`].
#[derive(Clone, Copy, Debug)]
pub struct Truth<'a, T = f32> {
    /// Observed vehicles at each waypoint, `[K,H,W]`.
    pub observed_occupancy: &'a [T],
    /// Occluded vehicles at each waypoint, `[K,H,W]`.
    pub occluded_occupancy: &'a [T],
    /// All vehicles at the start of each waypoint (warped by the predicted flow), `[K,H,W]`.
    pub flow_origin_occupancy: &'a [T],
    /// True backward flow in cells, `[K,H,W,2]`.
    pub flow: &'a [f32],
}

/// The cell type of a true occupancy grid: `f32` (what files and scenes hold after reading) or
/// `u8` (what TFRecords, numpy users and the grids themselves hold, a quarter of the memory to
/// read).
pub trait Occupancy: Copy + Send + Sync + 'static {
    /// The cell as the metrics score it.
    fn value(self) -> f32;
    /// Whether the metrics reject the cell: a non-finite `f32`, a `u8` other than 0 or 1.
    fn invalid(self) -> bool;
    /// What a rejected cell is not, for the error.
    const RULE: &'static str;
}

impl Occupancy for f32 {
    #[inline(always)]
    fn value(self) -> f32 {
        self
    }
    #[inline(always)]
    fn invalid(self) -> bool {
        self.to_bits() & 0x7f80_0000 == 0x7f80_0000
    }
    const RULE: &'static str = "finite";
}

impl Occupancy for u8 {
    #[inline(always)]
    fn value(self) -> f32 {
        f32::from(self)
    }
    #[inline(always)]
    fn invalid(self) -> bool {
        self > 1
    }
    const RULE: &'static str = "0 or 1";
}

/// What the official function returns for one scene, plus the per-waypoint values it averages.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneMetrics {
    /// The seven means (index with [`Metric::index`]), 0 where no waypoint counts.
    pub values: [f32; NUM_METRICS],
    /// Per waypoint, each metric's value where that waypoint counts.
    pub per_waypoint: Vec<[Option<f32>; NUM_METRICS]>,
    /// `num_waypoints_with_{observed_occupancy, occluded_occupancy, flow}`.
    pub counts: [u32; 3],
}

impl SceneMetrics {
    /// The scene value of metric `m`.
    pub fn get(&self, m: Metric) -> f32 {
        self.values[m.index()]
    }
    /// Number of waypoints scored (`K`).
    pub fn waypoints(&self) -> usize {
        self.per_waypoint.len()
    }
}

thread_local! {
    /// Per-thread scratch of the flow warp (the padded origin), kept from one waypoint (and one
    /// scene) to the next: fresh pages for every grid cost a page fault each, a large part of
    /// the metrics' time when an allocator has just given its memory back to the system.
    static WARP_SCRATCH: std::cell::RefCell<Vec<f32>> = std::cell::RefCell::default();
}

/// The float grids of one scene with their names, values per cell (2 for a flow) and whether
/// they hold probabilities.
fn float_grids<'a, T>(pred: &Prediction<'a>, truth: &Truth<'a, T>) -> [(&'static str, &'a [f32], usize, bool); 4] {
    [
        ("prediction observed_occupancy", pred.observed_occupancy, 1, true),
        ("prediction occluded_occupancy", pred.occluded_occupancy, 1, true),
        ("prediction flow", pred.flow, 2, false),
        ("truth flow", truth.flow, 2, false),
    ]
}

fn occupancy_grids<'a, T>(truth: &Truth<'a, T>) -> [(&'static str, &'a [T]); 3] {
    [
        ("truth observed_occupancy", truth.observed_occupancy),
        ("truth occluded_occupancy", truth.occluded_occupancy),
        ("truth flow_origin_occupancy", truth.flow_origin_occupancy),
    ]
}

/// Check that the grids of one scene hold `waypoints` x `h` x `w` cells.
fn check_lengths<T>(pred: &Prediction, truth: &Truth<T>, waypoints: usize, h: usize, w: usize) -> Result<()> {
    let n = waypoints * h * w;
    let lengths = float_grids(pred, truth).map(|(name, data, per_cell, _)| (name, data.len(), per_cell));
    let occupancy_lengths = occupancy_grids(truth).map(|(name, data)| (name, data.len(), 1));
    for (name, got, per_cell) in lengths.into_iter().chain(occupancy_lengths) {
        let len = per_cell * n;
        if got != len {
            return Err(Error::tensor(name, format!("{got} values, expected {len} ({waypoints} waypoints of {h}x{w})")));
        }
    }
    Ok(())
}

/// The error naming the first value the metrics reject (a non-finite value, a probability
/// outside [0, 1] (Keras' AUC asserts this too), a truth occupancy its [`Occupancy`] type
/// rejects), in the order prediction, truth occupancies, true flow; `None` if there is none.
fn first_bad_value<T: Occupancy>(pred: &Prediction, truth: &Truth<T>) -> Option<Error> {
    let [obs, occ, p_flow, t_flow] = float_grids(pred, truth);
    let bad_float = |(name, data, _, probability): (&str, &[f32], usize, bool)| {
        let bad = |v: &f32| !v.is_finite() | (probability & !(0.0..=1.0).contains(v));
        let i = data.iter().position(bad)?;
        let what = if probability { "not a probability in [0, 1]" } else { "not finite" };
        Some(Error::tensor(name, format!("value {} at flat index {i} is {what}", data[i])))
    };
    let bad_occupancy = |(name, data): (&str, &[T])| {
        let i = data.iter().position(|v| v.invalid())?;
        Some(Error::tensor(name, format!("value {} at flat index {i} is not {}", data[i].value(), T::RULE)))
    };
    [obs, occ, p_flow]
        .into_iter()
        .find_map(bad_float)
        .or_else(|| occupancy_grids(truth).into_iter().find_map(bad_occupancy))
        .or_else(|| bad_float(t_flow))
}

/// The official metrics of one scene with `waypoints` waypoints of `h` x `w` cells.
pub fn scene_metrics<T: Occupancy>(
    pred: &Prediction,
    truth: &Truth<T>,
    waypoints: usize,
    h: usize,
    w: usize,
) -> Result<SceneMetrics> {
    check_lengths(pred, truth, waypoints, h, w)?;
    let n = h * w;
    fn at<T>(s: &[T], k: usize, n: usize) -> &[T] {
        &s[k * n..(k + 1) * n]
    }

    // Which waypoints count: observed / occluded where the true grid has an occupied cell; flow
    // where (observed at k and k-1) or (occluded at k and k-1), waypoint -1 (now) counting as both.
    let occupied = |grid: &[T], k: usize| at(grid, k, n).iter().any(|v| v.value() > 0.0);
    let has_observed: Vec<bool> = (0..waypoints).map(|k| occupied(truth.observed_occupancy, k)).collect();
    let has_occluded: Vec<bool> = (0..waypoints).map(|k| occupied(truth.occluded_occupancy, k)).collect();
    let before = |has: &[bool], k: usize| k == 0 || has[k - 1];
    let has_flow: Vec<bool> = (0..waypoints)
        .map(|k| (has_observed[k] && before(&has_observed, k)) || (has_occluded[k] && before(&has_occluded, k)))
        .collect();
    let counts = [&has_observed, &has_occluded, &has_flow].map(|h| h.iter().filter(|&&b| b).count() as u32);

    // The waypoints are independent: score them in parallel, each in one pass over its cells
    // that also checks its values. On a bad value the whole scene is checked in order for the
    // error that names the first one.
    use rayon::prelude::*;
    let scored: Option<Vec<[Option<f32>; NUM_METRICS]>> = (0..waypoints)
        .into_par_iter()
        .map(|k| {
            let cells = waypoint::Cells {
                p_obs: at(pred.observed_occupancy, k, n),
                p_occ: at(pred.occluded_occupancy, k, n),
                p_flow: at(pred.flow, k, 2 * n),
                t_obs: at(truth.observed_occupancy, k, n),
                t_occ: at(truth.occluded_occupancy, k, n),
                t_origin: at(truth.flow_origin_occupancy, k, n),
                t_flow: at(truth.flow, k, 2 * n),
            };
            let counted = waypoint::Counted { observed: has_observed[k], occluded: has_occluded[k], flow: has_flow[k] };
            WARP_SCRATCH.with_borrow_mut(|padded| waypoint::score(&cells, h, w, counted, padded))
        })
        .collect();
    let Some(per_waypoint) = scored else {
        return Err(first_bad_value(pred, truth)
            .unwrap_or_else(|| Error::tensor("prediction", "a value failed the checks but none was found")));
    };

    // Waymo's `_mean`: `tf.add_n` of the f32 values, divided by their number, stored in an
    // f32 proto field; 0 when no waypoint counts.
    let mut means = [0f32; NUM_METRICS];
    for m in Metric::ALL {
        let vals: Vec<f32> = per_waypoint.iter().filter_map(|v| v[m.index()]).collect();
        if !vals.is_empty() {
            let sum: f32 = vals.iter().sum();
            means[m.index()] = (f64::from(sum) / vals.len() as f64) as f32;
        }
    }
    Ok(SceneMetrics { values: means, per_waypoint, counts })
}
