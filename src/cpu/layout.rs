//! Data-movement and small elementwise ops: add with broadcast, slices, concatenation, spatial
//! windows, patchify, patch-merging gather, repeat, masks, max pooling, logits assembly. Each
//! writes every element of its output `out`.

use rayon::prelude::*;

/// `(outer, mid, inner)` of `shape` around `axis`.
pub fn split_at_axis(shape: &[usize], axis: usize) -> (usize, usize, usize) {
    (shape[..axis].iter().product(), shape[axis], shape[axis + 1..].iter().product())
}

/// `a + b`, `b` missing axis `broadcast` of `a`'s shape (or equal).
pub fn add(a: &[f32], a_shape: &[usize], b: &[f32], broadcast: Option<usize>, out: &mut [f32]) {
    match broadcast {
        None => {
            for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
                *o = x + y;
            }
        }
        Some(ax) => {
            let (outer, mid, inner) = split_at_axis(a_shape, ax);
            for o in 0..outer {
                let bo = &b[o * inner..(o + 1) * inner];
                for m in 0..mid {
                    let at = (o * mid + m) * inner;
                    for ((d, &x), &y) in out[at..at + inner].iter_mut().zip(&a[at..at + inner]).zip(bo) {
                        *d = x + y;
                    }
                }
            }
        }
    }
}

pub fn slice(x: &[f32], shape: &[usize], axis: usize, start: usize, len: usize, out: &mut [f32]) {
    let (outer, mid, inner) = split_at_axis(shape, axis);
    for o in 0..outer {
        out[o * len * inner..(o + 1) * len * inner]
            .copy_from_slice(&x[(o * mid + start) * inner..(o * mid + start + len) * inner]);
    }
}

pub fn concat(parts: &[(&[f32], &[usize])], axis: usize, out: &mut [f32]) {
    let (outer, _, inner) = split_at_axis(parts[0].1, axis);
    let mut at = 0;
    for o in 0..outer {
        for (x, s) in parts {
            let n = s[axis] * inner;
            out[at..at + n].copy_from_slice(&x[o * n..(o + 1) * n]);
            at += n;
        }
    }
}

/// `y[n,r,c] = x[n,r+top,c+left]` (zero outside) over `[..,H,W,C]`.
pub fn window(x: &[f32], shape: &[usize], top: isize, left: isize, h: usize, w: usize, out: &mut [f32]) {
    let k = shape.len();
    let (hi, wi, c) = (shape[k - 3], shape[k - 2], shape[k - 1]);
    let n: usize = shape[..k - 3].iter().product();
    out.fill(0.0);
    for img in 0..n {
        for r in 0..h {
            let sr = r as isize + top;
            if sr < 0 || sr >= hi as isize {
                continue;
            }
            for col in 0..w {
                let sc = col as isize + left;
                if sc < 0 || sc >= wi as isize {
                    continue;
                }
                let src = ((img * hi + sr as usize) * wi + sc as usize) * c;
                let dst = ((img * h + r) * w + col) * c;
                out[dst..dst + c].copy_from_slice(&x[src..src + c]);
            }
        }
    }
}

/// `[B,H,W,C] -> [B,H/p,W/p,p*p*C]`, features ordered `(i, j, c)`.
pub fn patchify(x: &[f32], shape: &[usize], p: usize, out: &mut [f32]) {
    let (b, h, w, c) = (shape[0], shape[1], shape[2], shape[3]);
    let (ho, wo) = (h / p, w / p);
    // One task per row of patches (`wo` patches of `p*p*c` values).
    out[..b * ho * wo * p * p * c].par_chunks_mut(wo * p * p * c).enumerate().for_each(|(row, dst_row)| {
        let (bi, r) = (row / ho, row % ho);
        for col in 0..wo {
            let dst = col * p * p * c;
            for i in 0..p {
                let src = ((bi * h + r * p + i) * w + col * p) * c;
                dst_row[dst + i * p * c..dst + (i + 1) * p * c].copy_from_slice(&x[src..src + p * c]);
            }
        }
    });
}

/// Patch-merging gather `[B,S,S,C] -> [B,S/2,S/2,4C]`: (0,0), (1,0), (0,1), (1,1).
pub fn merge_gather(x: &[f32], shape: &[usize], out: &mut [f32]) {
    let (b, s, c) = (shape[0], shape[1], shape[3]);
    let h = s / 2;
    for bi in 0..b {
        for r in 0..h {
            for col in 0..h {
                let dst = ((bi * h + r) * h + col) * 4 * c;
                for (q, (dr, dc)) in [(0, 0), (1, 0), (0, 1), (1, 1)].into_iter().enumerate() {
                    let src = ((bi * s + 2 * r + dr) * s + 2 * col + dc) * c;
                    out[dst + q * c..dst + (q + 1) * c].copy_from_slice(&x[src..src + c]);
                }
            }
        }
    }
}

/// `[B, rest] -> [B, n, rest]`.
pub fn repeat(x: &[f32], batch: usize, n: usize, out: &mut [f32]) {
    let per = x.len() / batch;
    for (i, dst) in out.chunks_mut(per).enumerate() {
        let b = i / n;
        dst.copy_from_slice(&x[b * per..(b + 1) * per]);
    }
}

/// `x[...,0] != 0` over features of width `f`.
pub fn step_mask(x: &[f32], f: usize, out: &mut [f32]) {
    for (o, r) in out.iter_mut().zip(x.chunks(f)) {
        *o = if r[0] != 0.0 { 1.0 } else { 0.0 };
    }
}

/// OR over rows of width `t` of a 0/1 mask.
pub fn any_valid(m: &[f32], t: usize, out: &mut [f32]) {
    for (o, r) in out.iter_mut().zip(m.chunks(t)) {
        *o = if r.iter().any(|&v| v != 0.0) { 1.0 } else { 0.0 };
    }
}

/// Rows of width `d` times a per-row mask.
pub fn mask_rows(x: &[f32], m: &[f32], d: usize, out: &mut [f32]) {
    for ((o, r), &mm) in out.chunks_mut(d).zip(x.chunks(d)).zip(m) {
        for (a, &v) in o.iter_mut().zip(r) {
            *a = v * mm;
        }
    }
}

pub fn max_pool(x: &[f32], shape: &[usize], axis: usize, out: &mut [f32]) {
    let (outer, mid, inner) = split_at_axis(shape, axis);
    out.fill(f32::NEG_INFINITY);
    for o in 0..outer {
        for m in 0..mid {
            for i in 0..inner {
                let v = x[(o * mid + m) * inner + i];
                let d = &mut out[o * inner + i];
                if v > *d {
                    *d = v;
                }
            }
        }
    }
}

/// `pos = off + (c, r)` over `[B,g,H,W,2]`.
pub fn add_ref_grid(off: &[f32], shape: &[usize], out: &mut [f32]) {
    let (h, w) = (shape[2], shape[3]);
    for (p, (v, o)) in out.chunks_mut(2).zip(off.chunks(2)).enumerate() {
        let (r, c) = ((p / w) % h, p % w);
        v[0] = o[0] + c as f32;
        v[1] = o[1] + r as f32;
    }
}

/// `occ, flow [B,8,H,W,2] -> [B,H,W,32]`, channel `4k + c`; one task per output row.
pub fn logits(occ: &[f32], flow: &[f32], shape: &[usize], out: &mut [f32]) {
    use rayon::prelude::*;
    let (b, k, h, w) = (shape[0], shape[1], shape[2], shape[3]);
    let px = h * w;
    out[..b * px * 4 * k].par_chunks_mut(w * 4 * k).enumerate().for_each(|(row, o)| {
        let (bi, r) = (row / h, row % h);
        for t in 0..k {
            let src = ((bi * k + t) * px + r * w) * 2;
            let (oc, fl) = (&occ[src..src + 2 * w], &flow[src..src + 2 * w]);
            for c in 0..w {
                let d = &mut o[c * 4 * k + 4 * t..][..4];
                d[0] = oc[2 * c];
                d[1] = oc[2 * c + 1];
                d[2] = fl[2 * c];
                d[3] = fl[2 * c + 1];
            }
        }
    });
}
