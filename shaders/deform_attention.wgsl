// FG-MSA attention (MODEL.md section 7 step 6) on q, k, v [B,H,W,C] (head g owns channels
// g*d .. g*d+d-1), reference points pos [B,g,H,W,2] (component 0 column, 1 row) and the table
// rpe [T*T, g]. logit = (q·k) * d^-0.5 + bias, where bias bilinearly samples head g's T x T table
// (zero outside, integer pixel centres) at column ri - pos[j].1, row ci - pos[j].0.
// With `add_grid` the fourth input holds the offsets and the reference grid (c, r) is added
// here (the planner's fusion of AddRefGrid). `deform_attention`: one invocation per (batch item,
// head, query); deform_attention_subgroup.wgsl adds `deform_attention_sg`, one subgroup per
// query, for adapters with subgroups.

@group(0) @binding(0) var<uniform> P: DeformAttentionParams;
@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(2) var<storage, read> Q: array<st>;
@group(0) @binding(3) var<storage, read> Kt: array<st>;
@group(0) @binding(4) var<storage, read> V: array<st>;
@group(0) @binding(5) var<storage, read> Pos: array<st>;
@group(0) @binding(6) var<storage, read> Rpe: array<st>;

const MAXT: u32 = 256u;

// One query: batch item, head, head size, its row and column, where its q (and its output) start.
struct Query { b: u32, g: u32, d: u32, ri: f32, ci: f32, q: u32 }

fn deform_query(idx: u32) -> Query {
    let HW = P.h * P.w;
    let i = idx % HW;
    var a: Query;
    a.g = (idx / HW) % P.heads;
    a.b = idx / (HW * P.heads);
    a.d = P.c / P.heads;
    a.ri = f32(i / P.w);
    a.ci = f32(i % P.w);
    a.q = (a.b * HW + i) * P.c + a.g * a.d;
    return a;
}

// Where key j's channels of the query's head start (in K and V).
fn deform_key(a: Query, j: u32) -> u32 { return (a.b * P.h * P.w + j) * P.c + a.g * a.d; }

// The logit of key j: scaled dot product plus the bilinearly sampled relative-position bias.
fn deform_logit(a: Query, j: u32) -> f32 {
    let kb = deform_key(a, j);
    var s = 0.0;
    for (var e = 0u; e < a.d; e++) { s = fma(f32(Q[a.q + e]), f32(Kt[kb + e]), s); }
    let pb = ((a.b * P.heads + a.g) * P.h * P.w + j) * 2u;
    var px = f32(Pos[pb]);
    var py = f32(Pos[pb + 1u]);
    if (P.add_grid != 0u) { px += f32(j % P.w); py += f32(j / P.w); }
    let T = i32(P.table);
    let smp = bilinear_at(a.ri - py, a.ci - px, T, T);
    var v = vec4<f32>(0.0);
    for (var k = 0; k < 4; k++) {
        if (smp.idx[k] >= 0) { v[k] = f32(Rpe[u32(smp.idx[k]) * P.heads + a.g]); }
    }
    return s * P.scale + bilerp(v, smp);
}

@compute @workgroup_size(256)
fn deform_attention(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= P.total) { return; }
    let a = deform_query(idx);
    let HW = P.h * P.w;
    var logit: array<f32, MAXT>;
    var mx = -3.0e38;
    for (var j = 0u; j < HW; j++) {
        let s = deform_logit(a, j);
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
    for (var e = 0u; e < a.d; e++) {
        var o = 0.0;
        for (var j = 0u; j < HW; j++) { o = fma(logit[j], f32(V[deform_key(a, j) + e]), o); }
        Y[a.q + e] = st(o * inv);
    }
}
