//! The AVX-512 kernel set: [`Simd`] on 16-lane zmm vectors with `k`-register masks (free: the
//! last vector of a row is always a masked load or store), register tiles of up to 24 of the 32
//! zmm registers (8 x 48, 8 x 32, 6 x 64 outputs), and the `#[target_feature]` entry points.
//!
//! The kernels are the generic ones of [`super::simd`]; the operations below are the intrinsics
//! the AVX-512 kernels were first written with, in the same order, so the instructions are the
//! same.

use super::simd::{self, Simd, Tile};
use super::{IsaKernels, Seg};
use std::arch::x86_64::*;

/// The AVX-512 F instruction set (a marker: the kernels run only after detection).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx512;

/// Whether this CPU runs the set.
pub(crate) fn detected() -> bool {
    std::is_x86_feature_detected!("avx512f")
}

impl Simd for Avx512 {
    type V = __m512;
    type Mask = __mmask16;
    type MaskData = u16;
    type Cmp = __mmask16;
    const LANES: usize = 16;
    const FREE_MASKS: bool = true;

    #[inline(always)]
    fn tail(valid: usize) -> u16 {
        debug_assert!((1..=16).contains(&valid));
        if valid >= 16 {
            0xFFFF
        } else {
            (1u16 << valid) - 1
        }
    }
    #[inline(always)]
    fn full() -> u16 {
        0xFFFF
    }
    #[inline(always)]
    unsafe fn mask_of(m: u16) -> __mmask16 {
        m
    }
    #[inline(always)]
    unsafe fn zero() -> __m512 {
        _mm512_setzero_ps()
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> __m512 {
        _mm512_set1_ps(x)
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> __m512 {
        _mm512_loadu_ps(p)
    }
    #[inline(always)]
    unsafe fn load_masked(m: __mmask16, p: *const f32) -> __m512 {
        _mm512_maskz_loadu_ps(m, p)
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: __m512) {
        _mm512_storeu_ps(p, v)
    }
    #[inline(always)]
    unsafe fn store_masked(m: __mmask16, p: *mut f32, v: __m512) {
        _mm512_mask_storeu_ps(p, m, v)
    }
    #[inline(always)]
    unsafe fn fmadd(a: __m512, b: __m512, c: __m512) -> __m512 {
        _mm512_fmadd_ps(a, b, c)
    }
    #[inline(always)]
    unsafe fn add(a: __m512, b: __m512) -> __m512 {
        _mm512_add_ps(a, b)
    }
    #[inline(always)]
    unsafe fn sub(a: __m512, b: __m512) -> __m512 {
        _mm512_sub_ps(a, b)
    }
    #[inline(always)]
    unsafe fn mul(a: __m512, b: __m512) -> __m512 {
        _mm512_mul_ps(a, b)
    }
    #[inline(always)]
    unsafe fn min(a: __m512, b: __m512) -> __m512 {
        _mm512_min_ps(a, b)
    }
    #[inline(always)]
    unsafe fn max(a: __m512, b: __m512) -> __m512 {
        _mm512_max_ps(a, b)
    }
    #[inline(always)]
    unsafe fn lt(a: __m512, b: __m512) -> __mmask16 {
        _mm512_cmp_ps_mask::<_CMP_LT_OQ>(a, b)
    }
    #[inline(always)]
    unsafe fn gt(a: __m512, b: __m512) -> __mmask16 {
        _mm512_cmp_ps_mask::<_CMP_GT_OQ>(a, b)
    }
    #[inline(always)]
    unsafe fn zero_where(c: __mmask16, v: __m512) -> __m512 {
        _mm512_maskz_mov_ps(!c, v)
    }
    #[inline(always)]
    unsafe fn select(c: __mmask16, if_false: __m512, if_true: __m512) -> __m512 {
        _mm512_mask_blend_ps(c, if_false, if_true)
    }
    #[inline(always)]
    unsafe fn pow2_from_magic(t: __m512, magic: __m512) -> __m512 {
        let n_int = _mm512_sub_epi32(_mm512_castps_si512(t), _mm512_castps_si512(magic));
        _mm512_castsi512_ps(_mm512_slli_epi32::<23>(_mm512_add_epi32(n_int, _mm512_set1_epi32(127))))
    }
    #[inline(always)]
    unsafe fn reduce_add(v: __m512) -> f32 {
        _mm512_reduce_add_ps(v)
    }
    #[inline(always)]
    unsafe fn reduce_max(v: __m512) -> f32 {
        _mm512_reduce_max_ps(v)
    }
}

impl IsaKernels for Avx512 {
    const BALANCED_TILES: bool = false;

    /// Columns per panel (a multiple of 16) for an output `n` columns wide: one panel when `n`
    /// fits four vectors, else panels of 48 or 64 columns, whichever leaves no ragged tail (64 when
    /// neither does).
    fn panel_width(n: usize) -> usize {
        let v = n.div_ceil(16);
        if v <= 4 {
            16 * v
        } else if n.is_multiple_of(64) {
            64
        } else if n.is_multiple_of(48) {
            48
        } else {
            64
        }
    }

    /// Rows of the register tile for a panel of `nv` vectors (`MR * NV <= 24` accumulators).
    fn tile_rows(nv: usize) -> usize {
        match nv {
            1 | 2 => 8,
            3 => 8,
            _ => 6,
        }
    }

    /// One register tile of `mr x 16*nv` outputs (`mr <= tile_rows(nv)`, `nv <= 4`); the last
    /// vector of each row is masked (free on AVX-512), so `_tail` is not needed.
    ///
    /// # Safety
    /// AVX-512 F is present; the accesses of [`simd::tile`] are inside their buffers.
    unsafe fn tile(mr: usize, nv: usize, _tail: bool, segs: &[Seg], t: &Tile<u16>) {
        macro_rules! by_mr {
            ($nv:literal) => {
                match mr {
                    1 => ukr::<1, $nv>(segs, t),
                    2 => ukr::<2, $nv>(segs, t),
                    3 => ukr::<3, $nv>(segs, t),
                    4 => ukr::<4, $nv>(segs, t),
                    5 => ukr::<5, $nv>(segs, t),
                    6 => ukr::<6, $nv>(segs, t),
                    7 => ukr::<7, $nv>(segs, t),
                    8 => ukr::<8, $nv>(segs, t),
                    _ => unreachable!("tile rows {mr}"),
                }
            };
        }
        match nv {
            1 => by_mr!(1),
            2 => by_mr!(2),
            3 => by_mr!(3),
            4 => by_mr!(4),
            _ => unreachable!("tile vectors {nv}"),
        }
    }

    /// [`simd::narrow_row`] for `co` (1 to 4) output channels.
    ///
    /// # Safety
    /// AVX-512 F is present; as [`simd::narrow_row`].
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
    /// AVX-512 F is present; as [`simd::softmax_rows`].
    unsafe fn softmax_rows(x: &mut [f32], n: usize, bias: Option<&[f32]>, mask: Option<&[f32]>) {
        softmax(x, n, bias, mask)
    }
}

#[target_feature(enable = "avx512f")]
unsafe fn ukr<const MR: usize, const NV: usize>(segs: &[Seg], t: &Tile<u16>) {
    simd::tile::<Avx512, MR, NV, true>(segs, t)
}

#[target_feature(enable = "avx512f")]
unsafe fn softmax(x: &mut [f32], n: usize, bias: Option<&[f32]>, mask: Option<&[f32]>) {
    simd::softmax_rows::<Avx512>(x, n, bias, mask)
}

#[target_feature(enable = "avx512f")]
unsafe fn narrow<const CO: usize>(rows: [*const f32; 3], wci: (usize, usize), wo: &[f32], bias: &[f32], out: &mut [f32]) {
    simd::narrow_row::<Avx512, CO>(rows, wci, wo, bias, out)
}

/// [`simd::elu`] on 16 values (for the test that it is the scalar ELU).
///
/// # Safety
/// AVX-512 F is present.
#[cfg(test)]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn elu16(x: &[f32; 16]) -> [f32; 16] {
    let mut out = [0f32; 16];
    Avx512::store(out.as_mut_ptr(), simd::elu::<Avx512>(Avx512::load(x.as_ptr())));
    out
}
