// LayerNorm over the last axis (two-pass mean and population variance, in f32), then an
// activation, then optionally a residual add (a LayerNorm followed by an Add, fused by the
// planner). One workgroup of 64 invocations per row. Input, output and residual are strided
// views (common.wgsl `view_row`) so that slices and concatenation slots are read and written in
// place; z = row / rows_per_z selects the member of a batched dispatch (per-member gamma/beta).
// `layer_norm` reduces through workgroup memory; layer_norm_subgroup.wgsl adds `layer_norm_sg`,
// the same kernel with subgroup sums, for adapters with subgroups.

@group(0) @binding(0) var<uniform> P: LayerNormParams;
@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(2) var<storage, read> X: array<st>;
@group(0) @binding(3) var<storage, read> Gamma: array<st>;
@group(0) @binding(4) var<storage, read> Beta: array<st>;
@group(0) @binding(5) var<storage, read> R: array<st>;

const LN_THREADS: u32 = 64u;
var<workgroup> red: array<f32, 64>;

fn reduce_sum(lid: u32, v: f32) -> f32 {
    red[lid] = v;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if (lid < s) { red[lid] += red[lid + s]; }
        workgroupBarrier();
    }
    let total = red[0];
    workgroupBarrier();
    return total;
}

struct Row { x: u32, y: u32, r: u32, g: u32, b: u32 }

fn ln_row(row: u32) -> Row {
    let z = row / P.rows_per_z;
    let w = row % P.rows_per_z;
    var o: Row;
    o.x = view_row(P.x_base + z * P.x_zstride, P.x_rpo, P.x_outer, P.x_ld, w);
    o.y = view_row(P.y_base + z * P.y_zstride, P.y_rpo, P.y_outer, P.y_ld, w);
    o.r = view_row(P.r_base + z * P.r_zstride, P.r_rpo, P.r_outer, P.r_ld, w);
    o.g = P.g_base + z * P.g_zstride;
    o.b = P.b_base + z * P.b_zstride;
    return o;
}

fn ln_store(o: Row, i: u32, v: f32) {
    var y = act(v, P.act_kind, P.act_scale);
    if ((P.flags & 1u) != 0u) { y = y + f32(R[o.r + i]); }
    Y[o.y + i] = st(y);
}

@compute @workgroup_size(64, 1, 1)
fn layer_norm(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let row = wg.x + wg.y * nwg.x;
    if (row >= P.rows) { return; } // uniform per workgroup
    let o = ln_row(row);
    let C = P.c;
    var s = 0.0;
    for (var i = lid; i < C; i += LN_THREADS) { s += f32(X[o.x + i]); }
    let mean = reduce_sum(lid, s) / f32(C);
    var s2 = 0.0;
    for (var i = lid; i < C; i += LN_THREADS) { let d = f32(X[o.x + i]) - mean; s2 += d * d; }
    let variance = reduce_sum(lid, s2) / f32(C);
    let inv = 1.0 / sqrt(variance + P.eps);
    for (var i = lid; i < C; i += LN_THREADS) {
        ln_store(o, i, (f32(X[o.x + i]) - mean) * inv * f32(Gamma[o.g + i]) + f32(Beta[o.b + i]));
    }
}
