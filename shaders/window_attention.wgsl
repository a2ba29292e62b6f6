// Swin (shifted-)window attention, MODEL.md section 5 steps 2-5, on qkv [B,S,S,3C] (channels
// [q | k | v], heads head*d + j) with the relative-position table [225, heads]. One workgroup per
// (window, head, batch item) of 64 invocations, keys and values of the window in workgroup
// memory: `window_attention` has one invocation per token of the 8x8 window;
// window_attention_subgroup.wgsl adds `window_attention_sg`, one subgroup per token, for adapters
// with subgroups. The cyclic shift and the window partition are index arithmetic: token (y, x) of
// window (wr, wc) sits at (8wr+y, 8wc+x) of the shifted map, i.e. at ((8wr+y+s) mod S,
// (8wc+x+s) mod S) of the unshifted one, where its output is written back.

@group(0) @binding(0) var<uniform> P: WindowAttentionParams;
@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(2) var<storage, read> QKV: array<st>;
@group(0) @binding(3) var<storage, read> Rpe: array<st>;

const WIN: u32 = 8u;
const TOK: u32 = 64u;
const MAXD: u32 = 32u;

var<workgroup> Ks: array<f32, 2048>; // [TOK][MAXD]
var<workgroup> Vs: array<f32, 2048>;

// Shift-mask region of a shifted-map coordinate: 0 below S-8, 1 below S-s, else 2.
fn region(v: u32, S: u32, shift: u32) -> u32 {
    if (v < S - WIN) { return 0u; }
    if (v < S - shift) { return 1u; }
    return 2u;
}

// The workgroup's window: head, window index, batch item, head size.
struct Window { head: u32, win: u32, b: u32, d: u32 }

fn window_of(wg: vec3<u32>) -> Window {
    var w: Window;
    w.head = wg.x % P.heads;
    w.win = wg.x / P.heads;
    w.b = wg.y;
    w.d = P.c / P.heads;
    return w;
}

// Token t of the window: its row and column in the shifted map, its index in the unshifted one.
fn window_row(w: Window, t: u32) -> u32 { return (w.win / (P.side / WIN)) * WIN + t / WIN; }
fn window_col(w: Window, t: u32) -> u32 { return (w.win % (P.side / WIN)) * WIN + t % WIN; }
fn window_token(w: Window, t: u32) -> u32 {
    let S = P.side;
    return w.b * S * S + ((window_row(w, t) + P.shift) % S) * S + (window_col(w, t) + P.shift) % S;
}

// Stage token t's key and value in workgroup memory (one invocation per token, then a barrier).
fn window_stage(w: Window, t: u32) {
    let base = window_token(w, t) * 3u * P.c + w.head * w.d;
    for (var j = 0u; j < w.d; j++) {
        Ks[t * MAXD + j] = f32(QKV[base + P.c + j]);
        Vs[t * MAXD + j] = f32(QKV[base + 2u * P.c + j]);
    }
}

// Token i's scaled query.
fn window_query(w: Window, i: u32) -> array<f32, MAXD> {
    let base = window_token(w, i) * 3u * P.c + w.head * w.d;
    var q: array<f32, MAXD>;
    for (var j = 0u; j < w.d; j++) { q[j] = f32(QKV[base + j]) * P.scale; }
    return q;
}

// The logit of query i (values q) for key t: dot product, relative-position bias, shift mask.
fn window_logit(w: Window, i: u32, q: ptr<function, array<f32, MAXD>>, t: u32) -> f32 {
    var s = 0.0;
    for (var j = 0u; j < w.d; j++) { s = fma((*q)[j], Ks[t * MAXD + j], s); }
    let idx = u32((i32(i / WIN) - i32(t / WIN) + 7) * 15 + (i32(i % WIN) - i32(t % WIN) + 7));
    s = s + f32(Rpe[idx * P.heads + w.head]);
    if (P.shift > 0u) {
        let S = P.side;
        let label_i = 3u * region(window_row(w, i), S, P.shift) + region(window_col(w, i), S, P.shift);
        let label_t = 3u * region(window_row(w, t), S, P.shift) + region(window_col(w, t), S, P.shift);
        if (label_t != label_i) { s = s + -100.0; }
    }
    return s;
}

@compute @workgroup_size(64)
fn window_attention(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) i: u32) {
    let w = window_of(wg);
    var q = window_query(w, i);
    window_stage(w, i);
    workgroupBarrier();

    var logit: array<f32, TOK>;
    var mx = -3.0e38;
    for (var t = 0u; t < TOK; t++) {
        let s = window_logit(w, i, &q, t);
        logit[t] = s;
        mx = max(mx, s);
    }
    var sum = 0.0;
    for (var t = 0u; t < TOK; t++) {
        let e = exp(logit[t] - mx);
        logit[t] = e;
        sum += e;
    }
    let inv = 1.0 / sum;
    let out = window_token(w, i) * P.c + w.head * w.d;
    for (var j = 0u; j < w.d; j++) {
        var o = 0.0;
        for (var t = 0u; t < TOK; t++) { o = fma(logit[t], Vs[t * MAXD + j], o); }
        Y[out + j] = st(o * inv);
    }
}
