//! The matmul family (`shaders/matmul.wgsl`, `shaders/matmul_vec4.wgsl`): Dense (with a fused
//! residual Add, and batched over the members of a unit), TimeConv with pre-summed taps (phase z =
//! waypoint) and UpConv3x3 as four 2x2 phase convolutions (phase z = sub-pixel), all as one
//! implicit GEMM over [`GEMM_TILE`] workgroup tiles.

use super::{u, Cx, Dispatch, ViewOp, ALL_ROWS, DUMMY};
use crate::error::{Error, Result};
use crate::gpu::fuse::Unit;
use crate::gpu::kernels::{act_code, kernel_params, Kernel, GEMM_TILE};
use crate::model::{Act, Op};

kernel_params! {
    /// One implicit-GEMM dispatch. Rows `m` are pixels of an `hm x wm` grid (1 x 1 for dense
    /// rows), columns `n` output channels, depth `k = kh*kw*cin`; taps read input pixel
    /// `(r + tap/kw + pa - pad, c + tap%kw + pb - pad)`. Operands are strided views (`*_base`,
    /// rows per group `*_rpo`, group stride `*_outer`, row stride `*_ld`) with a stride per phase
    /// or batch member z (`*_zstride`); `up_mode` writes phase z = 2a+b to pixel (2r+a, 2c+b).
    /// `flags`: 1 bias, 2 residual (added after the activation).
    pub struct GemmParams {
        pub m: u32,
        pub n: u32,
        pub k: u32,
        pub cin: u32,
        pub hm: u32,
        pub wm: u32,
        pub kh: u32,
        pub kw: u32,
        pub pad: i32,
        pub up_mode: u32,
        pub act_kind: u32,
        pub act_scale: f32,
        pub flags: u32,
        pub x_base: u32,
        pub x_rpo: u32,
        pub x_outer: u32,
        pub x_ld: u32,
        pub x_zstride: u32,
        pub y_base: u32,
        pub y_rpo: u32,
        pub y_outer: u32,
        pub y_ld: u32,
        pub y_zstride: u32,
        pub r_base: u32,
        pub r_rpo: u32,
        pub r_outer: u32,
        pub r_ld: u32,
        pub r_zstride: u32,
        pub w_base: u32,
        pub w_zstride: u32,
        pub b_base: u32,
        pub b_zstride: u32,
    }
}

impl GemmParams {
    fn set_x(&mut self, v: &ViewOp) {
        (self.x_base, self.x_rpo, self.x_outer, self.x_ld, self.x_zstride) = (v.base, v.rpo, v.outer, v.ld, v.zstride);
    }
    fn set_y(&mut self, v: &ViewOp) {
        (self.y_base, self.y_rpo, self.y_outer, self.y_ld, self.y_zstride) = (v.base, v.rpo, v.outer, v.ld, v.zstride);
    }
    fn set_r(&mut self, v: &ViewOp) {
        (self.r_base, self.r_rpo, self.r_outer, self.r_ld, self.r_zstride) = (v.base, v.rpo, v.outer, v.ld, v.zstride);
    }
    fn contiguous(ld: usize) -> Result<ViewOp> {
        Ok(ViewOp { binding: DUMMY, base: 0, rpo: ALL_ROWS, outer: 0, ld: u(ld)?, zstride: 0 })
    }
    fn act(&mut self, a: Act) {
        let (k, s) = act_code(a);
        self.act_kind = k;
        self.act_scale = s;
    }
    fn aligned4(&self) -> bool {
        [self.x_base, self.x_outer, self.x_ld, self.x_zstride, self.w_base, self.w_zstride].iter().all(|v| v.is_multiple_of(4))
    }
}

/// The GEMM variant: register-only on software adapters; on GPUs the tiled one, with vec4
/// loads when channels and view strides are multiples of 4.
fn kernel_for(cx: &Cx, p: &GemmParams) -> Kernel {
    if cx.limits.coop.is_some() {
        Kernel::GemmCoop
    } else if cx.limits.direct_gemm {
        Kernel::GemmDirect
    } else if p.cin.is_multiple_of(4) && p.n.is_multiple_of(4) && p.aligned4() {
        Kernel::GemmVec4
    } else {
        Kernel::Gemm
    }
}

fn grid(cx: &Cx, m: usize, n: usize, z: usize) -> Result<[u32; 3]> {
    let (bm, bn) = match cx.limits.coop {
        Some(c) => (c.tile() as usize, c.tile() as usize),
        None => (GEMM_TILE.bm as usize, GEMM_TILE.bn as usize),
    };
    Ok([u(n.div_ceil(bn))?, u(m.div_ceil(bm))?, u(z)?])
}

/// Most output-row tiles one dispatch may have (the y workgroup count limit).
const MAX_ROWS: usize = 65535 * 16;

pub(crate) fn lower(cx: &Cx, unit: &Unit) -> Result<Vec<Dispatch>> {
    let node0 = unit.members[0].node;
    let node = &cx.g.nodes[node0];
    match &node.op {
        Op::Dense { act, bias, residual } => dense(cx, unit, *act, *bias, *residual),
        Op::TimeConv { act, residual } => time_conv(cx, node0, *act, *residual),
        Op::UpConv3x3 { act } => up_conv(cx, node0, *act),
        other => Err(Error::Internal(format!("gemm: cannot lower {other:?}"))),
    }
}

/// Dense `act(x·W + b) (+ r)`: one dispatch per chunk of rows for a lone contiguous member;
/// one dispatch with z = member for a batch, or with strided views, which are never chunked.
fn dense(cx: &Cx, unit: &Unit, act: Act, bias: bool, residual: bool) -> Result<Vec<Dispatch>> {
    let g = cx.g;
    let m0 = &unit.members[0];
    let node = &g.nodes[m0.node];
    let xs = cx.shape(node.inputs[0]);
    let k = *xs.last().unwrap();
    let n = *cx.shape(node.output).last().unwrap();
    let rows = super::numel(xs) / k;
    let out_of = |m: &crate::gpu::fuse::Member| m.add.map_or(g.nodes[m.node].output, |a| g.nodes[a.node].output);
    let res_of = |m: &crate::gpu::fuse::Member| -> Option<usize> {
        let nd = &g.nodes[m.node];
        match m.add {
            Some(a) => Some(a.other),
            None if residual => Some(nd.inputs[2 + bias as usize]),
            None => None,
        }
    };
    let has_res = res_of(m0).is_some();
    let mut p = GemmParams { n: u(n)?, k: u(k)?, cin: u(k)?, hm: 1, wm: 1, kh: 1, kw: 1, ..Default::default() };
    p.act(act);
    p.flags = (bias as u32) | ((has_res as u32) << 1);
    let strided = unit.members.len() > 1
        || [Some(node.inputs[0]), Some(out_of(m0)), res_of(m0)].into_iter().flatten().any(|t| cx.fusion.loc[t].is_view());
    if !strided {
        let per = [cx.elem() * k as u64, cx.elem() * n as u64, cx.elem() * n as u64];
        let mut v = vec![];
        for r in cx.chunks(rows, &per, MAX_ROWS, &node.label)? {
            let mut q = p;
            q.m = u(r.len())?;
            q.set_x(&GemmParams::contiguous(k)?);
            q.set_y(&GemmParams::contiguous(n)?);
            q.set_r(&GemmParams::contiguous(n)?);
            let bias_b = if bias { cx.whole(node.inputs[2]) } else { DUMMY };
            let res_b = match res_of(m0) {
                Some(t) => cx.part(t, &r, per[2]),
                None => DUMMY,
            };
            v.push(Dispatch::new(
                kernel_for(cx, &q),
                &q,
                cx.part(out_of(m0), &r, per[1]),
                vec![cx.part(node.inputs[0], &r, per[0]), cx.whole(node.inputs[1]), bias_b, res_b],
                grid(cx, r.len(), n, 1)?,
            ));
        }
        return Ok(v);
    }
    let x = cx.input_view(unit, 0)?;
    let w = cx.input_view(unit, 1)?;
    let y = cx.members_view(unit, out_of)?;
    let b = if bias { Some(cx.input_view(unit, 2)?) } else { None };
    // Members of one batch all have a residual or none has (fusion's batch key).
    let r = if has_res { Some(cx.members_view(unit, |m| res_of(m).expect("every member has a residual"))?) } else { None };
    if rows > MAX_ROWS
        || [Some(&x), Some(&w), Some(&y), b.as_ref(), r.as_ref()]
            .into_iter()
            .flatten()
            .any(|v| v.binding.size > cx.limits.max_binding)
    {
        return Err(Error::DeviceLimits(format!("step `{}`: a strided operand exceeds the binding limit", node.label)));
    }
    p.m = u(rows)?;
    p.set_x(&x);
    p.set_y(&y);
    p.w_base = w.base;
    p.w_zstride = w.zstride;
    if let Some(b) = &b {
        p.b_base = b.base;
        p.b_zstride = b.zstride;
    }
    if let Some(r) = &r {
        p.set_r(r);
    }
    Ok(vec![Dispatch::new(
        kernel_for(cx, &p),
        &p,
        y.binding,
        vec![x.binding, w.binding, b.map_or(DUMMY, |b| b.binding), r.map_or(DUMMY, |r| r.binding)],
        grid(cx, rows, n, unit.members.len())?,
    )])
}

/// TimeConv: x `[L,H,W,C]` -> y `[L,8,H,W,Co]`, the 8 waypoints are phases z with taps z.
fn time_conv(cx: &Cx, node_i: usize, act: Act, residual: bool) -> Result<Vec<Dispatch>> {
    let node = &cx.g.nodes[node_i];
    let xs = cx.shape(node.inputs[0]);
    let nd = xs.len();
    let (h, w, c) = (xs[nd - 3], xs[nd - 2], xs[nd - 1]);
    let l = super::numel(&xs[..nd - 3]);
    let co = *cx.shape(node.output).last().unwrap();
    let phases = cx.shape(node.inputs[1])[0];
    let per = [cx.elem() * (h * w * c) as u64, cx.elem() * (phases * h * w * co) as u64];
    let mut v = vec![];
    for r in cx.chunks(l, &per, MAX_ROWS / (h * w).max(1), &node.label)? {
        let m = r.len() * h * w;
        let mut p = GemmParams { m: u(m)?, n: u(co)?, k: u(c)?, cin: u(c)?, hm: 1, wm: 1, kh: 1, kw: 1, ..Default::default() };
        p.act(act);
        p.flags = 1 | ((residual as u32) << 1);
        p.set_x(&GemmParams::contiguous(c)?);
        let y = ViewOp {
            binding: DUMMY,
            base: 0,
            rpo: u(h * w)?,
            outer: u(phases * h * w * co)?,
            ld: u(co)?,
            zstride: u(h * w * co)?,
        };
        p.set_y(&y);
        p.set_r(&y);
        p.w_zstride = u(c * co)?;
        let res_b = if residual { cx.part(node.inputs[3], &r, per[1]) } else { DUMMY };
        v.push(Dispatch::new(
            kernel_for(cx, &p),
            &p,
            cx.part(node.output, &r, per[1]),
            vec![cx.part(node.inputs[0], &r, per[0]), cx.whole(node.inputs[1]), cx.whole(node.inputs[2]), res_b],
            grid(cx, m, co, phases)?,
        ));
    }
    Ok(v)
}

/// Nearest Up2 + 3x3 conv as four 2x2 phase convolutions on the low-resolution map.
fn up_conv(cx: &Cx, node_i: usize, act: Act) -> Result<Vec<Dispatch>> {
    let node = &cx.g.nodes[node_i];
    let xs = cx.shape(node.inputs[0]);
    let nd = xs.len();
    let (h, w, c) = (xs[nd - 3], xs[nd - 2], xs[nd - 1]);
    let l = super::numel(&xs[..nd - 3]);
    let co = *cx.shape(node.output).last().unwrap();
    let per = [cx.elem() * (h * w * c) as u64, cx.elem() * (4 * h * w * co) as u64];
    let mut v = vec![];
    for r in cx.chunks(l, &per, MAX_ROWS / (h * w).max(1), &node.label)? {
        let m = r.len() * h * w;
        let mut p = GemmParams {
            m: u(m)?,
            n: u(co)?,
            k: u(4 * c)?,
            cin: u(c)?,
            hm: u(h)?,
            wm: u(w)?,
            kh: 2,
            kw: 2,
            pad: 1,
            up_mode: 1,
            flags: 1,
            ..Default::default()
        };
        p.act(act);
        p.set_x(&GemmParams::contiguous(c)?);
        p.set_y(&GemmParams::contiguous(co)?);
        p.w_zstride = u(4 * c * co)?;
        v.push(Dispatch::new(
            kernel_for(cx, &p),
            &p,
            cx.part(node.output, &r, per[1]),
            vec![cx.part(node.inputs[0], &r, per[0]), cx.whole(node.inputs[1]), cx.whole(node.inputs[2]), DUMMY],
            grid(cx, m, co, 4)?,
        ));
    }
    Ok(v)
}
