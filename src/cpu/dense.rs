//! Dense layers and layer norm (MODEL.md section 1).

use super::act;
use super::kernels::{self, Epilogue, ProductClass, Rhs, Seg};
use super::matmul::{all_threads, matmul, Dims, Mat, MatMut};
use super::Cx;
use crate::model::Act;
use rayon::prelude::*;

/// A dense layer's weights as the kernels read them: `W [k, n]` in rows of `ld` values (`n`, or
/// a packed copy's row stride on the own kernels), the bias, the activation after it.
#[derive(Clone, Copy, Debug)]
pub struct Linear<'a> {
    pub w: &'a [f32],
    pub ld: usize,
    pub k: usize,
    pub n: usize,
    pub bias: Option<&'a [f32]>,
    pub act: Act,
}

/// `y = act(x·W + b) (+ r)` over every leading row of `x [rows, k]`, into `y [rows, n]`.
pub fn dense(x: &[f32], lin: Linear, residual: Option<&[f32]>, y: &mut [f32], cx: Cx) {
    let Linear { w, ld, k, n, bias, act } = lin;
    let rows = x.len() / k;
    if let Some(own) = cx.own(ProductClass::Dense) {
        // Blocks of rows, at least 4 per thread where the rows allow (tiles of 8 rows).
        let per = rows.div_ceil(4 * rayon::current_num_threads()).next_multiple_of(8).clamp(8, 256);
        let seg = [Seg { a: 0, b: 0, k }];
        // ELU and the residual are fused into the kernel's store; other activations follow it
        // on the block while it is in cache.
        let fused = matches!(act, Act::None | Act::Elu);
        y[..rows * n].par_chunks_mut(per * n).enumerate().for_each(|(blk, yb)| {
            let m = yb.len() / n;
            let res = residual.map(|r| &r[blk * per * n..blk * per * n + m * n]);
            let epi = Epilogue { bias, elu: act == Act::Elu, residual: res.filter(|_| fused) };
            own.gemm(kernels::strided(x, &seg, m, (blk * per * k, k)), Rhs { data: w, ld, n }, epi, yb, |i| i * n);
            if !fused {
                act_residual(yb, act, res);
            }
        });
        return;
    }
    assert_eq!(ld, n, "the gemm-crate path reads unpacked weights");
    matmul(Dims { m: rows, n, k }, Mat::rows(x, k), Mat::rows(w, n), MatMut::rows(y, n), false, all_threads());
    epilogue(y, n, bias, act, residual);
}

/// The activation, then the residual, on `y` (bias already added), in the calling thread.
pub fn act_residual(y: &mut [f32], act: Act, residual: Option<&[f32]>) {
    act::apply_slice(act, y);
    if let Some(r) = residual {
        for (v, &rr) in y.iter_mut().zip(r) {
            *v += rr;
        }
    }
}

/// Bias, activation, residual on rows of width `n`.
pub fn epilogue(y: &mut [f32], n: usize, bias: Option<&[f32]>, act: Act, residual: Option<&[f32]>) {
    if bias.is_none() && act == Act::None && residual.is_none() {
        return;
    }
    let rows_per_chunk = (1 << 14) / n.max(1) + 1;
    y.par_chunks_mut(rows_per_chunk * n).enumerate().for_each(|(ci, chunk)| {
        let base = ci * rows_per_chunk * n;
        for (r, row) in chunk.chunks_mut(n).enumerate() {
            if let Some(b) = bias {
                for (v, &bb) in row.iter_mut().zip(b) {
                    *v += bb;
                }
            }
            act::apply_slice(act, row);
            if let Some(res) = residual {
                let off = base + r * n;
                for (v, &rr) in row.iter_mut().zip(&res[off..off + n]) {
                    *v += rr;
                }
            }
        }
    });
}

/// Sum of `f(x)` over `xs` with 16 independent partial sums (element `i` into lane `i % 16`,
/// lanes added in order at the end), in blocks of 16 so that it vectorises.
#[inline(always)]
fn lane_sum(xs: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0f32; 16];
    let blocks = xs.chunks_exact(16);
    let rest = blocks.remainder();
    for block in blocks {
        for l in 0..16 {
            acc[l] += f(block[l]);
        }
    }
    for (l, &v) in rest.iter().enumerate() {
        acc[l] += f(v);
    }
    acc.iter().sum()
}

/// LayerNorm of each row of width `c` (two passes: mean, then the population variance of the
/// centred values), then `act`.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn layer_norm_rows(x: &[f32], y: &mut [f32], c: usize, gamma: &[f32], beta: &[f32], eps: f32) {
    for (yr, xr) in y.chunks_mut(c).zip(x.chunks(c)) {
        let mean = lane_sum(xr, |v| v) / c as f32;
        let var = lane_sum(xr, |v| (v - mean) * (v - mean)) / c as f32;
        let inv = 1.0 / (var + eps).sqrt();
        // Zipped, so that there are no bounds checks and the loop vectorises.
        for (((y, &x), &g), &b) in yr.iter_mut().zip(xr).zip(gamma).zip(beta) {
            *y = (x - mean) * inv * g + b;
        }
    }
}

/// A LayerNorm's parameters: the scale and offset `[c]`, the variance epsilon, the activation
/// after it.
#[derive(Clone, Copy, Debug)]
pub struct Norm<'a> {
    pub gamma: &'a [f32],
    pub beta: &'a [f32],
    pub eps: f32,
    pub act: Act,
}

/// LayerNorm over rows of width `c` (population variance), then `act`, into `y`.
pub fn layer_norm(x: &[f32], c: usize, norm: Norm, y: &mut [f32]) {
    let Norm { gamma, beta, eps, act } = norm;
    y.par_chunks_mut(c * 64).zip(x.par_chunks(c * 64)).for_each(|(yo, xi)| {
        layer_norm_rows(xi, yo, c, gamma, beta, eps);
        act::apply_slice(act, yo);
    });
}
