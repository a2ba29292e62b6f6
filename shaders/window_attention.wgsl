// Swin (shifted-)window attention, MODEL.md section 5 steps 2-5, on qkv [B,S,S,3C] (channels
// [q | k | v], heads head*d + j) with the relative-position table [225, heads]. One workgroup per
// (window, head, batch item): 64 invocations, one per token of the 8x8 window, keys and values of
// the window in workgroup memory. The cyclic shift and the window partition are index arithmetic:
// token (y, x) of window (wr, wc) sits at (8wr+y, 8wc+x) of the shifted map, i.e. at
// ((8wr+y+s) mod S, (8wc+x+s) mod S) of the unshifted one, where its output is written back.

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

@compute @workgroup_size(64)
fn window_attention(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) i: u32) {
    let S = P.side;
    let C = P.c;
    let heads = P.heads;
    let shift = P.shift;
    let scale = P.scale;
    let d = C / heads;
    let nw = S / WIN;
    let head = wg.x % heads;
    let win = wg.x / heads;
    let b = wg.y;
    let sr = (win / nw) * WIN + i / WIN;
    let sc = (win % nw) * WIN + i % WIN;
    let tok = b * S * S + ((sr + shift) % S) * S + (sc + shift) % S;
    let base = tok * 3u * C + head * d;

    var q: array<f32, MAXD>;
    for (var j = 0u; j < d; j++) {
        q[j] = f32(QKV[base + j]) * scale;
        Ks[i * MAXD + j] = f32(QKV[base + C + j]);
        Vs[i * MAXD + j] = f32(QKV[base + 2u * C + j]);
    }
    workgroupBarrier();

    let yi = i32(i / WIN);
    let xi = i32(i % WIN);
    let label_i = 3u * region(sr, S, shift) + region(sc, S, shift);
    var logit: array<f32, TOK>;
    var mx = -3.0e38;
    for (var t = 0u; t < TOK; t++) {
        var s = 0.0;
        for (var j = 0u; j < d; j++) { s = fma(q[j], Ks[t * MAXD + j], s); }
        let yj = i32(t / WIN);
        let xj = i32(t % WIN);
        let idx = u32((yi - yj + 7) * 15 + (xi - xj + 7));
        s = s + f32(Rpe[idx * heads + head]);
        if (shift > 0u) {
            let tr = (win / nw) * WIN + t / WIN;
            let tc = (win % nw) * WIN + t % WIN;
            let label_t = 3u * region(tr, S, shift) + region(tc, S, shift);
            if (label_t != label_i) { s = s + -100.0; }
        }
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
    let out = tok * C + head * d;
    for (var j = 0u; j < d; j++) {
        var o = 0.0;
        for (var t = 0u; t < TOK; t++) { o = fma(logit[t], Vs[t * MAXD + j], o); }
        Y[out + j] = st(o * inv);
    }
}
