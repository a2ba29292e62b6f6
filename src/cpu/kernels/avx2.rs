//! The AVX2 + FMA kernel set: [`Simd`] on 8-lane ymm vectors, register tiles sized for the 16
//! ymm registers (at most 12 accumulators, the `B` vectors of one step and a broadcast: 8 x 8,
//! 6 x 16, 4 x 24 outputs), and the `#[target_feature]` entry points. Masked loads and stores
//! (`vmaskmovps`) cost more than plain ones here (a masked store is microcoded on AMD Zen), so
//! the kernels use them only on a row's partial last vector. On Zen 2 / Zen 3 both FMA pipes are
//! 256 bits wide: this is the full width of those cores, not a fallback.

use super::simd::{self, Simd, Tile};
use super::{IsaKernels, Seg};
use std::arch::x86_64::*;

/// The AVX2 + FMA instruction sets (a marker: the kernels run only after detection).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2;

/// Whether this CPU runs the set.
pub(crate) fn detected() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

impl Simd for Avx2 {
    type V = __m256;
    type Mask = __m256i;
    type MaskData = [i32; 8];
    type Cmp = __m256;
    const LANES: usize = 8;
    const FREE_MASKS: bool = false;

    #[inline(always)]
    fn tail(valid: usize) -> [i32; 8] {
        debug_assert!((1..=8).contains(&valid));
        std::array::from_fn(|l| if l < valid { -1 } else { 0 })
    }
    #[inline(always)]
    fn full() -> [i32; 8] {
        [-1; 8]
    }
    #[inline(always)]
    unsafe fn mask_of(m: [i32; 8]) -> __m256i {
        _mm256_loadu_si256(m.as_ptr().cast())
    }
    #[inline(always)]
    unsafe fn zero() -> __m256 {
        _mm256_setzero_ps()
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> __m256 {
        _mm256_set1_ps(x)
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> __m256 {
        _mm256_loadu_ps(p)
    }
    #[inline(always)]
    unsafe fn load_masked(m: __m256i, p: *const f32) -> __m256 {
        _mm256_maskload_ps(p, m)
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: __m256) {
        _mm256_storeu_ps(p, v)
    }
    #[inline(always)]
    unsafe fn store_masked(m: __m256i, p: *mut f32, v: __m256) {
        _mm256_maskstore_ps(p, m, v)
    }
    #[inline(always)]
    unsafe fn fmadd(a: __m256, b: __m256, c: __m256) -> __m256 {
        _mm256_fmadd_ps(a, b, c)
    }
    #[inline(always)]
    unsafe fn add(a: __m256, b: __m256) -> __m256 {
        _mm256_add_ps(a, b)
    }
    #[inline(always)]
    unsafe fn sub(a: __m256, b: __m256) -> __m256 {
        _mm256_sub_ps(a, b)
    }
    #[inline(always)]
    unsafe fn mul(a: __m256, b: __m256) -> __m256 {
        _mm256_mul_ps(a, b)
    }
    #[inline(always)]
    unsafe fn min(a: __m256, b: __m256) -> __m256 {
        _mm256_min_ps(a, b)
    }
    #[inline(always)]
    unsafe fn max(a: __m256, b: __m256) -> __m256 {
        _mm256_max_ps(a, b)
    }
    #[inline(always)]
    unsafe fn lt(a: __m256, b: __m256) -> __m256 {
        _mm256_cmp_ps::<_CMP_LT_OQ>(a, b)
    }
    #[inline(always)]
    unsafe fn gt(a: __m256, b: __m256) -> __m256 {
        _mm256_cmp_ps::<_CMP_GT_OQ>(a, b)
    }
    #[inline(always)]
    unsafe fn zero_where(c: __m256, v: __m256) -> __m256 {
        _mm256_andnot_ps(c, v)
    }
    #[inline(always)]
    unsafe fn select(c: __m256, if_false: __m256, if_true: __m256) -> __m256 {
        _mm256_blendv_ps(if_false, if_true, c)
    }
    #[inline(always)]
    unsafe fn pow2_from_magic(t: __m256, magic: __m256) -> __m256 {
        let n_int = _mm256_sub_epi32(_mm256_castps_si256(t), _mm256_castps_si256(magic));
        _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(n_int, _mm256_set1_epi32(127))))
    }
    #[inline(always)]
    unsafe fn reduce_add(v: __m256) -> f32 {
        let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        _mm_cvtss_f32(_mm_add_ss(s, _mm_shuffle_ps::<1>(s, s)))
    }
    #[inline(always)]
    unsafe fn reduce_max(v: __m256) -> f32 {
        let s = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let s = _mm_max_ps(s, _mm_movehl_ps(s, s));
        _mm_cvtss_f32(_mm_max_ss(s, _mm_shuffle_ps::<1>(s, s)))
    }
}

impl IsaKernels for Avx2 {
    const BALANCED_TILES: bool = true;

    /// Columns per panel (a multiple of 8) for an output `n` columns wide: one panel when `n` fits
    /// three vectors, else panels of 16 columns (6 x 16 tiles), or 24 (4 x 24) where that leaves no
    /// ragged tail and 16 does.
    fn panel_width(n: usize) -> usize {
        let v = n.div_ceil(8);
        if v <= 3 {
            8 * v
        } else if !n.is_multiple_of(16) && n.is_multiple_of(24) {
            24
        } else {
            16
        }
    }

    /// Rows of the register tile for a panel of `nv` vectors (`MR * NV <= 12` accumulators).
    fn tile_rows(nv: usize) -> usize {
        match nv {
            1 => 8,
            2 => 6,
            _ => 4,
        }
    }

    /// One register tile of `mr x 8*nv` outputs (`mr <= tile_rows(nv)`, `nv <= 3`); `tail`: the
    /// last vector of each row is partial (masked).
    ///
    /// # Safety
    /// AVX2 and FMA are present; the accesses of [`simd::tile`] are inside their buffers.
    unsafe fn tile(mr: usize, nv: usize, tail: bool, segs: &[Seg], t: &Tile<[i32; 8]>) {
        macro_rules! by_mr {
            ($nv:literal, $tail:literal, [$($mr:literal),*]) => {
                match mr {
                    $($mr => ukr::<$mr, $nv, $tail>(segs, t),)*
                    _ => unreachable!("tile rows {mr} of {} vectors", $nv),
                }
            };
        }
        match (nv, tail) {
            (1, false) => by_mr!(1, false, [1, 2, 3, 4, 5, 6, 7, 8]),
            (1, true) => by_mr!(1, true, [1, 2, 3, 4, 5, 6, 7, 8]),
            (2, false) => by_mr!(2, false, [1, 2, 3, 4, 5, 6]),
            (2, true) => by_mr!(2, true, [1, 2, 3, 4, 5, 6]),
            (3, false) => by_mr!(3, false, [1, 2, 3, 4]),
            (3, true) => by_mr!(3, true, [1, 2, 3, 4]),
            _ => unreachable!("tile vectors {nv}"),
        }
    }

    /// [`simd::narrow_row`] for `co` (1 to 4) output channels.
    ///
    /// # Safety
    /// AVX2 and FMA are present; as [`simd::narrow_row`].
    unsafe fn narrow_row(co: usize, rows: [*const f32; 3], wci: (usize, usize), wo: &[f32], bias: &[f32], out: &mut [f32]) {
        match co {
            1 => narrow::<1>(rows, wci, wo, bias, out),
            2 => narrow::<2>(rows, wci, wo, bias, out),
            3 => narrow::<3>(rows, wci, wo, bias, out),
            _ => narrow::<4>(rows, wci, wo, bias, out),
        }
    }

    /// [`simd::softmax_rows`].
    ///
    /// # Safety
    /// AVX2 and FMA are present; as [`simd::softmax_rows`].
    unsafe fn softmax_rows(x: &mut [f32], n: usize, bias: Option<&[f32]>, mask: Option<&[f32]>) {
        softmax(x, n, bias, mask)
    }
}

#[target_feature(enable = "avx2,fma")]
unsafe fn ukr<const MR: usize, const NV: usize, const TAIL: bool>(segs: &[Seg], t: &Tile<[i32; 8]>) {
    simd::tile::<Avx2, MR, NV, TAIL>(segs, t)
}

#[target_feature(enable = "avx2,fma")]
unsafe fn softmax(x: &mut [f32], n: usize, bias: Option<&[f32]>, mask: Option<&[f32]>) {
    simd::softmax_rows::<Avx2>(x, n, bias, mask)
}

#[target_feature(enable = "avx2,fma")]
unsafe fn narrow<const CO: usize>(rows: [*const f32; 3], wci: (usize, usize), wo: &[f32], bias: &[f32], out: &mut [f32]) {
    simd::narrow_row::<Avx2, CO>(rows, wci, wo, bias, out)
}

/// [`simd::elu`] on 8 values (for the test that it is the scalar ELU).
///
/// # Safety
/// AVX2 and FMA are present.
#[cfg(test)]
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn elu8(x: &[f32; 8]) -> [f32; 8] {
    let mut out = [0f32; 8];
    Avx2::store(out.as_mut_ptr(), simd::elu::<Avx2>(Avx2::load(x.as_ptr())));
    out
}
