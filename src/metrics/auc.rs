//! Precision-recall AUC exactly as Keras 2.12 computes it for
//! `tf.keras.metrics.AUC(num_thresholds=100, curve='PR', summation_method='interpolation')`,
//! the metric Waymo's `_compute_occupancy_auc` creates fresh for every waypoint.
//!
//! Keras takes its "evenly spaced thresholds" fast path: every prediction falls into one of 100
//! buckets, true/false positives per threshold are reverse cumulative sums of the bucket counts,
//! and the area under the PR curve is summed with the interpolation of Davis & Goadrich (2006)
//! between neighbouring thresholds. All of it runs in f32, as Keras does; the counts are small
//! integers and therefore exact in f32 (below 2^24 cells).

/// Keras' `num_thresholds`.
pub const NUM_THRESHOLDS: usize = 100;

/// Bucket counts of positive and negative cells: the state of one Keras AUC metric.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PrHistogram {
    positives: [u32; NUM_THRESHOLDS],
    negatives: [u32; NUM_THRESHOLDS],
}

impl Default for PrHistogram {
    fn default() -> Self {
        PrHistogram { positives: [0; NUM_THRESHOLDS], negatives: [0; NUM_THRESHOLDS] }
    }
}

/// The bucket of a probability: `max(ceil(p * 99) - 1, 0)` in f32 after clipping `p` to
/// [0, 1], so p = 0 lands in bucket 0 and p = 1 in bucket 98 (bucket 99 stays empty).
#[inline]
pub fn bucket(p: f32) -> usize {
    bucket_index(p) as usize
}

/// [`bucket`] as a `u32`, in operations that vectorise.
#[inline(always)]
pub(crate) fn bucket_index(p: f32) -> u32 {
    let p = p.clamp(0.0, 1.0);
    // A whole number in 0..=98, never NaN or infinite (a NaN lands in 0: `max` ignores it).
    let b = ((p * (NUM_THRESHOLDS - 1) as f32).ceil() - 1.0).max(0.0);
    // SAFETY: `b` is a whole number in 0..=98, so the conversion is exact; unchecked (and to a
    // signed integer, which every x86 vector unit converts to), it is one instruction and a
    // block of cells vectorises.
    unsafe { b.to_int_unchecked::<i32>() as u32 }
}

/// Eight interleaved histograms of one AUC (one per lane of a block of 8 cells, summed at the
/// end), so that runs of cells in one bucket (most cells of a sparse grid are negatives in one
/// bucket) do not wait on each other's increments.
pub(crate) struct LaneHistograms {
    /// `[lane][negative 0 / positive 1][bucket]`
    counts: [[[u32; NUM_THRESHOLDS]; 2]; 8],
}

impl LaneHistograms {
    pub(crate) fn new() -> Self {
        LaneHistograms { counts: [[[0; NUM_THRESHOLDS]; 2]; 8] }
    }

    /// Count one cell of lane `lane` (0..8): the label is `truth != 0`, as Keras casts `y_true`
    /// to bool.
    #[inline(always)]
    pub(crate) fn add(&mut self, lane: usize, truth: f32, bucket: u32) {
        self.counts[lane][(truth != 0.0) as usize][bucket as usize] += 1;
    }

    /// The lanes summed into one histogram.
    pub(crate) fn total(&self) -> PrHistogram {
        let mut h = PrHistogram::default();
        for [negatives, positives] in &self.counts {
            for (total, n) in h.negatives.iter_mut().zip(negatives) {
                *total += n;
            }
            for (total, p) in h.positives.iter_mut().zip(positives) {
                *total += p;
            }
        }
        h
    }
}

impl PrHistogram {
    /// Count one cell. The label is `truth != 0`, as Keras casts `y_true` to bool.
    pub fn add(&mut self, truth: f32, pred: f32) {
        let b = bucket(pred);
        if truth != 0.0 {
            self.positives[b] += 1;
        } else {
            self.negatives[b] += 1;
        }
    }

    /// Count every cell of two equally long slices (as [`PrHistogram::add`] on each).
    pub fn add_all(&mut self, truth: &[f32], pred: &[f32]) {
        debug_assert_eq!(truth.len(), pred.len());
        count_cells(self, truth, pred);
    }

    /// Keras' `interpolate_pr_auc` over the accumulated counts.
    pub fn auc(&self) -> f32 {
        // tp[i], fp[i]: cells predicted at or above threshold i (reverse cumulative sums).
        let mut tp = [0f32; NUM_THRESHOLDS];
        let mut fp = [0f32; NUM_THRESHOLDS];
        let (mut acc_tp, mut acc_fp) = (0u32, 0u32);
        for i in (0..NUM_THRESHOLDS).rev() {
            acc_tp += self.positives[i];
            acc_fp += self.negatives[i];
            tp[i] = acc_tp as f32;
            fp[i] = acc_fp as f32;
        }
        let total_true = acc_tp as f32;
        let divide_no_nan = |x: f32, y: f32| if y == 0.0 { 0.0 } else { x / y };
        let mut sum = 0f32;
        for i in 0..NUM_THRESHOLDS - 1 {
            let dtp = tp[i] - tp[i + 1];
            let p0 = tp[i] + fp[i];
            let p1 = tp[i + 1] + fp[i + 1];
            let slope = divide_no_nan(dtp, (p0 - p1).max(0.0));
            let intercept = tp[i + 1] - slope * p1;
            let ratio = if p0 > 0.0 && p1 > 0.0 { divide_no_nan(p0, p1.max(0.0)) } else { 1.0 };
            let fn1 = total_true - tp[i + 1];
            sum += divide_no_nan(slope * (dtp + intercept * ratio.ln()), (tp[i + 1] + fn1).max(0.0));
        }
        sum
    }
}

/// The counting loop of [`PrHistogram::add_all`], also compiled for wider instruction sets
/// (`ceil` is one instruction with SSE4.1). Cells go in blocks of 8 whose buckets are computed
/// side by side (so they vectorise), into [`LaneHistograms`].
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1"))]
fn count_cells(total: &mut PrHistogram, truth: &[f32], pred: &[f32]) {
    let mut h = LaneHistograms::new();
    let (t8, p8) = (truth.chunks_exact(8), pred.chunks_exact(8));
    let (t_rest, p_rest) = (t8.remainder(), p8.remainder());
    for (t, p) in t8.zip(p8) {
        let b: [u32; 8] = std::array::from_fn(|lane| bucket_index(p[lane]));
        for lane in 0..8 {
            h.add(lane, t[lane], b[lane]);
        }
    }
    for (lane, (&t, &p)) in t_rest.iter().zip(p_rest).enumerate() {
        h.add(lane, t, bucket_index(p));
    }
    let h = h.total();
    for (t, c) in total.positives.iter_mut().zip(&h.positives).chain(total.negatives.iter_mut().zip(&h.negatives)) {
        *t += c;
    }
}

/// The PR-AUC of one grid: `truth != 0` are the positives, `pred` are probabilities.
pub fn pr_auc(truth: &[f32], pred: &[f32]) -> f32 {
    let mut h = PrHistogram::default();
    h.add_all(truth, pred);
    h.auc()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_match_keras() {
        assert_eq!(bucket(0.0), 0);
        assert_eq!(bucket(1.0 / 99.0), 0);
        assert_eq!(bucket(0.5), 49);
        assert_eq!(bucket(1.0), 98);
        assert_eq!(bucket(2.0), 98);
        assert_eq!(bucket(-1.0), 0);
        assert_eq!(bucket(f32::NAN), 0);
        assert_eq!(bucket(f32::INFINITY), 98);
    }

    #[test]
    fn add_all_counts_as_add() {
        let mut next = crate::metrics::test_uniform(7);
        for n in [0, 1, 3, 4, 5, 1001] {
            let truth: Vec<f32> = (0..n).map(|_| (next() < 0.3) as u8 as f32).collect();
            let pred: Vec<f32> = (0..n)
                .map(|i| match i % 11 {
                    0 => 0.25,
                    3 => f32::NAN,
                    7 => [0.0, 1.0, -0.0, 1.0 / 99.0, 2.0 / 99.0, f32::INFINITY][i % 6],
                    _ => next() * 1.2 - 0.1,
                })
                .collect();
            let (mut one, mut all) = (PrHistogram::default(), PrHistogram::default());
            for (&t, &p) in truth.iter().zip(&pred) {
                one.add(t, p);
            }
            all.add_all(&truth, &pred);
            assert_eq!(one, all, "n = {n}");
        }
    }

    #[test]
    fn perfect_and_constant_predictions() {
        let truth = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        assert!((pr_auc(&truth, &truth) - 1.0).abs() < 1e-6);
        // A constant prediction scores the prevalence, not 0.
        let zeros = [0.0; 8];
        assert!((pr_auc(&truth, &zeros) - 0.25).abs() < 1e-6);
        // No positives: 0.
        assert_eq!(pr_auc(&zeros, &truth), 0.0);
    }
}
