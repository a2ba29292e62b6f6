// FG-MSA attention (MODEL.md section 7 step 6) on q, k, v [B,H,W,C] (head g owns channels
// g*d .. g*d+d-1), reference points pos [B,g,H,W,2] (component 0 column, 1 row) and the table
// rpe [T*T, g]. logit = (q·k) * d^-0.5 + bias, where bias bilinearly samples head g's T x T table
// (zero outside, integer pixel centres) at column ri - pos[j].1, row ci - pos[j].0.
// With `add_grid` the fourth input holds the offsets and the reference grid (c, r) is added
// here (the planner's fusion of AddRefGrid). One invocation per (batch item, head, query).

@group(0) @binding(0) var<uniform> P: DeformAttentionParams;
@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(2) var<storage, read> Q: array<st>;
@group(0) @binding(3) var<storage, read> Kt: array<st>;
@group(0) @binding(4) var<storage, read> V: array<st>;
@group(0) @binding(5) var<storage, read> Pos: array<st>;
@group(0) @binding(6) var<storage, read> Rpe: array<st>;

const MAXT: u32 = 256u;

@compute @workgroup_size(256)
fn deform_attention(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= P.total) { return; }
    let H = P.h;
    let W = P.w;
    let C = P.c;
    let G = P.heads;
    let T = i32(P.table);
    let scale = P.scale;
    let HW = H * W;
    let d = C / G;
    let i = idx % HW;
    let g = (idx / HW) % G;
    let b = idx / (HW * G);
    let ri = f32(i / W);
    let ci = f32(i % W);
    let qb = (b * HW + i) * C + g * d;

    var logit: array<f32, MAXT>;
    var mx = -3.0e38;
    for (var j = 0u; j < HW; j++) {
        let kb = (b * HW + j) * C + g * d;
        var s = 0.0;
        for (var e = 0u; e < d; e++) { s = fma(f32(Q[qb + e]), f32(Kt[kb + e]), s); }
        let pb = ((b * G + g) * HW + j) * 2u;
        var px = f32(Pos[pb]);
        var py = f32(Pos[pb + 1u]);
        if (P.add_grid != 0u) { px += f32(j % W); py += f32(j / W); }
        let smp = bilinear_at(ri - py, ci - px, T, T);
        var v = vec4<f32>(0.0);
        for (var k = 0; k < 4; k++) {
            if (smp.idx[k] >= 0) { v[k] = f32(Rpe[u32(smp.idx[k]) * G + g]); }
        }
        s = s * scale + bilerp(v, smp);
        logit[j] = s;
        mx = max(mx, s);
    }
    var sum = 0.0;
    for (var j = 0u; j < HW; j++) {
        let e = exp(logit[j] - mx);
        logit[j] = e;
        sum += e;
    }
    let inv = 1.0 / sum;
    for (var e = 0u; e < d; e++) {
        var o = 0.0;
        for (var j = 0u; j < HW; j++) { o = fma(logit[j], f32(V[(b * HW + j) * C + g * d + e]), o); }
        Y[qb + e] = st(o * inv);
    }
}
