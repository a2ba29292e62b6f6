//! How far one set of values is from a reference: the statistics every comparison in the engine
//! uses (the step-by-step comparison of two backends, the GPU's cooperative-matrix self-check)
//! and the test support's comparisons of files and op cases build on.

/// `(relative L2 ||a-b|| / ||b||, max |a-b|, flat index of the worst element)` with `b` the
/// reference; 0 when both are zero, infinite for any NaN or a non-zero `a` against a zero `b`.
pub fn error_stats(a: &[f32], reference: &[f32]) -> (f64, f64, usize) {
    let (mut num, mut den, mut max_abs, mut worst) = (0f64, 0f64, 0f64, 0usize);
    for (i, (&x, &y)) in a.iter().zip(reference).enumerate() {
        let d = (x as f64 - y as f64).abs();
        if d.is_nan() {
            return (f64::INFINITY, f64::INFINITY, i);
        }
        num += d * d;
        den += (y as f64) * (y as f64);
        if d > max_abs {
            max_abs = d;
            worst = i;
        }
    }
    let rel_l2 = if num == 0.0 {
        0.0
    } else if den > 0.0 {
        (num / den).sqrt()
    } else {
        f64::INFINITY
    };
    (rel_l2, max_abs, worst)
}
