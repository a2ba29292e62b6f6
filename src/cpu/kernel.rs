//! The CPU path's own AVX-512 matrix kernel: register-tiled products `C = A·B + bias` where each
//! row of `A` is a list of segments ([`Seg`]) read at fixed offsets from a row base. With one
//! segment it is a plain product (dense layers, TimeConv); with one segment per kernel row it is
//! an implicit-GEMM convolution that reads the image in place (no im2col, no padded copy):
//! horizontally adjacent taps of one kernel row are adjacent in an NHWC image, so a kernel row is
//! one contiguous run of `taps * Cin` values.
//!
//! The microkernel keeps an `MR x 16*NV` tile of `C` in registers (at most 24 of the 32 zmm
//! registers), broadcasts one value of `A` per row and step and reads `NV` vectors of `B` per
//! step. `B` is read in place, row-major with any row stride (the weights' own layout, or a
//! [`Packed`] copy aligned to cache lines). Columns past `n` are masked, never read or written.
//!
//! Where AVX-512 is missing ([`available`] is false) the callers use the `gemm` crate instead.

/// One contiguous run of the reduction axis: `A` values `row_base + a .. + k`, multiplied with
/// `B` rows `b .. b + k`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Seg {
    pub a: isize,
    pub b: usize,
    pub k: usize,
}

/// Whether this CPU runs the kernel (AVX-512 F).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Which matrix-product kernel the CPU path uses for each shape class on this machine, as
/// `(shape class, kernel)` (printed by `strajnet bench`; the measurements behind the choice are
/// in docs/cpu.md).
pub fn choices() -> Vec<(&'static str, String)> {
    let own = available();
    let pick = |yes: &str, no: &str| if own { yes.to_string() } else { no.to_string() };
    vec![
        (
            "dense, TimeConv (any K, N > 4)",
            pick("strajnet AVX-512 kernel, 8x48 / 6x64 register tiles, weights packed at load", "gemm crate"),
        ),
        (
            "3x3 and Up2+3x3 convs (N > 4)",
            pick("strajnet AVX-512 implicit GEMM, image read in place, bias+ELU fused", "gemm crate on a padded copy"),
        ),
        ("3x3 convs with N <= 4 (heads)", pick("strajnet AVX-512 dot-product kernel", "gemm crate, 9*N columns")),
        ("window / masked attention", pick("strajnet AVX-512 kernel per window or head", "gemm crate")),
        ("FG-MSA attention, grouped conv", "gemm crate".to_string()),
    ]
}

/// Columns per panel (a multiple of 16) for an output `n` columns wide: one panel when `n`
/// fits four vectors, else panels of 48 or 64 columns, whichever leaves no ragged tail (64 when
/// neither does).
pub fn panel_width(n: usize) -> usize {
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
pub fn tile_rows(nv: usize) -> usize {
    match nv {
        1 | 2 => 8,
        3 => 8,
        _ => 6,
    }
}

/// A weight matrix `[k, n]` copied once into a 64-byte aligned buffer with row stride
/// `ld` (`n` rounded up to 16, zero-padded), so that every vector load of `B` is one cache line.
#[derive(Debug)]
pub struct Packed {
    buf: Vec<f32>,
    off: usize,
    pub k: usize,
    pub ld: usize,
}

impl Packed {
    pub fn new(data: &[f32], k: usize, n: usize) -> Packed {
        assert_eq!(data.len(), k * n, "Packed: {k}x{n} from {} values", data.len());
        let ld = n.div_ceil(16) * 16;
        let mut buf = vec![0.0f32; k * ld + 16];
        let off = (16 - (buf.as_ptr() as usize / 4) % 16) % 16;
        for r in 0..k {
            buf[off + r * ld..off + r * ld + n].copy_from_slice(&data[r * n..(r + 1) * n]);
        }
        Packed { buf, off, k, ld }
    }

    pub fn data(&self) -> &[f32] {
        &self.buf[self.off..self.off + self.k * self.ld]
    }
}

/// What the kernel does to a tile before it stores it: `act(acc + bias) + residual`, where the
/// activation is ELU or none (others run after the kernel) and the residual has the output's
/// layout (row `i` read at the offset row `i` is written to).
#[derive(Clone, Copy, Debug, Default)]
pub struct Epilogue<'a> {
    pub bias: Option<&'a [f32]>,
    pub elu: bool,
    pub residual: Option<&'a [f32]>,
}

/// `C[i, 0..n] = epilogue(sum over segs of A[i, seg] · B[seg rows, 0..n])` for rows `i < m`,
/// where row `i` of `A` starts at `a[arow(i)]` and is written to `c[crow(i)..+n]` (row-major
/// `B` with row stride `ldb`). Runs of evenly spaced rows share a register tile; other rows run
/// in smaller tiles (correct, slower).
///
/// Bounds are checked here (once per row, not per element): every segment read of every row
/// lies in `a`, every `B` row in `b`, every output row in `c` (and the residual).
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    m: usize,
    n: usize,
    a: &[f32],
    arow: impl Fn(usize) -> usize,
    segs: &[Seg],
    b: &[f32],
    ldb: usize,
    epi: Epilogue,
    c: &mut [f32],
    crow: impl Fn(usize) -> usize,
) {
    // SAFETY: `c` is borrowed mutably for the call, so nothing else writes it.
    unsafe { gemm_raw(m, n, a, arow, segs, b, ldb, epi, c.as_mut_ptr(), c.len(), crow) }
}

/// [`gemm`] for one row block of a row-major `[rows, k] · [k, n]` product (`lda = k`).
#[allow(clippy::too_many_arguments)]
pub fn gemm_rows(
    m: usize,
    n: usize,
    a: &[f32],
    a0: usize,
    lda: usize,
    segs: &[Seg],
    b: &[f32],
    ldb: usize,
    epi: Epilogue,
    c: &mut [f32],
    crow: impl Fn(usize) -> usize,
) {
    gemm(m, n, a, |i| a0 + i * lda, segs, b, ldb, epi, c, crow)
}

/// An output buffer that concurrent tasks write at disjoint places (the phases of an Up2 conv
/// interleave their pixels).
#[derive(Clone, Copy)]
pub struct SharedOut {
    ptr: *mut f32,
    len: usize,
}

// SAFETY: only used through `gemm_shared`, whose callers write disjoint elements.
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

impl SharedOut {
    pub fn new(out: &mut [f32]) -> SharedOut {
        SharedOut { ptr: out.as_mut_ptr(), len: out.len() }
    }
}

/// [`gemm`] into a [`SharedOut`].
///
/// # Safety
/// No other thread may read or write the output rows `crow(i)..+n` during the call, and the
/// buffer `out` was made from must outlive it.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_shared(
    m: usize,
    n: usize,
    a: &[f32],
    arow: impl Fn(usize) -> usize,
    segs: &[Seg],
    b: &[f32],
    ldb: usize,
    epi: Epilogue,
    c: SharedOut,
    crow: impl Fn(usize) -> usize,
) {
    gemm_raw(m, n, a, arow, segs, b, ldb, epi, c.ptr, c.len, crow)
}

#[allow(clippy::too_many_arguments)]
unsafe fn gemm_raw(
    m: usize,
    n: usize,
    a: &[f32],
    arow: impl Fn(usize) -> usize,
    segs: &[Seg],
    b: &[f32],
    ldb: usize,
    epi: Epilogue,
    c: *mut f32,
    c_len: usize,
    crow: impl Fn(usize) -> usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(available(), "kernel::gemm needs AVX-512");
    for s in segs {
        assert!(s.k == 0 || (s.b + s.k - 1) * ldb + n <= b.len(), "kernel: B rows {s:?} out of bounds");
    }
    if let Some(bi) = epi.bias {
        assert!(bi.len() >= n);
    }
    let nr = panel_width(n);
    let (mut ar, mut cr) = ([0usize; 8], [0usize; 8]);
    for j0 in (0..n).step_by(nr) {
        let w = nr.min(n - j0);
        let nv = w.div_ceil(16);
        let mr_max = tile_rows(nv);
        let mask: u16 = if w.is_multiple_of(16) { 0xFFFF } else { (1u16 << (w % 16)) - 1 };
        let mut i0 = 0;
        while i0 < m {
            let mut mr = mr_max.min(m - i0);
            // A tile's rows of A must be evenly spaced; cut it where they are not.
            ar[0] = arow(i0);
            let lda = if mr > 1 { arow(i0 + 1).wrapping_sub(ar[0]) } else { 0 };
            for i in 1..mr {
                ar[i] = arow(i0 + i);
                if ar[i] != ar[0].wrapping_add(i.wrapping_mul(lda)) {
                    mr = i;
                    break;
                }
            }
            for i in 0..mr {
                cr[i] = crow(i0 + i) + j0;
                for s in segs {
                    let lo = ar[i] as isize + s.a;
                    assert!(lo >= 0 && lo as usize + s.k <= a.len(), "kernel: A segment {s:?} of row {} out of bounds", i0 + i);
                }
                assert!(cr[i] + w <= c_len, "kernel: output row out of bounds");
                if let Some(r) = epi.residual {
                    assert!(cr[i] + w <= r.len(), "kernel: residual row out of bounds");
                }
            }
            // SAFETY: the asserts above bound every access of A, B, bias, residual and C;
            // AVX-512 F is present (asserted).
            #[cfg(target_arch = "x86_64")]
            {
                let t = x86::Tile {
                    a: a.as_ptr().add(ar[0]),
                    lda,
                    b: b.as_ptr().add(j0),
                    ldb,
                    bias: epi.bias.map_or(std::ptr::null(), |x| x.as_ptr().add(j0)),
                    elu: epi.elu,
                    res: epi.residual.map_or(std::ptr::null(), |x| x.as_ptr()),
                    c,
                    crow: &cr[..mr],
                    mask,
                };
                x86::dispatch(mr, nv, segs, &t);
            }
            #[cfg(not(target_arch = "x86_64"))]
            unreachable!("{c:?}{mask}");
            i0 += mr;
        }
    }
}

/// Output row `r` of a 3x3 `same` conv with very few output channels (`co <= 4`, the 2-channel
/// heads) on `x [H,W,Cin]` with `W [9*Cin, co]`: see [`conv3x3_narrow_rows`].
#[allow(clippy::too_many_arguments)]
pub fn conv3x3_narrow_row(
    x: &[f32],
    h: usize,
    w: usize,
    ci: usize,
    wt: &[f32],
    bias: &[f32],
    co: usize,
    r: usize,
    out: &mut [f32],
) {
    assert!(x.len() >= h * w * ci && r < h);
    let row = |rr: usize| &x[rr * w * ci..(rr + 1) * w * ci];
    let rows = [(r > 0).then(|| row(r - 1)), Some(row(r)), (r + 1 < h).then(|| row(r + 1))];
    conv3x3_narrow_rows(rows, w, ci, wt, bias, co, out)
}

/// One output row of a 3x3 `same` conv with `co <= 4` output channels from its three input rows
/// `[W, Cin]` (above, at, below; `None` outside the image): each output is a dot product over
/// the 9 taps and `Cin`, vectorised over `Cin` (16 lanes) for 4 pixels at a time and reduced at
/// the end, so no lane is wasted on padding columns. `out` is the row `[W, co]`.
pub fn conv3x3_narrow_rows(rows: [Option<&[f32]>; 3], w: usize, ci: usize, wt: &[f32], bias: &[f32], co: usize, out: &mut [f32]) {
    assert!(available() && (1..=4).contains(&co), "kernel::conv3x3_narrow_rows: co {co}");
    assert!(rows[1].is_some() && rows.iter().flatten().all(|r| r.len() >= w * ci), "kernel::conv3x3_narrow_rows: rows");
    assert!(wt.len() >= 9 * ci * co && bias.len() >= co && out.len() >= w * co);
    // Weights per output channel, tap-major: wo[o][t*ci + c] = wt[(t*ci + c)*co + o].
    let mut wo = [0.0f32; 4 * 9 * 64];
    let mut wo_big = Vec::new();
    let wo: &mut [f32] = if co * 9 * ci <= wo.len() {
        &mut wo[..co * 9 * ci]
    } else {
        wo_big.resize(co * 9 * ci, 0.0);
        &mut wo_big
    };
    for o in 0..co {
        for e in 0..9 * ci {
            wo[o * 9 * ci + e] = wt[e * co + o];
        }
    }
    let ptrs = rows.map(|r| r.map_or(std::ptr::null(), |r| r.as_ptr()));
    // SAFETY: AVX-512 F is present; the kernel reads the given rows only, at columns 0..w, and
    // writes `out[..w*co]`.
    #[cfg(target_arch = "x86_64")]
    unsafe {
        match co {
            1 => x86::narrow_row::<1>(ptrs, w, ci, wo, bias, out),
            2 => x86::narrow_row::<2>(ptrs, w, ci, wo, bias, out),
            3 => x86::narrow_row::<3>(ptrs, w, ci, wo, bias, out),
            _ => x86::narrow_row::<4>(ptrs, w, ci, wo, bias, out),
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Seg;
    use std::arch::x86_64::*;

    /// [`super::conv3x3_narrow_row`] for `CO` output channels; `wo [CO][9*ci]`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::needless_range_loop)] // `ti` picks the row and the tap
    pub(super) unsafe fn narrow_row<const CO: usize>(
        rows: [*const f32; 3],
        w: usize,
        ci: usize,
        wo: &[f32],
        bias: &[f32],
        out: &mut [f32],
    ) {
        const P: usize = 4;
        let nb = ci.div_ceil(16);
        let tail: u16 = if ci.is_multiple_of(16) { 0xFFFF } else { (1u16 << (ci % 16)) - 1 };
        let wp = wo.as_ptr();
        // Kernel rows inside the image.
        let (ti_lo, ti_hi) = (usize::from(rows[0].is_null()), if rows[2].is_null() { 2 } else { 3 });
        let mut c = 0usize;
        while c < w {
            if c >= 1 && c + P < w {
                // P pixels whose 3 columns of taps are all inside the image: constant indices
                // only, so the P*CO accumulators stay in registers.
                let mut acc = [[_mm512_setzero_ps(); CO]; P];
                for ti in ti_lo..ti_hi {
                    let xrow = rows[ti].add((c - 1) * ci);
                    for tj in 0..3 {
                        let t = ti * 3 + tj;
                        for b in 0..nb {
                            let m = if b + 1 == nb { tail } else { 0xFFFF };
                            let mut wv = [_mm512_setzero_ps(); CO];
                            for (o, v) in wv.iter_mut().enumerate() {
                                *v = _mm512_maskz_loadu_ps(m, wp.add(o * 9 * ci + t * ci + 16 * b));
                            }
                            for (p, a) in acc.iter_mut().enumerate() {
                                let xv = _mm512_maskz_loadu_ps(m, xrow.add((p + tj) * ci + 16 * b));
                                for (ao, wv) in a.iter_mut().zip(&wv) {
                                    *ao = _mm512_fmadd_ps(xv, *wv, *ao);
                                }
                            }
                        }
                    }
                }
                for (p, a) in acc.iter().enumerate() {
                    for (o, v) in a.iter().enumerate() {
                        out[(c + p) * CO + o] = _mm512_reduce_add_ps(*v) + bias[o];
                    }
                }
                c += P;
                continue;
            }
            // A border pixel: the taps inside the image only.
            let mut acc = [_mm512_setzero_ps(); CO];
            for ti in ti_lo..ti_hi {
                for tj in 0..3 {
                    if c + tj < 1 || c + tj > w {
                        continue;
                    }
                    let t = ti * 3 + tj;
                    let xpix = rows[ti].add((c + tj - 1) * ci);
                    for b in 0..nb {
                        let m = if b + 1 == nb { tail } else { 0xFFFF };
                        let xv = _mm512_maskz_loadu_ps(m, xpix.add(16 * b));
                        for (o, a) in acc.iter_mut().enumerate() {
                            *a = _mm512_fmadd_ps(xv, _mm512_maskz_loadu_ps(m, wp.add(o * 9 * ci + t * ci + 16 * b)), *a);
                        }
                    }
                }
            }
            for (o, v) in acc.iter().enumerate() {
                out[c * CO + o] = _mm512_reduce_add_ps(*v) + bias[o];
            }
            c += 1;
        }
    }

    /// One register tile: `A` rows at `a + i*lda` (evenly spaced: the broadcasts then need one
    /// base register), output (and residual) rows at `c + crow[i]`, `B` and the bias already
    /// offset to the panel.
    pub(super) struct Tile<'t> {
        pub a: *const f32,
        pub lda: usize,
        pub b: *const f32,
        pub ldb: usize,
        pub bias: *const f32,
        pub elu: bool,
        pub res: *const f32,
        pub c: *mut f32,
        pub crow: &'t [usize],
        pub mask: u16,
    }

    pub(super) unsafe fn dispatch(mr: usize, nv: usize, segs: &[Seg], t: &Tile) {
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

    /// ELU with exactly the operations of the scalar [`crate::cpu::act::elu`] (the same exp
    /// reduction and polynomial, no fused multiply-adds), so the results are bitwise equal.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(super) unsafe fn elu(x: __m512) -> __m512 {
        let c = |v: f32| _mm512_set1_ps(v);
        let tiny = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, c(-87.3));
        let xc = _mm512_max_ps(_mm512_min_ps(x, c(88.7)), c(-87.3));
        let magic = c(12_582_912.0);
        let t = _mm512_add_ps(_mm512_mul_ps(xc, c(std::f32::consts::LOG2_E)), magic);
        let n = _mm512_sub_ps(t, magic);
        let n_int = _mm512_sub_epi32(_mm512_castps_si512(t), _mm512_castps_si512(magic));
        let r = _mm512_sub_ps(_mm512_sub_ps(xc, _mm512_mul_ps(n, c(0.693_145_75))), _mm512_mul_ps(n, c(1.428_606_8e-6)));
        // 1 + r*(1 + r*(0.5 + r*(c3 + r*(c4 + r*(c5 + r*c6))))), innermost first
        let mut p = _mm512_mul_ps(r, c(0.001_388_89));
        for k in [0.008_333_452f32, 0.041_666_668, 0.166_666_67, 0.5, 1.0] {
            p = _mm512_mul_ps(r, _mm512_add_ps(c(k), p));
        }
        let p = _mm512_add_ps(c(1.0), p);
        let scale = _mm512_castsi512_ps(_mm512_slli_epi32::<23>(_mm512_add_epi32(n_int, _mm512_set1_epi32(127))));
        let e = _mm512_maskz_mov_ps(!tiny, _mm512_mul_ps(p, scale));
        let neg = _mm512_sub_ps(e, c(1.0));
        let pos = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(x, _mm512_setzero_ps());
        _mm512_mask_blend_ps(pos, neg, x)
    }

    /// The `MR x 16*NV` register tile; the last vector of each row is masked by `mask`.
    #[target_feature(enable = "avx512f")]
    unsafe fn ukr<const MR: usize, const NV: usize>(segs: &[Seg], t: &Tile) {
        let mut acc = [[_mm512_setzero_ps(); NV]; MR];
        for s in segs {
            let ap = t.a.offset(s.a);
            let mut bp = t.b.add(s.b * t.ldb);
            for k in 0..s.k {
                let mut bv = [_mm512_setzero_ps(); NV];
                for (j, v) in bv.iter_mut().enumerate() {
                    *v = if j + 1 < NV { _mm512_loadu_ps(bp.add(16 * j)) } else { _mm512_maskz_loadu_ps(t.mask, bp.add(16 * j)) };
                }
                for (i, row) in acc.iter_mut().enumerate() {
                    let av = _mm512_set1_ps(*ap.add(i * t.lda + k));
                    for (r, v) in row.iter_mut().zip(&bv) {
                        *r = _mm512_fmadd_ps(av, *v, *r);
                    }
                }
                bp = bp.add(t.ldb);
            }
        }
        let mut bias_v = [_mm512_setzero_ps(); NV];
        if !t.bias.is_null() {
            for (j, v) in bias_v.iter_mut().enumerate() {
                *v = if j + 1 < NV {
                    _mm512_loadu_ps(t.bias.add(16 * j))
                } else {
                    _mm512_maskz_loadu_ps(t.mask, t.bias.add(16 * j))
                };
            }
        }
        // The epilogue loop is too big to unroll; it reads a copy of the accumulators, so that
        // `acc` itself is only ever indexed by constants and lives in registers in the K loop.
        let mut tile = [[_mm512_setzero_ps(); NV]; MR];
        for i in 0..MR {
            for j in 0..NV {
                std::ptr::write_volatile(&mut tile[i][j], acc[i][j]);
            }
        }
        for (i, row) in tile.iter().enumerate() {
            let cp = t.c.add(t.crow[i]);
            for (j, (&v, &bj)) in row.iter().zip(&bias_v).enumerate() {
                let m = if j + 1 < NV { 0xFFFF } else { t.mask };
                let mut v = _mm512_add_ps(v, bj);
                if t.elu {
                    v = elu(v);
                }
                if !t.res.is_null() {
                    v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(m, t.res.add(t.crow[i] + 16 * j)));
                }
                _mm512_mask_storeu_ps(cp.add(16 * j), m, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fused ELU is bitwise the scalar one, on both sides of 0 and through the exp clamp.
    #[test]
    fn fused_elu_is_the_scalar_elu() {
        if !available() {
            return;
        }
        let xs: Vec<f32> =
            (0..4000).map(|i| (i as f32 - 2000.0) * 0.0517).chain([-1e10, -87.31, -87.3, 0.0, -0.0, 1e-30]).collect();
        for chunk in xs.chunks(16) {
            let mut v = [0f32; 16];
            v[..chunk.len()].copy_from_slice(chunk);
            // SAFETY: AVX-512 F is present.
            let got: [f32; 16] = unsafe {
                use std::arch::x86_64::*;
                std::mem::transmute(x86::elu(_mm512_loadu_ps(v.as_ptr())))
            };
            for (g, &x) in got.iter().zip(&v) {
                assert_eq!(g.to_bits(), crate::cpu::act::elu(x).to_bits(), "elu({x})");
            }
        }
    }

    /// Rows gathered at arbitrary offsets, with the fused ELU and residual.
    #[test]
    fn gathered_rows_with_elu_and_residual() {
        if !available() {
            return;
        }
        let mut seed = 5u64;
        let (m, n, k) = (11, 37, 9);
        let a: Vec<f32> = (0..400).map(|_| rnd(&mut seed)).collect();
        let b: Vec<f32> = (0..k * n).map(|_| rnd(&mut seed)).collect();
        let bias: Vec<f32> = (0..n).map(|_| rnd(&mut seed)).collect();
        let res: Vec<f32> = (0..m * 2 * n).map(|_| rnd(&mut seed)).collect();
        let arow = |i: usize| (i * 37) % 300;
        let crow = |i: usize| (m - 1 - i) * 2 * n;
        let mut c = vec![0f32; m * 2 * n];
        let epi = Epilogue { bias: Some(&bias), elu: true, residual: Some(&res) };
        gemm(m, n, &a, arow, &[Seg { a: 3, b: 0, k }], &b, n, epi, &mut c, crow);
        for i in 0..m {
            for j in 0..n {
                let s: f32 = (0..k).map(|t| a[arow(i) + 3 + t] * b[t * n + j]).sum::<f32>() + bias[j];
                let want = crate::cpu::act::elu(s) + res[crow(i) + j];
                assert!((c[crow(i) + j] - want).abs() < 1e-5, "({i},{j})");
            }
        }
    }

    fn rnd(seed: &mut u64) -> f32 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
    }

    /// Random shapes with ragged rows, columns and segments against a naive reference, with
    /// the weights in place (odd row strides) and packed.
    #[test]
    fn matches_naive_on_awkward_sizes() {
        if !available() {
            return;
        }
        let mut seed = 11u64;
        for &(m, n, lda) in
            &[(1, 1, 7), (3, 5, 9), (13, 17, 40), (8, 48, 33), (17, 64, 20), (9, 100, 50), (20, 130, 31), (7, 288, 19)]
        {
            let segs = [Seg { a: 0, b: 0, k: 5 }, Seg { a: 11, b: 5, k: 3 }, Seg { a: 2, b: 8, k: 0 }, Seg { a: 4, b: 8, k: 6 }];
            let kt = 14;
            let a: Vec<f32> = (0..(m - 1) * lda + 40).map(|_| rnd(&mut seed)).collect();
            let bw: Vec<f32> = (0..kt * n).map(|_| rnd(&mut seed)).collect();
            let bias: Vec<f32> = (0..n).map(|_| rnd(&mut seed)).collect();
            let ldc = n + 3;
            let want: Vec<f32> = (0..m * n)
                .map(|e| {
                    let (i, j) = (e / n, e % n);
                    let mut s = 0.0f64;
                    for sg in &segs {
                        for t in 0..sg.k {
                            s += a[i * lda + sg.a as usize + t] as f64 * bw[(sg.b + t) * n + j] as f64;
                        }
                    }
                    (s + bias[j] as f64) as f32
                })
                .collect();
            let packed = Packed::new(&bw, kt, n);
            for (b, ldb) in [(&bw[..], n), (packed.data(), packed.ld)] {
                let mut c = vec![f32::NAN; m * ldc];
                let epi = Epilogue { bias: Some(&bias), ..Default::default() };
                gemm_rows(m, n, &a, 0, lda, &segs, b, ldb, epi, &mut c, |i| i * ldc);
                for i in 0..m {
                    for j in 0..n {
                        let (g, w) = (c[i * ldc + j], want[i * n + j]);
                        assert!((g - w).abs() < 1e-5, "{m}x{n}: ({i},{j}) {g} vs {w}");
                    }
                    assert!(c[i * ldc + n..(i + 1) * ldc].iter().all(|v| v.is_nan()), "{m}x{n}: wrote past column n");
                }
            }
        }
    }
}
