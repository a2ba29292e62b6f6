//! Matrix products through the `gemm` crate (AVX2 / AVX-512 kernels).

pub use gemm::Parallelism;

/// The sizes of a product `c[m,n] = a[m,k] · b[k,n]`.
#[derive(Clone, Copy, Debug)]
pub struct Dims {
    pub m: usize,
    pub n: usize,
    pub k: usize,
}

/// A matrix operand: element `(r, c)` at `data[r*rs + c*cs]`. The slice must cover the strided
/// extent of the matrix.
#[derive(Clone, Copy, Debug)]
pub struct Mat<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl<'a> Mat<'a> {
    /// A row-major matrix with rows of `ld` elements.
    pub fn rows(data: &'a [f32], ld: usize) -> Mat<'a> {
        Mat { data, rs: ld, cs: 1 }
    }

    /// The transpose: the same elements with the strides swapped.
    pub fn t(self) -> Mat<'a> {
        Mat { data: self.data, rs: self.cs, cs: self.rs }
    }
}

/// The destination of a product, strided as [`Mat`].
#[derive(Debug)]
pub struct MatMut<'a> {
    pub data: &'a mut [f32],
    pub rs: usize,
    pub cs: usize,
}

impl<'a> MatMut<'a> {
    /// A row-major matrix with rows of `ld` elements.
    pub fn rows(data: &'a mut [f32], ld: usize) -> MatMut<'a> {
        MatMut { data, rs: ld, cs: 1 }
    }
}

/// `c = (accumulate ? c : 0) + a · b` with the sizes `dims`.
pub fn matmul(dims: Dims, a: Mat, b: Mat, c: MatMut, accumulate: bool, par: Parallelism) {
    let Dims { m, n, k } = dims;
    let (Mat { data: a, rs: a_rs, cs: a_cs }, Mat { data: b, rs: b_rs, cs: b_cs }) = (a, b);
    let MatMut { data: c, rs: c_rs, cs: c_cs } = c;
    if m == 0 || n == 0 {
        return;
    }
    let extent = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs + 1;
    assert!(c.len() >= extent(m, n, c_rs, c_cs), "matmul: dst too short");
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                for j in 0..n {
                    c[r * c_rs + j * c_cs] = 0.0;
                }
            }
        }
        return;
    }
    assert!(a.len() >= extent(m, k, a_rs, a_cs), "matmul: lhs too short");
    assert!(b.len() >= extent(k, n, b_rs, b_cs), "matmul: rhs too short");
    // SAFETY: the asserts above bound every strided access of the three matrices.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            c_cs as isize,
            c_rs as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            par,
        )
    }
}

/// Parallelism for one large product on all threads.
pub fn all_threads() -> Parallelism {
    Parallelism::Rayon(rayon::current_num_threads())
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn matches_naive_on_awkward_sizes() {
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        for &(m, n, k) in &[(1, 1, 1), (3, 5, 7), (37, 19, 65), (130, 2, 48)] {
            let a: Vec<f32> = (0..m * k).map(|_| rnd()).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rnd()).collect();
            let mut c = vec![1.0; m * n];
            matmul(Dims { m, n, k }, Mat::rows(&a, k), Mat::rows(&b, n), MatMut::rows(&mut c, n), true, Parallelism::None);
            for i in 0..m {
                for j in 0..n {
                    let e: f32 = 1.0 + (0..k).map(|t| a[i * k + t] * b[t * n + j]).sum::<f32>();
                    assert!((c[i * n + j] - e).abs() < 1e-4, "{m}x{n}x{k} at {i},{j}");
                }
            }
        }
    }
}
