//! Soft IoU as Waymo's `_compute_occupancy_soft_iou`: `I / (mean(p) + mean(t) - I)` with
//! `I = mean(p * t)`, and 0 where the divisor is 0 (`tf.math.divide_no_nan`).

/// Soft IoU of one grid (any length; both slices equally long).
///
/// The means are f32 means as TensorFlow's `reduce_mean` returns them. TF sums f32 with a tree
/// reduction whose result is within rounding of the exact sum; summing in f64 and rounding once
/// to f32 gives that exact sum (a plain f32 running sum of 65,536 cells would drift by ~1e-5).
pub fn soft_iou(truth: &[f32], pred: &[f32]) -> f32 {
    debug_assert_eq!(truth.len(), pred.len());
    sums(truth, pred).value(truth.len())
}

/// The three f64 sums of a soft IoU, `sum(p * t)`, `sum(t)`, `sum(p)`. Each is kept in 8 lanes
/// (cell `i` goes to lane `i % 8`) that are added pairwise at the end, like TF's own tree
/// reduction: eight independent chains of additions that vectorise, instead of one chain whose
/// latency bounds the loop. An f64 sum of f32 terms carries 29 more bits than the f32 result,
/// so the order of the additions does not show in it (see the tests).
#[derive(Clone, Copy, Debug)]
pub(crate) struct IouLanes {
    intersection: [f64; 8],
    truth: [f64; 8],
    pred: [f64; 8],
}

impl IouLanes {
    pub(crate) fn new() -> Self {
        // -0.0, the identity of addition: a sum of -0.0 terms stays -0.0, as in f32.
        IouLanes { intersection: [-0.0; 8], truth: [-0.0; 8], pred: [-0.0; 8] }
    }

    /// Add cell `i`'s terms to lane `i % 8`.
    #[inline(always)]
    pub(crate) fn add(&mut self, lane: usize, truth: f32, pred: f32) {
        self.intersection[lane] += f64::from(pred * truth);
        self.truth[lane] += f64::from(truth);
        self.pred[lane] += f64::from(pred);
    }

    /// `I / (mean(p) + mean(t) - I)` with `I = mean(p * t)` over `n` cells, 0 where the divisor
    /// is 0 (`tf.math.divide_no_nan`).
    pub(crate) fn value(&self, n: usize) -> f32 {
        if n == 0 {
            return 0.0;
        }
        let mean = |lanes: &[f64; 8]| pairwise(lanes) as f32 / n as f32;
        let (intersection, true_mean, pred_mean) = (mean(&self.intersection), mean(&self.truth), mean(&self.pred));
        let union = pred_mean + true_mean - intersection;
        if union == 0.0 {
            0.0
        } else {
            intersection / union
        }
    }
}

/// Eight lanes added pairwise.
pub(crate) fn pairwise(acc: &[f64; 8]) -> f64 {
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
}

/// The sums of [`soft_iou`], in blocks of 8 cells (so that they vectorise).
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2+fma", "x86_64+sse4.1"))]
fn sums(truth: &[f32], pred: &[f32]) -> IouLanes {
    let mut s = IouLanes::new();
    let (t8, p8) = (truth.chunks_exact(8), pred.chunks_exact(8));
    let (t_rest, p_rest) = (t8.remainder(), p8.remainder());
    for (t, p) in t8.zip(p8) {
        for l in 0..8 {
            s.add(l, t[l], p[l]);
        }
    }
    for (l, (&t, &p)) in t_rest.iter().zip(p_rest).enumerate() {
        s.add(l, t, p);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The three means as three separate f64 sums (the formulation the one-pass loop keeps).
    fn mean_f32(values: impl Iterator<Item = f32>, n: usize) -> f32 {
        let sum: f64 = values.map(f64::from).sum();
        sum as f32 / n as f32
    }

    fn three_pass(truth: &[f32], pred: &[f32]) -> f32 {
        let n = truth.len();
        let intersection = mean_f32(truth.iter().zip(pred).map(|(&t, &p)| p * t), n);
        let union = mean_f32(pred.iter().copied(), n) + mean_f32(truth.iter().copied(), n) - intersection;
        if union == 0.0 {
            0.0
        } else {
            intersection / union
        }
    }

    #[test]
    fn one_pass_equals_three_sums() {
        let mut next = crate::metrics::test_uniform(99);
        for n in [1, 2, 7, 4096, 65536] {
            let truth: Vec<f32> = (0..n).map(|_| (next() < 0.05) as u8 as f32).collect();
            let pred: Vec<f32> = (0..n).map(|_| next().powi(3)).collect();
            assert_eq!(soft_iou(&truth, &pred).to_bits(), three_pass(&truth, &pred).to_bits(), "n = {n}");
        }
        let zeros = vec![-0.0f32; 16];
        assert_eq!(soft_iou(&zeros, &zeros).to_bits(), three_pass(&zeros, &zeros).to_bits());
        assert_eq!(soft_iou(&[1.0, 0.0], &[0.5, 0.25]), 0.4);
    }
}
