//! Flow end-point error as Waymo's `_compute_flow_epe`: the mean of `||true - pred||_2` over
//! the cells whose *true* flow is non-zero (dx != 0 or dy != 0), 0 when there are none.
//! Occupied cells of agents that did not move therefore do not count.

/// EPE of one grid; both slices hold interleaved (dx, dy) pairs.
pub fn flow_epe(true_flow: &[f32], pred_flow: &[f32]) -> f32 {
    debug_assert_eq!(true_flow.len(), pred_flow.len());
    sum_moving(true_flow, pred_flow).value()
}

/// The f64 sum of the cells' errors and their number over the cells whose true flow is
/// non-zero, in 8 lanes (cell `i` in lane `i % 8`) added pairwise at the end (as
/// [`super::iou::IouLanes`]), branch-free: a still cell adds +0.0, which leaves a lane's sum
/// unchanged.
#[derive(Clone, Copy, Debug)]
pub(crate) struct EpeLanes {
    sum: [f64; 8],
    moving: [u32; 8],
}

impl EpeLanes {
    pub(crate) fn new() -> Self {
        EpeLanes { sum: [0.0; 8], moving: [0; 8] }
    }

    /// Add cell `i` (true and predicted `(dx, dy)`) to lane `i % 8`.
    #[inline(always)]
    pub(crate) fn add(&mut self, lane: usize, t: [f32; 2], p: [f32; 2]) {
        let moving = t[0] != 0.0 || t[1] != 0.0;
        let (dx, dy) = (t[0] - p[0], t[1] - p[1]);
        let e = (dx * dx + dy * dy).sqrt();
        self.sum[lane] += if moving { f64::from(e) } else { 0.0 };
        self.moving[lane] += u32::from(moving);
    }

    /// The mean error: TF sums both in f32 (tree reduction, see `iou::soft_iou`) and divides
    /// with `divide_no_nan`.
    pub(crate) fn value(&self) -> f32 {
        let count: u64 = self.moving.iter().map(|&c| u64::from(c)).sum();
        if count == 0 {
            0.0
        } else {
            super::iou::pairwise(&self.sum) as f32 / count as f32
        }
    }
}

/// The sums of [`flow_epe`], in blocks of 8 cells (so that they vectorise).
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1"))]
fn sum_moving(true_flow: &[f32], pred_flow: &[f32]) -> EpeLanes {
    let mut s = EpeLanes::new();
    let (t8, p8) = (true_flow.chunks_exact(16), pred_flow.chunks_exact(16));
    let (t_rest, p_rest) = (t8.remainder(), p8.remainder());
    for (t, p) in t8.zip(p8) {
        for l in 0..8 {
            s.add(l, [t[2 * l], t[2 * l + 1]], [p[2 * l], p[2 * l + 1]]);
        }
    }
    for (l, (t, p)) in t_rest.chunks_exact(2).zip(p_rest.chunks_exact(2)).enumerate() {
        s.add(l, [t[0], t[1]], [p[0], p[1]]);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition: one f64 sum over the moving cells in cell order.
    fn sequential(true_flow: &[f32], pred_flow: &[f32]) -> f32 {
        let (mut sum, mut count) = (0f64, 0u64);
        for (t, p) in true_flow.chunks_exact(2).zip(pred_flow.chunks_exact(2)) {
            if t[0] != 0.0 || t[1] != 0.0 {
                sum += f64::from(((t[0] - p[0]).powi(2) + (t[1] - p[1]).powi(2)).sqrt());
                count += 1;
            }
        }
        if count == 0 {
            0.0
        } else {
            sum as f32 / count as f32
        }
    }

    #[test]
    fn lanes_equal_the_sequential_sum() {
        let mut next = crate::metrics::test_uniform(7);
        for cells in [0, 1, 3, 8, 9, 1000, 65536] {
            // Mostly still cells, some moving ones with only dx or only dy, errors of all sizes.
            let truth: Vec<f32> = (0..2 * cells).map(|_| if next() < 0.7 { 0.0 } else { (next() - 0.5) * 20.0 }).collect();
            let pred: Vec<f32> = (0..2 * cells).map(|_| (next() - 0.5) * 20.0).collect();
            assert_eq!(flow_epe(&truth, &pred).to_bits(), sequential(&truth, &pred).to_bits(), "{cells} cells");
        }
        assert_eq!(flow_epe(&[0.0; 16], &[1.0; 16]), 0.0);
        assert_eq!(flow_epe(&[3.0, 0.0, 0.0, 0.0], &[0.0, 4.0, 9.0, 9.0]), 5.0);
    }
}
