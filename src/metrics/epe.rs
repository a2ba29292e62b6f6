//! Flow end-point error as Waymo's `_compute_flow_epe`: the mean of `||true - pred||_2` over
//! the cells whose *true* flow is non-zero (dx != 0 or dy != 0), 0 when there are none.
//! Occupied cells of agents that did not move therefore do not count.

/// EPE of one grid; both slices hold interleaved (dx, dy) pairs.
pub fn flow_epe(true_flow: &[f32], pred_flow: &[f32]) -> f32 {
    debug_assert_eq!(true_flow.len(), pred_flow.len());
    let (mut sum, mut count) = (0f64, 0u64);
    for (t, p) in true_flow.chunks_exact(2).zip(pred_flow.chunks_exact(2)) {
        if t[0] != 0.0 || t[1] != 0.0 {
            let (dx, dy) = (t[0] - p[0], t[1] - p[1]);
            sum += f64::from((dx * dx + dy * dy).sqrt());
            count += 1;
        }
    }
    // TF sums both in f32 (tree reduction, see iou::soft_iou) and divides with divide_no_nan.
    if count == 0 {
        0.0
    } else {
        sum as f32 / count as f32
    }
}
