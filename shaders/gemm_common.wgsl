// Shared by the GEMM kernels (matmul.wgsl, matmul_vec4.wgsl): the parameter block (`GemmParams`,
// generated from src/gpu/lower/gemm.rs), the output, bias and residual bindings, the per-phase
// set-up and the fused epilogue. The input bindings differ (scalar or vec4) and stay in each file.
//
// One implicit GEMM serves four ops. Row m of the product is pixel (l, r, c) of an hm x wm grid;
// column k = tap*cin + ci reads input pixel (r + tap/kw + pa - pad, c + tap%kw + pb - pad),
// zero outside; z = workgroup_id.z selects a phase:
//   * Dense      1x1 grid per row, one phase (or z = batch member of a batched dense)
//   * TimeConv   pre-summed taps, z = waypoint: weights z*w_zstride, output through the y view
//   * UpConv3x3  four 2x2 phase convs, z = 2a+b writes pixel (2r+a, 2c+b) of the 2hm x 2wm map
// Operands are strided views (common.wgsl `view_row`), each with a per-phase stride.

@group(0) @binding(0) var<uniform> P: GemmParams;
@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(4) var<storage, read> Bias: array<st>;
@group(0) @binding(5) var<storage, read> R: array<st>;

// Phase z: the sub-pixel shift (up mode) and the weight offset.
struct Phase { z: u32, pa: i32, pb: i32, w_off: u32, x_base: u32 }

fn gemm_phase(z: u32) -> Phase {
    var ph: Phase;
    ph.z = z;
    ph.pa = 0;
    ph.pb = 0;
    if (P.up_mode != 0u) { ph.pa = i32(z >> 1u); ph.pb = i32(z & 1u); }
    ph.w_off = P.w_base + z * P.w_zstride;
    ph.x_base = P.x_base + z * P.x_zstride;
    return ph;
}

// Element offset in X of input pixel (l, rr, cc) of the hm x wm grid, channel 0.
fn gemm_x_pixel(ph: Phase, l: u32, rr: u32, cc: u32) -> u32 {
    return view_row(ph.x_base, P.x_rpo, P.x_outer, P.x_ld, (l * P.hm + rr) * P.wm + cc);
}

// The A element (m, k) of the implicit GEMM, 0 outside the input map.
fn gemm_a_index(ph: Phase, m: u32, k: u32) -> i32 {
    let hw = P.hm * P.wm;
    let l = m / hw;
    let rem = m % hw;
    let r = i32(rem / P.wm);
    let c = i32(rem % P.wm);
    let tap = k / P.cin;
    let ci = k % P.cin;
    let rr = r + i32(tap / P.kw) + ph.pa - P.pad;
    let cc = c + i32(tap % P.kw) + ph.pb - P.pad;
    if (rr < 0 || rr >= i32(P.hm) || cc < 0 || cc >= i32(P.wm)) { return -1; }
    return i32(gemm_x_pixel(ph, l, u32(rr), u32(cc)) + ci);
}

// Offsets of output row m in Y (x) and in the residual R (y).
fn gemm_out_rows(ph: Phase, m: u32) -> vec2<u32> {
    if (P.up_mode != 0u) {
        let hw = P.hm * P.wm;
        let l = m / hw;
        let r = (m % hw) / P.wm;
        let c = (m % hw) % P.wm;
        let px = (l * 2u * P.hm + 2u * r + u32(ph.pa)) * 2u * P.wm + 2u * c + u32(ph.pb);
        return vec2<u32>(P.y_base + px * P.y_ld, 0u);
    }
    let y = view_row(P.y_base + ph.z * P.y_zstride, P.y_rpo, P.y_outer, P.y_ld, m);
    let r = view_row(P.r_base + ph.z * P.r_zstride, P.r_rpo, P.r_outer, P.r_ld, m);
    return vec2<u32>(y, r);
}

// The fused epilogue: bias, activation, then residual, stored at column n of output row `rows`.
fn gemm_store(ph: Phase, rows: vec2<u32>, n: u32, acc: f32) {
    var v = acc;
    if ((P.flags & 1u) != 0u) { v = v + f32(Bias[P.b_base + ph.z * P.b_zstride + n]); }
    v = act(v, P.act_kind, P.act_scale);
    if ((P.flags & 2u) != 0u) { v = v + f32(R[rows.y + n]); }
    Y[rows.x + n] = st(v);
}
