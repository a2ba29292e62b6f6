//! The vocabulary the CPU path's own kernels are written in ([`Simd`]: a vector of `f32` lanes
//! and the dozen operations the kernels use), and the kernels themselves, written once over it:
//! the register tile of the matrix product ([`tile`]), the ELU fused into its store ([`elu`]), the
//! dot-product kernel of the narrow 3x3 convs ([`narrow_row`]) and the attention softmax
//! ([`softmax_rows`]).
//!
//! An instruction set is one module implementing [`Simd`] with its intrinsics (`avx512.rs`,
//! `avx2.rs`; a NEON one would be a third) plus `#[target_feature]` entry points that call these
//! generic functions. Everything here is `#[inline(always)]`, so it is compiled inside those entry
//! points, with their target features, into the instructions of that set; nothing here runs on
//! its own.

use super::Seg;

/// One instruction set's vector of `f32` lanes.
///
/// # Safety
/// Every `unsafe fn` here may only run where the instruction set is present (the callers are the
/// set's `#[target_feature]` entry points, which run after run-time detection), and the pointer
/// operations read or write `LANES` values (a masked one: the lanes of the mask) at the pointer.
pub(crate) trait Simd {
    /// A vector of [`Simd::LANES`] values.
    type V: Copy;
    /// A lane mask in the form the loads and stores take (a `k` register, a vector of lanes).
    type Mask: Copy;
    /// A lane mask as plain data (stored in a tile's description; see [`Simd::mask_of`]).
    type MaskData: Copy;
    /// The result of a lane-wise comparison.
    type Cmp: Copy;
    /// Lanes per vector.
    const LANES: usize;
    /// Whether a masked load or store costs the same as a plain one (AVX-512). Where it does
    /// not (AVX2), the kernels use masked operations only on a row's last, partial vector.
    const FREE_MASKS: bool;

    /// The first `valid` lanes (`1..=LANES`).
    fn tail(valid: usize) -> Self::MaskData;
    /// Every lane.
    fn full() -> Self::MaskData;

    unsafe fn mask_of(m: Self::MaskData) -> Self::Mask;
    unsafe fn zero() -> Self::V;
    unsafe fn splat(x: f32) -> Self::V;
    unsafe fn load(p: *const f32) -> Self::V;
    /// The lanes of `m` from `p`, zeros in the others (which are not read).
    unsafe fn load_masked(m: Self::Mask, p: *const f32) -> Self::V;
    unsafe fn store(p: *mut f32, v: Self::V);
    /// The lanes of `m` to `p` (the others are not written).
    unsafe fn store_masked(m: Self::Mask, p: *mut f32, v: Self::V);
    /// `a * b + c`, one rounding.
    unsafe fn fmadd(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn sub(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn min(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn max(a: Self::V, b: Self::V) -> Self::V;
    /// `a < b` (ordered, quiet).
    unsafe fn lt(a: Self::V, b: Self::V) -> Self::Cmp;
    /// `a > b` (ordered, quiet).
    unsafe fn gt(a: Self::V, b: Self::V) -> Self::Cmp;
    /// `v` with the lanes where `c` holds set to 0.
    unsafe fn zero_where(c: Self::Cmp, v: Self::V) -> Self::V;
    /// `if_true` where `c` holds, else `if_false`.
    unsafe fn select(c: Self::Cmp, if_false: Self::V, if_true: Self::V) -> Self::V;
    /// `2^n` for `t = n + magic` (`magic` = 1.5 * 2^23, `n` a whole number in -126..=127): the
    /// exponent bits of `n + 127`, from the integer difference of the two bit patterns.
    unsafe fn pow2_from_magic(t: Self::V, magic: Self::V) -> Self::V;
    /// The sum of the lanes.
    unsafe fn reduce_add(v: Self::V) -> f32;
    /// The largest lane.
    unsafe fn reduce_max(v: Self::V) -> f32;
}

/// One register tile of [`tile`]: `A` rows at `a + i*lda` (evenly spaced: the broadcasts then
/// need one base register), output (and residual) rows at `c + crow[i]`, `B` and the bias
/// already offset to the panel; `mask`: the lanes of each row's last vector that are columns.
pub(crate) struct Tile<'t, M> {
    pub a: *const f32,
    pub lda: usize,
    pub b: *const f32,
    pub ldb: usize,
    pub bias: *const f32,
    pub elu: bool,
    pub res: *const f32,
    pub c: *mut f32,
    pub crow: &'t [usize],
    pub mask: M,
}

/// The `MR x LANES*NV` register tile `C = epilogue(sum over segs of A[:, seg] · B[seg rows])`.
/// `TAIL`: the last vector of each row is partial (masked by `t.mask`); without it every vector
/// is read and written whole.
///
/// # Safety
/// The set `S` is present; every segment of every row of `A`, every `B` row of every segment
/// (`LANES*NV` values from the panel start, or up to the mask in the last vector), the bias,
/// residual and output rows are inside their buffers.
#[inline(always)]
pub(crate) unsafe fn tile<S: Simd, const MR: usize, const NV: usize, const TAIL: bool>(segs: &[Seg], t: &Tile<S::MaskData>) {
    let l = S::LANES;
    // The tail mask in register form, made where it is used (as the first AVX-512 kernels read
    // it, so that their instructions stay the same).
    macro_rules! mask {
        () => {
            S::mask_of(t.mask)
        };
    }
    // The last vector of a row: masked where it is partial, or always where masks are free.
    let last_masked = TAIL || S::FREE_MASKS;
    let mut acc = [[S::zero(); NV]; MR];
    for s in segs {
        let ap = t.a.offset(s.a);
        let mut bp = t.b.add(s.b * t.ldb);
        for k in 0..s.k {
            let mut bv = [S::zero(); NV];
            for (j, v) in bv.iter_mut().enumerate() {
                *v = if j + 1 < NV || !last_masked { S::load(bp.add(l * j)) } else { S::load_masked(mask!(), bp.add(l * j)) };
            }
            for (i, row) in acc.iter_mut().enumerate() {
                let av = S::splat(*ap.add(i * t.lda + k));
                for (r, v) in row.iter_mut().zip(&bv) {
                    *r = S::fmadd(av, *v, *r);
                }
            }
            bp = bp.add(t.ldb);
        }
    }
    let mut bias_v = [S::zero(); NV];
    if !t.bias.is_null() {
        for (j, v) in bias_v.iter_mut().enumerate() {
            *v = if j + 1 < NV || !last_masked { S::load(t.bias.add(l * j)) } else { S::load_masked(mask!(), t.bias.add(l * j)) };
        }
    }
    // The epilogue loop is too big to unroll; it reads a copy of the accumulators, so that
    // `acc` itself is only ever indexed by constants and lives in registers in the K loop.
    let mut copy = [[S::zero(); NV]; MR];
    for i in 0..MR {
        for j in 0..NV {
            std::ptr::write_volatile(&mut copy[i][j], acc[i][j]);
        }
    }
    for (i, row) in copy.iter().enumerate() {
        let cp = t.c.add(t.crow[i]);
        for (j, (&v, &bj)) in row.iter().zip(&bias_v).enumerate() {
            let partial = j + 1 == NV && TAIL;
            let m = if j + 1 < NV { S::mask_of(S::full()) } else { mask!() };
            let mut v = S::add(v, bj);
            if t.elu {
                v = elu::<S>(v);
            }
            if !t.res.is_null() {
                let rp = t.res.add(t.crow[i] + l * j);
                v = S::add(v, if partial || S::FREE_MASKS { S::load_masked(m, rp) } else { S::load(rp) });
            }
            if partial || S::FREE_MASKS {
                S::store_masked(m, cp.add(l * j), v);
            } else {
                S::store(cp.add(l * j), v);
            }
        }
    }
}

/// `e^x` with exactly the operations of the scalar [`crate::cpu::act::exp`] (the same clamp,
/// reduction and polynomial, no fused multiply-adds), so the results are bitwise equal. The clamp
/// takes the constant first: `min` / `max` return their second operand where either is NaN, so a
/// NaN stays NaN, as in the scalar `clamp`.
///
/// # Safety
/// The set `S` is present.
#[inline(always)]
pub(crate) unsafe fn exp<S: Simd>(x: S::V) -> S::V {
    let c = |v: f32| S::splat(v);
    let tiny = S::lt(x, c(-87.3));
    let xc = S::max(c(-87.3), S::min(c(88.7), x));
    let magic = c(12_582_912.0);
    let t = S::add(S::mul(xc, c(std::f32::consts::LOG2_E)), magic);
    let n = S::sub(t, magic);
    let r = S::sub(S::sub(xc, S::mul(n, c(0.693_145_75))), S::mul(n, c(1.428_606_8e-6)));
    // 1 + r*(1 + r*(0.5 + r*(c3 + r*(c4 + r*(c5 + r*c6))))), innermost first
    let mut p = S::mul(r, c(0.001_388_89));
    for k in [0.008_333_452f32, 0.041_666_668, 0.166_666_67, 0.5, 1.0] {
        p = S::mul(r, S::add(c(k), p));
    }
    let p = S::add(c(1.0), p);
    let scale = S::pow2_from_magic(t, magic);
    S::zero_where(tiny, S::mul(p, scale))
}

/// ELU with exactly the operations of the scalar [`crate::cpu::act::elu`] (through [`exp`]), so
/// the results are bitwise equal.
///
/// # Safety
/// The set `S` is present.
#[inline(always)]
pub(crate) unsafe fn elu<S: Simd>(x: S::V) -> S::V {
    let neg = S::sub(exp::<S>(x), S::splat(1.0));
    S::select(S::gt(x, S::zero()), neg, x)
}

/// Softmax of every row of `x` (rows of `n` values) in place, after adding `bias` and then
/// `mask` (each, where given, laid out as `x`): the row's max, `exp` of each value less it (the
/// scalar [`crate::cpu::act::exp`]'s values), their sum in `LANES` partial sums, the products
/// with its reciprocal. Three passes over a row that stays in L1, with no call per row.
///
/// # Safety
/// The set `S` is present; `x.len()` is a multiple of `n`; `bias` and `mask` hold `x.len()`
/// values.
#[inline(always)]
pub(crate) unsafe fn softmax_rows<S: Simd>(x: &mut [f32], n: usize, bias: Option<&[f32]>, mask: Option<&[f32]>) {
    let l = S::LANES;
    let whole = n - n % l;
    for (r, row) in x.chunks_exact_mut(n).enumerate() {
        let p = row.as_mut_ptr();
        let add = |j: usize, v: f32| {
            let v = bias.map_or(v, |b| v + b[r * n + j]);
            mask.map_or(v, |m| v + m[r * n + j])
        };
        let mut mv = S::splat(f32::NEG_INFINITY);
        for j in (0..whole).step_by(l) {
            let mut v = S::load(p.add(j));
            if let Some(b) = bias {
                v = S::add(v, S::load(b.as_ptr().add(r * n + j)));
            }
            if let Some(m) = mask {
                v = S::add(v, S::load(m.as_ptr().add(r * n + j)));
            }
            S::store(p.add(j), v);
            mv = S::max(v, mv);
        }
        let mut m = S::reduce_max(mv);
        for j in whole..n {
            let v = add(j, *p.add(j));
            *p.add(j) = v;
            m = m.max(v);
        }
        let (ms, mut sv) = (S::splat(m), S::zero());
        for j in (0..whole).step_by(l) {
            let e = exp::<S>(S::sub(S::load(p.add(j)), ms));
            S::store(p.add(j), e);
            sv = S::add(sv, e);
        }
        let mut s = S::reduce_add(sv);
        for j in whole..n {
            let e = crate::cpu::act::exp(*p.add(j) - m);
            *p.add(j) = e;
            s += e;
        }
        let inv = 1.0 / s;
        let iv = S::splat(inv);
        for j in (0..whole).step_by(l) {
            S::store(p.add(j), S::mul(S::load(p.add(j)), iv));
        }
        for j in whole..n {
            *p.add(j) *= inv;
        }
    }
}

/// One output row of a 3x3 `same` conv with `CO` (1 to 4) output channels from its three input
/// rows `[W, Cin]` (above, at, below; null outside the image): each output is a dot product over
/// the 9 taps and `Cin`, vectorised over `Cin` for `P` pixels at a time and reduced at the end, so
/// no lane is wasted on padding columns. `wo [CO][9*ci]` (tap-major per output channel), `out` the
/// row `[W, CO]`.
///
/// # Safety
/// The set `S` is present; the non-null rows hold `w * ci` values, the middle one is not null,
/// `wo` holds `CO * 9 * ci`, `bias` `CO` and `out` `w * CO` values.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // `ti` picks the row and the tap
pub(crate) unsafe fn narrow_row<S: Simd, const CO: usize>(
    rows: [*const f32; 3],
    (w, ci): (usize, usize),
    wo: &[f32],
    bias: &[f32],
    out: &mut [f32],
) {
    const P: usize = 4;
    let l = S::LANES;
    let nb = ci.div_ceil(l);
    let full = S::mask_of(S::full());
    let tail = S::mask_of(if ci.is_multiple_of(l) { S::full() } else { S::tail(ci % l) });
    // Block `b` of `Cin`: masked where masks are free (the tail mask on the last block), else
    // plain on every whole block and masked on a partial last one.
    let load = |b: usize, p: *const f32| -> S::V {
        let last = b + 1 == nb;
        if S::FREE_MASKS {
            S::load_masked(if last { tail } else { full }, p)
        } else if last && !ci.is_multiple_of(l) {
            S::load_masked(tail, p)
        } else {
            S::load(p)
        }
    };
    let wp = wo.as_ptr();
    // Kernel rows inside the image.
    let (ti_lo, ti_hi) = (usize::from(rows[0].is_null()), if rows[2].is_null() { 2 } else { 3 });
    let mut c = 0usize;
    while c < w {
        if c >= 1 && c + P < w {
            // P pixels whose 3 columns of taps are all inside the image: constant indices
            // only, so the P*CO accumulators stay in registers.
            let mut acc = [[S::zero(); CO]; P];
            for ti in ti_lo..ti_hi {
                let xrow = rows[ti].add((c - 1) * ci);
                for tj in 0..3 {
                    let t = ti * 3 + tj;
                    for b in 0..nb {
                        let mut wv = [S::zero(); CO];
                        for (o, v) in wv.iter_mut().enumerate() {
                            *v = load(b, wp.add(o * 9 * ci + t * ci + l * b));
                        }
                        for (p, a) in acc.iter_mut().enumerate() {
                            let xv = load(b, xrow.add((p + tj) * ci + l * b));
                            for (ao, wv) in a.iter_mut().zip(&wv) {
                                *ao = S::fmadd(xv, *wv, *ao);
                            }
                        }
                    }
                }
            }
            for (p, a) in acc.iter().enumerate() {
                for (o, v) in a.iter().enumerate() {
                    out[(c + p) * CO + o] = S::reduce_add(*v) + bias[o];
                }
            }
            c += P;
            continue;
        }
        // A border pixel: the taps inside the image only.
        let mut acc = [S::zero(); CO];
        for ti in ti_lo..ti_hi {
            for tj in 0..3 {
                if c + tj < 1 || c + tj > w {
                    continue;
                }
                let t = ti * 3 + tj;
                let xpix = rows[ti].add((c + tj - 1) * ci);
                for b in 0..nb {
                    let xv = load(b, xpix.add(l * b));
                    for (o, a) in acc.iter_mut().enumerate() {
                        *a = S::fmadd(xv, load(b, wp.add(o * 9 * ci + t * ci + l * b)), *a);
                    }
                }
            }
        }
        for (o, v) in acc.iter().enumerate() {
            out[c * CO + o] = S::reduce_add(*v) + bias[o];
        }
        c += 1;
    }
}
