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

pub use aggregate::{Aggregate, Summary};
pub use files::{PredictionBatch, TruthBatch};

use crate::error::{Error, Result};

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

/// One scene's true waypoint grids, borrowed: occupancies `[K,H,W]` (0/1), flow `[K,H,W,2]`.
#[derive(Clone, Copy, Debug)]
pub struct Truth<'a> {
    /// Observed vehicles at each waypoint, `[K,H,W]`.
    pub observed_occupancy: &'a [f32],
    /// Occluded vehicles at each waypoint, `[K,H,W]`.
    pub occluded_occupancy: &'a [f32],
    /// All vehicles at the start of each waypoint (warped by the predicted flow), `[K,H,W]`.
    pub flow_origin_occupancy: &'a [f32],
    /// True backward flow in cells, `[K,H,W,2]`.
    pub flow: &'a [f32],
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

/// `clip(a + b, 0, 1)`, the "all vehicles" occupancy of the flow-grounded metrics, into `out`.
fn clipped_sum_into(a: &[f32], b: &[f32], out: &mut Vec<f32>) {
    out.clear();
    out.extend(a.iter().zip(b).map(|(&x, &y)| (x + y).clamp(0.0, 1.0)));
}

/// Per-thread buffers of the flow-grounded metrics, kept from one waypoint (and one scene) to
/// the next: fresh pages for every grid cost a page fault each, about a quarter of the metrics'
/// time when an allocator has just given its memory back to the system.
#[derive(Default)]
struct FlowScratch {
    padded: Vec<f32>,
    warped: Vec<f32>,
    true_all: Vec<f32>,
    grounded: Vec<f32>,
}

thread_local! {
    static FLOW_SCRATCH: std::cell::RefCell<FlowScratch> = std::cell::RefCell::default();
}

/// The grids of one scene with their names, values per cell (2 for a flow) and whether they
/// hold probabilities, in the order their errors are reported.
fn grids<'a>(pred: &Prediction<'a>, truth: &Truth<'a>) -> [(&'static str, &'a [f32], usize, bool); 7] {
    [
        ("prediction observed_occupancy", pred.observed_occupancy, 1, true),
        ("prediction occluded_occupancy", pred.occluded_occupancy, 1, true),
        ("prediction flow", pred.flow, 2, false),
        ("truth observed_occupancy", truth.observed_occupancy, 1, false),
        ("truth occluded_occupancy", truth.occluded_occupancy, 1, false),
        ("truth flow_origin_occupancy", truth.flow_origin_occupancy, 1, false),
        ("truth flow", truth.flow, 2, false),
    ]
}

/// Check the grids of one scene: lengths consistent with `waypoints` x `h` x `w` and, with
/// `values`, values finite and probabilities in [0, 1] (Keras' AUC asserts this too).
fn check(pred: &Prediction, truth: &Truth, waypoints: usize, h: usize, w: usize, values: bool) -> Result<()> {
    let n = waypoints * h * w;
    for (name, data, per_cell, _) in grids(pred, truth) {
        let len = per_cell * n;
        if data.len() != len {
            return Err(Error::tensor(name, format!("{} values, expected {len} ({waypoints} waypoints of {h}x{w})", data.len())));
        }
    }
    if !values {
        return Ok(());
    }
    for (name, data, _, probability) in grids(pred, truth) {
        let bad = |v: &f32| !v.is_finite() | (probability & !(0.0..=1.0).contains(v));
        // A branch-free scan first (it vectorises); the position only on a failure.
        if let Some(i) = if all_valid(data, probability) { None } else { data.iter().position(bad) } {
            let what = if probability { "not a probability in [0, 1]" } else { "not finite" };
            return Err(Error::tensor(name, format!("value {} at flat index {i} is {what}", data[i])));
        }
    }
    Ok(())
}

/// Whether every value is finite and, for a probability, in [0, 1]: a scan without branches or
/// early exits over blocks, on integer masks (NaN fails both comparisons; a value is finite when
/// its exponent bits are not all ones).
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2+fma", "x86_64+sse4.1"))]
fn all_valid(data: &[f32], probability: bool) -> bool {
    // Negated comparisons (true for NaN) or-ed into a mask: this form vectorises, where
    // `contains` or and-ed comparisons stayed scalar.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    let block_ok = |c: &[f32]| -> bool {
        let bad = if probability {
            c.iter().fold(0u32, |acc, &v| acc | u32::from(!(v >= 0.0) | !(v <= 1.0)))
        } else {
            c.iter().fold(0u32, |acc, &v| acc | u32::from(v.to_bits() & 0x7f80_0000 == 0x7f80_0000))
        };
        bad == 0
    };
    data.chunks(4096).all(block_ok)
}

/// The official metrics of one scene with `waypoints` waypoints of `h` x `w` cells.
pub fn scene_metrics(pred: &Prediction, truth: &Truth, waypoints: usize, h: usize, w: usize) -> Result<SceneMetrics> {
    check(pred, truth, waypoints, h, w, false)?;
    let n = h * w;
    fn at(s: &[f32], k: usize, n: usize) -> &[f32] {
        &s[k * n..(k + 1) * n]
    }

    // Which waypoints count: observed / occluded where the true grid has an occupied cell; flow
    // where (observed at k and k-1) or (occluded at k and k-1), waypoint -1 (now) counting as both.
    let has_observed: Vec<bool> = (0..waypoints).map(|k| at(truth.observed_occupancy, k, n).iter().any(|&v| v > 0.0)).collect();
    let has_occluded: Vec<bool> = (0..waypoints).map(|k| at(truth.occluded_occupancy, k, n).iter().any(|&v| v > 0.0)).collect();
    let before = |has: &[bool], k: usize| k == 0 || has[k - 1];
    let has_flow: Vec<bool> = (0..waypoints)
        .map(|k| (has_observed[k] && before(&has_observed, k)) || (has_occluded[k] && before(&has_occluded, k)))
        .collect();
    let counts = [&has_observed, &has_occluded, &has_flow].map(|h| h.iter().filter(|&&b| b).count() as u32);

    // The waypoints are independent: score them in parallel. Each task first checks its
    // waypoint's values (while they come into its core's cache); on a bad value the whole scene
    // is checked in order for the error that names the first one.
    use rayon::prelude::*;
    let scored: Option<Vec<[Option<f32>; NUM_METRICS]>> = (0..waypoints)
        .into_par_iter()
        .map(|k| {
            let valid = grids(pred, truth)
                .iter()
                .all(|&(_, data, per_cell, probability)| all_valid(&data[k * per_cell * n..(k + 1) * per_cell * n], probability));
            if !valid {
                return None;
            }
            let (t_obs, t_occ) = (at(truth.observed_occupancy, k, n), at(truth.occluded_occupancy, k, n));
            let (p_obs, p_occ) = (at(pred.observed_occupancy, k, n), at(pred.occluded_occupancy, k, n));
            let mut values = [None; NUM_METRICS];
            if has_observed[k] {
                values[Metric::ObservedAuc.index()] = Some(auc::pr_auc(t_obs, p_obs));
                values[Metric::ObservedIou.index()] = Some(iou::soft_iou(t_obs, p_obs));
            }
            if has_occluded[k] {
                values[Metric::OccludedAuc.index()] = Some(auc::pr_auc(t_occ, p_occ));
                values[Metric::OccludedIou.index()] = Some(iou::soft_iou(t_occ, p_occ));
            }
            if has_flow[k] {
                let (t_flow, p_flow) = (at(truth.flow, k, 2 * n), at(pred.flow, k, 2 * n));
                values[Metric::FlowEpe.index()] = Some(epe::flow_epe(t_flow, p_flow));
                // Flow-grounded occupancy: right only where both the occupancy and the flow
                // (tracing the occupancy one second earlier forward) are right.
                FLOW_SCRATCH.with_borrow_mut(|FlowScratch { padded, warped, true_all, grounded }| {
                    let origin = at(truth.flow_origin_occupancy, k, n);
                    warp::flow_warp_into(origin, p_flow, h, w, padded, warped);
                    clipped_sum_into(t_obs, t_occ, true_all);
                    clipped_sum_into(p_obs, p_occ, grounded);
                    for (g, w) in grounded.iter_mut().zip(warped.iter()) {
                        *g *= w;
                    }
                    values[Metric::FlowWarpedOccupancyAuc.index()] = Some(auc::pr_auc(true_all, grounded));
                    values[Metric::FlowWarpedOccupancyIou.index()] = Some(iou::soft_iou(true_all, grounded));
                });
            }
            Some(values)
        })
        .collect();
    let Some(per_waypoint) = scored else {
        check(pred, truth, waypoints, h, w, true)?;
        return Err(Error::tensor("prediction", "a value failed the checks but none was found"));
        // unreachable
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
