// Shared by every kernel family (appended to each module after the storage aliases `st` / `st4`
// and the family's parameter structs, which Rust generates from the same definitions it fills
// in: see `kernel_params!` in src/gpu/kernels.rs). Kernels load `f32(X[i])` and store `st(v)`:
// storage is f32 or f16, every computation is f32.

// A linear invocation index for 1-D kernels of 256 invocations per workgroup whose workgroup
// count was split over x and y (the per-dimension limit is 65535).
fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 { return gid.x + gid.y * nwg.x * 256u; }

// Element offset of row `row` of a strided view (rows of `ld` elements, `rpo` rows per group,
// groups `outer` elements apart, starting at `base`): slices and concatenation slots of a larger
// tensor read and written in place. A contiguous tensor is base 0, rpo 0xffffffff, ld = row length.
fn view_row(base: u32, rpo: u32, outer: u32, ld: u32, row: u32) -> u32 {
    return base + (row / rpo) * outer + (row % rpo) * ld;
}

// tanh without overflow for large |x|.
fn tanh_safe(x: f32) -> f32 {
    let e = exp(-2.0 * abs(x));
    let t = (1.0 - e) / (1.0 + e);
    return select(-t, t, x >= 0.0);
}

// Fused activations: GELU-tanh, ELU, scale*tanh, else none (ACT_NONE). The `ACT_*` codes are
// generated, with the Rust constants the planner fills in, from `act_codes!` in
// src/gpu/kernels.rs and put before this file in every module.
fn act(x: f32, kind: u32, scale: f32) -> f32 {
    switch kind {
        case ACT_GELU: { return 0.5 * x * (1.0 + tanh_safe(0.7978845608 * (x + 0.044715 * x * x * x))); }
        case ACT_ELU: { if (x > 0.0) { return x; } return exp(x) - 1.0; }
        case ACT_TANH: { return scale * tanh_safe(x); }
        default: { return x; }
    }
}

// The bilinear sampler of MODEL.md section 1 (x = column, y = row, integer pixel centres, zero
// outside), in TensorFlow's formulation: pad one ring of zeros, shift by one, clamp the corner,
// clamp the fraction, then two lerps. `idx` holds the four corners' flat indices (row * w + col)
// in the unpadded image, or -1 where a corner falls on the zero ring.
struct Bilinear { idx: vec4<i32>, ax: f32, ay: f32 }

fn bilinear_at(x: f32, y: f32, h: i32, w: i32) -> Bilinear {
    let qx = x + 1.0;
    let qy = y + 1.0;
    let fx = clamp(floor(qx), 0.0, f32(w + 2 - 2));
    let fy = clamp(floor(qy), 0.0, f32(h + 2 - 2));
    var out: Bilinear;
    out.ax = clamp(qx - fx, 0.0, 1.0);
    out.ay = clamp(qy - fy, 0.0, 1.0);
    let px = i32(fx) - 1;
    let py = i32(fy) - 1;
    let cols = vec4<i32>(px, px + 1, px, px + 1);
    let rows = vec4<i32>(py, py, py + 1, py + 1);
    for (var k = 0; k < 4; k++) {
        let ok = cols[k] >= 0 && cols[k] < w && rows[k] >= 0 && rows[k] < h;
        out.idx[k] = select(-1, rows[k] * w + cols[k], ok);
    }
    return out;
}

// Combine the four corner values (v00 top-left, v01 top-right, v10, v11) the way TF does.
fn bilerp(v: vec4<f32>, s: Bilinear) -> f32 {
    let top = v.x + s.ax * (v.y - v.x);
    let bottom = v.z + s.ax * (v.w - v.z);
    return top + s.ay * (bottom - top);
}
