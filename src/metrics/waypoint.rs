//! One waypoint's metrics in one pass over its cells.
//!
//! [`super::scene_metrics`] scores every waypoint here. Each cell is read once and its terms go
//! to every metric at the same time (the value checks, the AUC histograms, the IoU and EPE sums,
//! the flow warp), so that a waypoint's grids (2 to 2.4 MB) stream through the cache once
//! instead of once per metric. The cell operations are those of [`auc`], [`iou`], [`epe`] and
//! [`warp`], and the sums keep the lanes of those modules (cell `i` in lane `i % 8`, in cell
//! order within a lane), so each value equals its module's whole-grid function bit for bit (the
//! tests check this).

use super::{auc, epe, iou, warp, Metric, Occupancy, NUM_METRICS};

/// Cells per block: the lanes of the sums, processed side by side so that they vectorise.
const L: usize = 8;

/// One waypoint's grids: `n = h * w` cells, flows interleaved `(dx, dy)`.
#[derive(Clone, Copy)]
pub(crate) struct Cells<'a, T> {
    pub p_obs: &'a [f32],
    pub p_occ: &'a [f32],
    pub p_flow: &'a [f32],
    pub t_obs: &'a [T],
    pub t_occ: &'a [T],
    pub t_origin: &'a [T],
    pub t_flow: &'a [f32],
}

/// Which of the waypoint's metrics count (the inclusion rules of [`super::Inclusion`]).
#[derive(Clone, Copy)]
pub(crate) struct Counted {
    pub observed: bool,
    pub occluded: bool,
    pub flow: bool,
}

/// The running state of every metric of a waypoint.
struct State {
    obs_auc: auc::LaneHistograms,
    occ_auc: auc::LaneHistograms,
    flow_auc: auc::LaneHistograms,
    obs_iou: iou::IouLanes,
    occ_iou: iou::IouLanes,
    flow_iou: iou::IouLanes,
    epe: epe::EpeLanes,
    /// Non-zero once a value breaks a rule (a probability outside [0, 1], a non-finite value, a
    /// truth occupancy its type rejects).
    bad: u32,
}

/// The waypoint's metric values where they count, or `None` if a value breaks a rule (the
/// caller then finds and names it). `padded` is the warp's scratch, reused between calls.
///
/// Every metric is computed, counted or not: branches in the loop would keep it from
/// vectorising, and a waypoint whose metrics do not count is rare.
pub(crate) fn score<T: Occupancy>(
    cells: &Cells<'_, T>,
    h: usize,
    w: usize,
    counted: Counted,
    padded: &mut Vec<f32>,
) -> Option<[Option<f32>; NUM_METRICS]> {
    let n = h * w;
    let mut state = State {
        obs_auc: auc::LaneHistograms::new(),
        occ_auc: auc::LaneHistograms::new(),
        flow_auc: auc::LaneHistograms::new(),
        obs_iou: iou::IouLanes::new(),
        occ_iou: iou::IouLanes::new(),
        flow_iou: iou::IouLanes::new(),
        epe: epe::EpeLanes::new(),
        bad: 0,
    };
    let sampler = warp::Sampler::new(cells.t_origin, h, w, padded);
    pass(cells, n, w, &sampler, &mut state);
    if state.bad != 0 {
        return None;
    }
    let mut values = [None; NUM_METRICS];
    if counted.observed {
        values[Metric::ObservedAuc.index()] = Some(state.obs_auc.total().auc());
        values[Metric::ObservedIou.index()] = Some(state.obs_iou.value(n));
    }
    if counted.occluded {
        values[Metric::OccludedAuc.index()] = Some(state.occ_auc.total().auc());
        values[Metric::OccludedIou.index()] = Some(state.occ_iou.value(n));
    }
    if counted.flow {
        values[Metric::FlowEpe.index()] = Some(state.epe.value());
        values[Metric::FlowWarpedOccupancyAuc.index()] = Some(state.flow_auc.total().auc());
        values[Metric::FlowWarpedOccupancyIou.index()] = Some(state.flow_iou.value(n));
    }
    Some(values)
}

/// Whether `v` is not finite (exponent bits all ones), as a mask bit.
#[inline(always)]
fn not_finite(v: f32) -> u32 {
    u32::from(v.to_bits() & 0x7f80_0000 == 0x7f80_0000)
}

/// Whether `v` is not a probability in [0, 1] (NaN included), as a mask bit.
#[inline(always)]
#[allow(clippy::neg_cmp_op_on_partial_ord, reason = "negated comparisons are true for NaN; this form vectorises")]
fn not_probability(v: f32) -> u32 {
    u32::from(!(v >= 0.0) | !(v <= 1.0))
}

/// `clip(a + b, 0, 1)`, the "all vehicles" occupancy of the flow-grounded metrics.
#[inline(always)]
fn all_vehicles(a: f32, b: f32) -> f32 {
    (a + b).clamp(0.0, 1.0)
}

/// The rows and columns of a block's lanes, as f32 (whole numbers, exact below 2^24).
#[derive(Clone, Copy)]
struct Positions {
    rows: [f32; L],
    cols: [f32; L],
}

impl Positions {
    /// Cells `0..L` of a grid `w` cells wide.
    fn first(w: usize) -> Self {
        Positions { rows: std::array::from_fn(|l| (l / w) as f32), cols: std::array::from_fn(|l| (l % w) as f32) }
    }

    /// On to the next block: `L` cells on, wrapping into the next rows (`wraps` times, enough
    /// for `L` cells of a row, once where `w >= L`), without branches.
    #[inline(always)]
    fn advance(&mut self, w: f32, wraps: usize) {
        for l in 0..L {
            self.cols[l] += L as f32;
        }
        for _ in 0..wraps {
            for l in 0..L {
                let wrap = self.cols[l] >= w;
                self.cols[l] -= if wrap { w } else { 0.0 };
                self.rows[l] += if wrap { 1.0 } else { 0.0 };
            }
        }
    }
}

/// Cells `i0..i0 + m` (`m <= L`, in lanes `0..m`) at `at`. Each step is a loop over the lanes
/// without branches, so that it vectorises; only the histogram increments and the warp's
/// corners go cell by cell.
#[inline(always)]
fn block<T: Occupancy>(
    cells: &Cells<'_, T>,
    i0: usize,
    m: usize,
    at: &Positions,
    sampler: &warp::Sampler<'_>,
    state: &mut State,
) {
    let (p_obs, p_occ) = (&cells.p_obs[i0..][..m], &cells.p_occ[i0..][..m]);
    let (p_flow, t_flow) = (&cells.p_flow[2 * i0..][..2 * m], &cells.t_flow[2 * i0..][..2 * m]);
    let (t_obs_raw, t_occ_raw, t_origin) = (&cells.t_obs[i0..][..m], &cells.t_occ[i0..][..m], &cells.t_origin[i0..][..m]);
    let (mut t_obs, mut t_occ) = ([0f32; L], [0f32; L]);
    let mut bad = 0u32;
    for l in 0..m {
        t_obs[l] = t_obs_raw[l].value();
        t_occ[l] = t_occ_raw[l].value();
        bad |= not_probability(p_obs[l]) | not_probability(p_occ[l]);
        bad |=
            not_finite(p_flow[2 * l]) | not_finite(p_flow[2 * l + 1]) | not_finite(t_flow[2 * l]) | not_finite(t_flow[2 * l + 1]);
        bad |= u32::from(t_obs_raw[l].invalid() | t_occ_raw[l].invalid() | t_origin[l].invalid());
    }
    state.bad |= bad;
    let (mut b_obs, mut b_occ) = ([0u32; L], [0u32; L]);
    for l in 0..m {
        b_obs[l] = auc::bucket_index(p_obs[l]);
        b_occ[l] = auc::bucket_index(p_occ[l]);
        state.obs_iou.add(l, t_obs[l], p_obs[l]);
        state.occ_iou.add(l, t_occ[l], p_occ[l]);
        state.epe.add(l, [t_flow[2 * l], t_flow[2 * l + 1]], [p_flow[2 * l], p_flow[2 * l + 1]]);
    }
    // Flow-grounded occupancy: right only where both the occupancy and the flow (tracing the
    // occupancy one second earlier forward) are right.
    let (mut corner, mut wx, mut wy) = ([0u32; L], [0f32; L], [0f32; L]);
    for l in 0..m {
        (corner[l], wx[l], wy[l]) = sampler.locate(at.cols[l], at.rows[l], p_flow[2 * l], p_flow[2 * l + 1]);
    }
    let mut corners = [[0f32; 4]; L];
    for l in 0..m {
        corners[l] = sampler.corners(corner[l]);
    }
    let (mut grounded, mut true_all, mut b_flow) = ([0f32; L], [0f32; L], [0u32; L]);
    for l in 0..m {
        let warped = warp::Sampler::interpolate(corners[l], wx[l], wy[l]);
        grounded[l] = all_vehicles(p_obs[l], p_occ[l]) * warped;
        true_all[l] = all_vehicles(t_obs[l], t_occ[l]);
        b_flow[l] = auc::bucket_index(grounded[l]);
        state.flow_iou.add(l, true_all[l], grounded[l]);
    }
    for l in 0..m {
        state.obs_auc.add(l, t_obs[l], b_obs[l]);
        state.occ_auc.add(l, t_occ[l], b_occ[l]);
        state.flow_auc.add(l, true_all[l], b_flow[l]);
    }
}

/// The pass over the cells, in blocks of [`L`] cells and a tail, compiled for wider
/// instruction sets too (`ceil`, `floor` and `sqrt` are single instructions; no fused
/// multiply-add is formed, so the results do not change).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw", "x86_64+avx2+fma", "x86_64+sse4.1"))]
fn pass<T: Occupancy>(cells: &Cells<'_, T>, n: usize, w: usize, sampler: &warp::Sampler<'_>, state: &mut State) {
    if n == 0 {
        return;
    }
    let blocks = n / L * L;
    let (mut at, wraps) = (Positions::first(w), L.div_ceil(w));
    for i0 in (0..blocks).step_by(L) {
        block(cells, i0, L, &at, sampler, state);
        at.advance(w as f32, wraps);
    }
    if blocks < n {
        block(cells, blocks, n - blocks, &at, sampler, state);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The waypoint's values from the modules' whole-grid functions, one metric at a time.
    fn reference(c: &Cells<'_, f32>, h: usize, w: usize) -> [f32; NUM_METRICS] {
        let clipped = |a: &[f32], b: &[f32]| -> Vec<f32> { a.iter().zip(b).map(|(&x, &y)| all_vehicles(x, y)).collect() };
        let warped = warp::flow_warp(c.t_origin, c.p_flow, h, w);
        let grounded: Vec<f32> = clipped(c.p_obs, c.p_occ).iter().zip(&warped).map(|(&g, &w)| g * w).collect();
        let true_all = clipped(c.t_obs, c.t_occ);
        let mut v = [0f32; NUM_METRICS];
        v[Metric::ObservedAuc.index()] = auc::pr_auc(c.t_obs, c.p_obs);
        v[Metric::OccludedAuc.index()] = auc::pr_auc(c.t_occ, c.p_occ);
        v[Metric::ObservedIou.index()] = iou::soft_iou(c.t_obs, c.p_obs);
        v[Metric::OccludedIou.index()] = iou::soft_iou(c.t_occ, c.p_occ);
        v[Metric::FlowEpe.index()] = epe::flow_epe(c.t_flow, c.p_flow);
        v[Metric::FlowWarpedOccupancyAuc.index()] = auc::pr_auc(&true_all, &grounded);
        v[Metric::FlowWarpedOccupancyIou.index()] = iou::soft_iou(&true_all, &grounded);
        v
    }

    #[derive(Clone)]
    struct Grids {
        p_obs: Vec<f32>,
        p_occ: Vec<f32>,
        p_flow: Vec<f32>,
        t_obs: Vec<u8>,
        t_occ: Vec<u8>,
        t_origin: Vec<u8>,
        t_flow: Vec<f32>,
    }

    /// Random grids with the awkward values: probabilities 0, 1 and -0.0, sparse truth, still
    /// and moving true flow, predicted flow pointing outside the grid.
    fn grids(n: usize, seed: u32) -> Grids {
        let mut next = crate::metrics::test_uniform(seed);
        let mut prob = |i: usize| match i % 17 {
            0 => 0.0,
            5 => 1.0,
            9 => -0.0,
            _ => next().powi(2),
        };
        let p_obs: Vec<f32> = (0..n).map(&mut prob).collect();
        let p_occ: Vec<f32> = (0..n).map(&mut prob).collect();
        let p_flow: Vec<f32> = (0..2 * n).map(|_| (next() - 0.5) * 12.0).collect();
        let t_obs: Vec<u8> = (0..n).map(|_| u8::from(next() < 0.2)).collect();
        let t_occ: Vec<u8> = (0..n).map(|_| u8::from(next() < 0.1)).collect();
        let t_origin: Vec<u8> = (0..n).map(|_| u8::from(next() < 0.3)).collect();
        let t_flow: Vec<f32> = (0..2 * n).map(|_| if next() < 0.6 { 0.0 } else { (next() - 0.5) * 8.0 }).collect();
        Grids { p_obs, p_occ, p_flow, t_obs, t_occ, t_origin, t_flow }
    }

    impl Grids {
        /// The grids as one waypoint's cells, truth as u8.
        fn cells(&self) -> Cells<'_, u8> {
            Cells {
                p_obs: &self.p_obs,
                p_occ: &self.p_occ,
                p_flow: &self.p_flow,
                t_obs: &self.t_obs,
                t_occ: &self.t_occ,
                t_origin: &self.t_origin,
                t_flow: &self.t_flow,
            }
        }
    }

    fn as_f32(v: &[u8]) -> Vec<f32> {
        v.iter().map(|&b| f32::from(b)).collect()
    }

    const ALL: Counted = Counted { observed: true, occluded: true, flow: true };

    #[test]
    fn one_pass_equals_the_modules_bit_for_bit() {
        // Rows that are and are not multiples of the 8 lanes, narrower than a block, a tail.
        for (h, w) in [(256, 256), (9, 13), (5, 16), (3, 7), (2, 3), (1, 1), (4, 4), (11, 8), (0, 5), (3, 0)] {
            let g = grids(h * w, (h * 131 + w) as u32);
            let (t_obs, t_occ, t_origin) = (as_f32(&g.t_obs), as_f32(&g.t_occ), as_f32(&g.t_origin));
            let f32_cells = Cells {
                p_obs: &g.p_obs,
                p_occ: &g.p_occ,
                p_flow: &g.p_flow,
                t_obs: &t_obs,
                t_occ: &t_occ,
                t_origin: &t_origin,
                t_flow: &g.t_flow,
            };
            let want = reference(&f32_cells, h, w);
            let mut padded = vec![];
            let got_f32 = score(&f32_cells, h, w, ALL, &mut padded).unwrap();
            let got_u8 = score(&g.cells(), h, w, ALL, &mut padded).unwrap();
            for m in Metric::ALL {
                let i = m.index();
                assert_eq!(got_f32[i].map(f32::to_bits), Some(want[i].to_bits()), "{h}x{w} f32 truth, {}", m.name());
                assert_eq!(got_u8[i].map(f32::to_bits), Some(want[i].to_bits()), "{h}x{w} u8 truth, {}", m.name());
            }
        }
    }

    #[test]
    fn only_counted_metrics_have_values() {
        let g = grids(6 * 10, 3);
        let counted = Counted { observed: false, occluded: true, flow: false };
        let got = score(&g.cells(), 6, 10, counted, &mut vec![]).unwrap();
        for m in Metric::ALL {
            assert_eq!(got[m.index()].is_some(), m.rule() == super::super::Inclusion::Occluded, "{}", m.name());
        }
    }

    #[test]
    fn every_bad_value_is_caught_in_every_lane() {
        let (h, w) = (3, 7);
        let n = h * w;
        let g = grids(n, 11);
        for i in 0..n {
            for case in 0..8 {
                let mut b = g.clone();
                match case {
                    0 => b.p_obs[i] = 1.5,
                    1 => b.p_occ[i] = f32::NAN,
                    2 => b.p_flow[2 * i + 1] = f32::INFINITY,
                    3 => b.t_flow[2 * i] = f32::NAN,
                    4 => b.t_obs[i] = 2,
                    5 => b.t_occ[i] = 255,
                    6 => b.t_origin[i] = 7,
                    _ => b.p_obs[i] = -1e-30,
                }
                assert!(score(&b.cells(), h, w, ALL, &mut vec![]).is_none(), "cell {i}, case {case}");
            }
        }
    }
}
