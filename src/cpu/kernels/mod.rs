//! The CPU path's kernel sets: the crate's own register-tiled kernels for one instruction set
//! each ([`Own`]: AVX-512, AVX2 + FMA), or the `gemm` crate ([`KernelSet::Fallback`], with a
//! padded copy for the convolutions) on other CPUs. A model chooses one set when it is loaded
//! ([`KernelSet::resolve`]: the best one the CPU runs, or the one asked for) and every op of its
//! runs uses it.
//!
//! The own kernels compute register-tiled products `C = A·B + bias` where each row of `A` is a
//! list of segments ([`Seg`]) read at fixed offsets from a row base. With one segment it is a
//! plain product (dense layers, TimeConv); with one segment per kernel row it is an
//! implicit-GEMM convolution that reads the image in place (no im2col, no padded copy):
//! horizontally adjacent taps of one kernel row are adjacent in an NHWC image, so a kernel row
//! is one contiguous run of `taps * Cin` values. The microkernel keeps an `MR x LANES*NV` tile
//! of `C` in registers, broadcasts one value of `A` per row and step and reads `NV` vectors of
//! `B` per step. `B` is read in place, row-major with any row stride (the weights' own layout,
//! or a [`Packed`] copy aligned to cache lines). Columns past `n` are never read or written.
//!
//! Layout: [`simd`] holds the kernels, written once over a small vector trait; `avx512.rs` and
//! `avx2.rs` implement that trait with their intrinsics, choose the tile shapes for their
//! register files ([`IsaKernels`]) and hold the `#[target_feature]` entry points; this module
//! holds what is common (bounds checks, cutting the product into tiles, the choice of set). A
//! NEON set would be one more module implementing the two traits, and one more [`Own`] variant.

pub(crate) mod simd;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

use crate::error::{Error, Result};
use crate::options::CpuKernels;
use simd::{Simd, Tile};

/// One contiguous run of the reduction axis: `A` values `row_base + a .. + k`, multiplied with
/// `B` rows `b .. b + k`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Seg {
    pub a: isize,
    pub b: usize,
    pub k: usize,
}

/// A kernel set, resolved (never "auto"): what a CPU model runs its products with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KernelSet {
    /// The own kernels on AVX-512 F (16-lane zmm vectors).
    Avx512,
    /// The own kernels on AVX2 + FMA (8-lane ymm vectors).
    Avx2,
    /// The `gemm` crate (its own run-time choice of SIMD), with padded copies for convolutions.
    Fallback,
}

impl KernelSet {
    /// Every set, best first.
    pub const ALL: [KernelSet; 3] = [KernelSet::Avx512, KernelSet::Avx2, KernelSet::Fallback];

    /// Whether this CPU runs the set (the fallback runs everywhere).
    pub fn detected(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            KernelSet::Avx512 => avx512::detected(),
            #[cfg(target_arch = "x86_64")]
            KernelSet::Avx2 => avx2::detected(),
            #[cfg(not(target_arch = "x86_64"))]
            KernelSet::Avx512 | KernelSet::Avx2 => false,
            KernelSet::Fallback => true,
        }
    }

    /// The sets this CPU runs, best first (the fallback last).
    pub fn supported() -> Vec<KernelSet> {
        Self::ALL.into_iter().filter(|k| k.detected()).collect()
    }

    /// The best set this CPU runs.
    pub fn best() -> KernelSet {
        Self::ALL.into_iter().find(|k| k.detected()).unwrap_or(KernelSet::Fallback)
    }

    /// The set an option asks for: the best one for `auto`, else the one named, which must be
    /// one this CPU runs.
    pub fn resolve(want: CpuKernels) -> Result<KernelSet> {
        let set = match want {
            CpuKernels::Auto => return Ok(Self::best()),
            CpuKernels::Avx512 => KernelSet::Avx512,
            CpuKernels::Avx2 => KernelSet::Avx2,
            CpuKernels::Fallback => KernelSet::Fallback,
        };
        if set.detected() {
            return Ok(set);
        }
        let have: Vec<&str> = Self::supported().iter().map(|k| k.name()).collect();
        Err(Error::Config(format!(
            "CPU kernels `{}` need {}, which this CPU lacks; it runs: {}",
            set.name(),
            set.needs(),
            have.join(", ")
        )))
    }

    /// The option naming this set.
    pub fn option(self) -> CpuKernels {
        match self {
            KernelSet::Avx512 => CpuKernels::Avx512,
            KernelSet::Avx2 => CpuKernels::Avx2,
            KernelSet::Fallback => CpuKernels::Fallback,
        }
    }

    /// The name the options use (`avx512`, `avx2`, `fallback`).
    pub fn name(self) -> &'static str {
        match self {
            KernelSet::Avx512 => "avx512",
            KernelSet::Avx2 => "avx2",
            KernelSet::Fallback => "fallback",
        }
    }

    /// The CPU features the set needs.
    fn needs(self) -> &'static str {
        match self {
            KernelSet::Avx512 => "AVX-512 F (x86_64)",
            KernelSet::Avx2 => "AVX2 and FMA (x86_64)",
            KernelSet::Fallback => "nothing",
        }
    }

    /// A short description (`AVX-512 kernels`, `AVX2+FMA kernels`, `gemm crate`).
    pub fn describe(self) -> &'static str {
        match self {
            KernelSet::Avx512 => "AVX-512 kernels",
            KernelSet::Avx2 => "AVX2+FMA kernels",
            KernelSet::Fallback => "gemm crate",
        }
    }

    /// The own kernels of the set (`None`: the fallback, the `gemm` crate).
    pub fn own(self) -> Option<Own> {
        match self {
            KernelSet::Avx512 if self.detected() => Some(Own(Isa::Avx512)),
            KernelSet::Avx2 if self.detected() => Some(Own(Isa::Avx2)),
            _ => None,
        }
    }

    /// The own kernels that run products of `class` with this set (`None`: the `gemm` crate
    /// runs them). The AVX2 set leaves the plain products (dense layers, TimeConvs) to the
    /// `gemm` crate: on the Zen 3 it ran the paper pass 7 % faster that way (docs/cpu.md); the
    /// own kernel stays for the convolutions, heads and attention, where reading the image in
    /// place and the fusions win.
    pub fn own_for(self, class: ProductClass) -> Option<Own> {
        match (self, class) {
            (KernelSet::Avx2, ProductClass::Dense) => None,
            _ => self.own(),
        }
    }

    /// Which kernel runs each shape class with this set, as `(shape class, kernel)` (printed by
    /// `strajnet bench`; the measurements behind the choices are in docs/cpu.md).
    pub fn choices(self) -> Vec<(&'static str, String)> {
        let tiles = match self {
            KernelSet::Avx512 => "AVX-512 kernel, 8x48 / 8x32 / 6x64 register tiles",
            _ => "AVX2+FMA kernel, 8x8 / 6x16 / 4x24 register tiles",
        };
        let isa = if self == KernelSet::Avx512 { "AVX-512" } else { "AVX2+FMA" };
        let pick = |class: ProductClass, own: String, no: &str| match self.own_for(class) {
            Some(_) => own,
            None => no.to_string(),
        };
        vec![
            (
                "dense, TimeConv (any K, N > 4)",
                pick(ProductClass::Dense, format!("strajnet {tiles}, weights packed at load"), "gemm crate"),
            ),
            (
                "3x3 and Up2+3x3 convs (N > 4)",
                pick(
                    ProductClass::Conv,
                    format!("strajnet {isa} implicit GEMM, image read in place, bias+ELU fused"),
                    "gemm crate on a padded copy",
                ),
            ),
            (
                "3x3 convs with N <= 4 (heads)",
                pick(ProductClass::Head, format!("strajnet {isa} dot-product kernel"), "gemm crate, 9*N columns"),
            ),
            (
                "window / masked attention",
                pick(ProductClass::Attention, format!("strajnet {isa} kernel per window or head"), "gemm crate"),
            ),
            ("FG-MSA attention, grouped conv", "gemm crate".to_string()),
        ]
    }
}

/// The shape classes of the model's products, for which a kernel set may choose the `gemm`
/// crate over its own kernels ([`KernelSet::own_for`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProductClass {
    /// Dense layers and TimeConvs: a plain product of rows.
    Dense,
    /// 3x3 and Up2 + 3x3 convolutions with more than 4 outputs (implicit GEMM).
    Conv,
    /// 3x3 convolutions with at most 4 outputs (the heads), alone or fused into the Up2 conv.
    Head,
    /// Window and masked attention.
    Attention,
}

/// Which kernel runs each shape class of the CPU path with the kernel set `want` on this machine,
/// as `(shape class, kernel)` (printed by `strajnet bench`); an error where this CPU cannot run
/// the set.
pub fn cpu_kernel_choices(want: CpuKernels) -> Result<Vec<(&'static str, String)>> {
    Ok(KernelSet::resolve(want)?.choices())
}

/// What an instruction-set module gives the common code besides its vector operations: the
/// tile shapes for its register file and its `#[target_feature]` entry points.
pub(crate) trait IsaKernels: Simd {
    /// Whether the rows of a product are split into tiles of nearly equal height (else tiles of
    /// the full height and one shorter tile at the end).
    const BALANCED_TILES: bool;
    /// Columns per panel (a multiple of `LANES`) for an output `n` columns wide.
    fn panel_width(n: usize) -> usize;
    /// Rows of the register tile for a panel of `nv` vectors.
    fn tile_rows(nv: usize) -> usize;
    /// [`simd::tile`] with `mr` rows and `nv` vectors (`tail`: the last one is partial).
    ///
    /// # Safety
    /// The set is present; as [`simd::tile`].
    unsafe fn tile(mr: usize, nv: usize, tail: bool, segs: &[Seg], t: &Tile<Self::MaskData>);
    /// [`simd::narrow_row`] for `co` (1 to 4) output channels.
    ///
    /// # Safety
    /// The set is present; as [`simd::narrow_row`].
    unsafe fn narrow_row(co: usize, rows: [*const f32; 3], wci: (usize, usize), wo: &[f32], bias: &[f32], out: &mut [f32]);
    /// [`simd::softmax_rows`].
    ///
    /// # Safety
    /// The set is present; as [`simd::softmax_rows`].
    unsafe fn softmax_rows(x: &mut [f32], n: usize, bias: Option<&[f32]>, mask: Option<&[f32]>);
}

/// A set of the crate's own kernels, present on this CPU: made only by [`KernelSet::own`],
/// which checks, so that the safe methods below may run the set's instructions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Own(Isa);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Isa {
    Avx512,
    Avx2,
}

/// The left operand of a product: `rows` rows, row `i` a list of segments read from
/// `data[row(i)..]` (see [`Seg`]).
pub struct Lhs<'a, F: Fn(usize) -> usize> {
    pub data: &'a [f32],
    pub rows: usize,
    pub row: F,
    pub segs: &'a [Seg],
}

/// `rows` rows of a row-major matrix in `data`, row `i` at `a0 + i * lda`.
pub fn strided<'a>(data: &'a [f32], segs: &'a [Seg], rows: usize, (a0, lda): (usize, usize)) -> Lhs<'a, impl Fn(usize) -> usize> {
    Lhs { data, rows, row: move |i| a0 + i * lda, segs }
}

/// The right operand of a product: `B [k, n]` row-major with row stride `ld` in `data` (the
/// first `n` columns of each row are used).
#[derive(Clone, Copy, Debug)]
pub struct Rhs<'a> {
    pub data: &'a [f32],
    pub ld: usize,
    pub n: usize,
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

/// A 3x3 `same` conv with very few output channels (`co <= 4`, the 2-channel heads): weights
/// `W [9*Cin, co]`, bias `[co]`.
#[derive(Clone, Copy, Debug)]
pub struct Narrow<'a> {
    pub w: &'a [f32],
    pub bias: &'a [f32],
    pub co: usize,
}

/// A weight matrix `[k, n]` copied once into a 64-byte aligned buffer with row stride
/// `ld` (`n` rounded up to 16, zero-padded), so that every vector load of `B` is one cache line
/// (AVX-512) or half of one (AVX2).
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

/// An output buffer that concurrent tasks write at disjoint places (the phases of an Up2 conv
/// interleave their pixels).
#[derive(Clone, Copy)]
pub struct SharedOut {
    ptr: *mut f32,
    len: usize,
}

// SAFETY: only used through `Own::gemm_shared`, whose callers write disjoint elements.
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

impl SharedOut {
    pub fn new(out: &mut [f32]) -> SharedOut {
        SharedOut { ptr: out.as_mut_ptr(), len: out.len() }
    }
}

impl Own {
    /// `C[i, 0..n] = epilogue(sum over segs of A[i, seg] · B[seg rows, 0..n])` for rows
    /// `i < a.rows`, written to `c[crow(i)..+n]`. Runs of evenly spaced rows of `A` share a
    /// register tile; other rows run in smaller tiles (correct, slower).
    ///
    /// Bounds are checked here (once per row, not per element): every segment read of every row
    /// lies in `a.data`, every `B` row in `b.data`, every output row in `c` (and the residual).
    pub fn gemm(self, a: Lhs<impl Fn(usize) -> usize>, b: Rhs, epi: Epilogue, c: &mut [f32], crow: impl Fn(usize) -> usize) {
        // SAFETY: `c` is borrowed mutably for the call, so nothing else writes it.
        unsafe { self.gemm_shared(a, b, epi, SharedOut::new(c), crow) }
    }

    /// [`Own::gemm`] into a [`SharedOut`].
    ///
    /// # Safety
    /// No other thread may read or write the output rows `crow(i)..+n` during the call, and the
    /// buffer `c` was made from must outlive it.
    pub unsafe fn gemm_shared(
        self,
        a: Lhs<impl Fn(usize) -> usize>,
        b: Rhs,
        epi: Epilogue,
        c: SharedOut,
        crow: impl Fn(usize) -> usize,
    ) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => drive::<avx512::Avx512>(&a, b, epi, c, crow),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => drive::<avx2::Avx2>(&a, b, epi, c, crow),
            #[cfg(not(target_arch = "x86_64"))]
            _ => {
                let _ = (a, b, epi, c, crow);
                unreachable!("no own kernels on this architecture")
            }
        }
    }

    /// Output row `r` of a 3x3 `same` conv with very few output channels on `x [H,W,Cin]`:
    /// see [`Own::conv3x3_narrow_rows`].
    pub fn conv3x3_narrow_row(self, x: &[f32], (h, w, ci): (usize, usize, usize), r: usize, head: Narrow, out: &mut [f32]) {
        assert!(x.len() >= h * w * ci && r < h);
        let row = |rr: usize| &x[rr * w * ci..(rr + 1) * w * ci];
        let rows = [(r > 0).then(|| row(r - 1)), Some(row(r)), (r + 1 < h).then(|| row(r + 1))];
        self.conv3x3_narrow_rows(rows, (w, ci), head, out)
    }

    /// One output row of a 3x3 `same` conv with `co <= 4` output channels from its three input
    /// rows `[W, Cin]` (above, at, below; `None` outside the image): each output is a dot product
    /// over the 9 taps and `Cin`, vectorised over `Cin` for 4 pixels at a time and reduced at the
    /// end, so no lane is wasted on padding columns. `out` is the row `[W, co]`.
    pub fn conv3x3_narrow_rows(self, rows: [Option<&[f32]>; 3], (w, ci): (usize, usize), head: Narrow, out: &mut [f32]) {
        let co = head.co;
        assert!((1..=4).contains(&co), "conv3x3_narrow_rows: co {co}");
        assert!(rows[1].is_some() && rows.iter().flatten().all(|r| r.len() >= w * ci), "conv3x3_narrow_rows: rows");
        assert!(head.w.len() >= 9 * ci * co && head.bias.len() >= co && out.len() >= w * co);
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
                wo[o * 9 * ci + e] = head.w[e * co + o];
            }
        }
        let ptrs = rows.map(|r| r.map_or(std::ptr::null(), |r| r.as_ptr()));
        // SAFETY: the set is present (an `Own` exists only then); the kernel reads the given
        // rows only, at columns 0..w, and writes `out[..w*co]` (asserted above).
        unsafe {
            match self.0 {
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => avx512::Avx512::narrow_row(co, ptrs, (w, ci), wo, head.bias, out),
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => avx2::Avx2::narrow_row(co, ptrs, (w, ci), wo, head.bias, out),
                #[cfg(not(target_arch = "x86_64"))]
                _ => unreachable!("no own kernels on this architecture: {ptrs:?}"),
            }
        }
    }

    /// Softmax of every row of `x` (rows of `n` values) in place, after adding `bias` and then
    /// `mask` where given (each laid out as `x`): see [`simd::softmax_rows`].
    pub fn softmax_rows(self, x: &mut [f32], n: usize, bias: Option<&[f32]>, mask: Option<&[f32]>) {
        assert!(n > 0 && x.len().is_multiple_of(n), "softmax_rows: {} values in rows of {n}", x.len());
        assert!(bias.is_none_or(|b| b.len() >= x.len()) && mask.is_none_or(|m| m.len() >= x.len()), "softmax_rows: bias / mask");
        // SAFETY: the set is present (an `Own` exists only then); the sizes are asserted above.
        unsafe {
            match self.0 {
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => avx512::Avx512::softmax_rows(x, n, bias, mask),
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => avx2::Avx2::softmax_rows(x, n, bias, mask),
                #[cfg(not(target_arch = "x86_64"))]
                _ => unreachable!("no own kernels on this architecture: {n} {bias:?} {mask:?}"),
            }
        }
    }

    /// Columns per panel of the set's tiles for an output `n` wide (for tests of ragged panels).
    #[cfg(test)]
    pub fn panel_width(self, n: usize) -> usize {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => avx512::Avx512::panel_width(n),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => avx2::Avx2::panel_width(n),
            #[cfg(not(target_arch = "x86_64"))]
            _ => unreachable!("no own kernels on this architecture: {n}"),
        }
    }
}

/// The product of [`Own::gemm`] on set `S`: bounds checks, then panels of columns and, in each,
/// tiles of evenly spaced rows.
///
/// # Safety
/// `S` is present; as [`Own::gemm_shared`].
unsafe fn drive<S: IsaKernels>(
    a: &Lhs<impl Fn(usize) -> usize>,
    b: Rhs,
    epi: Epilogue,
    c: SharedOut,
    crow: impl Fn(usize) -> usize,
) {
    let (m, n) = (a.rows, b.n);
    if m == 0 || n == 0 {
        return;
    }
    for s in a.segs {
        assert!(s.k == 0 || (s.b + s.k - 1) * b.ld + n <= b.data.len(), "kernel: B rows {s:?} out of bounds");
    }
    if let Some(bi) = epi.bias {
        assert!(bi.len() >= n);
    }
    let (l, nr) = (S::LANES, S::panel_width(n));
    let (mut ar, mut cr) = ([0usize; 8], [0usize; 8]);
    for j0 in (0..n).step_by(nr) {
        let w = nr.min(n - j0);
        let nv = w.div_ceil(l);
        let mr_max = S::tile_rows(nv);
        let tail = !w.is_multiple_of(l);
        let mask = if tail { S::tail(w % l) } else { S::full() };
        let mut i0 = 0;
        while i0 < m {
            // Where the set balances its tiles, the rows left are split into tiles of nearly
            // equal height (15 rows: 5 + 5 + 5, not 6 + 6 + 3), so no short tile runs alone.
            let mut mr = if S::BALANCED_TILES { (m - i0).div_ceil((m - i0).div_ceil(mr_max)) } else { mr_max.min(m - i0) };
            // A tile's rows of A must be evenly spaced; cut it where they are not.
            ar[0] = (a.row)(i0);
            let lda = if mr > 1 { (a.row)(i0 + 1).wrapping_sub(ar[0]) } else { 0 };
            for i in 1..mr {
                ar[i] = (a.row)(i0 + i);
                if ar[i] != ar[0].wrapping_add(i.wrapping_mul(lda)) {
                    mr = i;
                    break;
                }
            }
            for i in 0..mr {
                cr[i] = crow(i0 + i) + j0;
                for s in a.segs {
                    let lo = ar[i] as isize + s.a;
                    assert!(
                        lo >= 0 && lo as usize + s.k <= a.data.len(),
                        "kernel: A segment {s:?} of row {} out of bounds",
                        i0 + i
                    );
                }
                assert!(cr[i] + w <= c.len, "kernel: output row out of bounds");
                if let Some(r) = epi.residual {
                    assert!(cr[i] + w <= r.len(), "kernel: residual row out of bounds");
                }
            }
            let t = Tile {
                a: a.data.as_ptr().add(ar[0]),
                lda,
                b: b.data.as_ptr().add(j0),
                ldb: b.ld,
                bias: epi.bias.map_or(std::ptr::null(), |x| x.as_ptr().add(j0)),
                elu: epi.elu,
                res: epi.residual.map_or(std::ptr::null(), |x| x.as_ptr()),
                c: c.ptr,
                crow: &cr[..mr],
                mask,
            };
            // SAFETY: the asserts above bound every access of A, B, bias, residual and C; the
            // set is present (the caller's contract).
            S::tile(mr, nv, tail, a.segs, &t);
            i0 += mr;
        }
    }
}

#[cfg(test)]
mod tests;
