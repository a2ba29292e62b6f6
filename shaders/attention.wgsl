// Masked multi-head attention core (MODEL.md section 1, MHA) on projected q [G,N,h*d] and
// k, v [G,M,h*d] with 0/1 masks qmask [G,N] (optional) and kmask [G,M]. q is scaled by 1/sqrt(d);
// the mask is applied by literally adding -1e10 * (1 - qmask*kmask) in f32, so a row with no
// valid key becomes a uniform average over all M keys, exactly like the reference.
// One invocation per (member, group, head, query); z = idx / per_z is the member of a batched
// dispatch (operands `*_zstride` apart), 0 otherwise.

@group(0) @binding(0) var<uniform> P: AttentionParams;
@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(2) var<storage, read> Q: array<st>;
@group(0) @binding(3) var<storage, read> Kt: array<st>;
@group(0) @binding(4) var<storage, read> V: array<st>;
@group(0) @binding(5) var<storage, read> QMask: array<st>;
@group(0) @binding(6) var<storage, read> KMask: array<st>;

const MAXM: u32 = 64u;

@compute @workgroup_size(256)
fn attention(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx0 = linear_id(gid, nwg);
    if (idx0 >= P.total) { return; }
    let z = idx0 / P.per_z;
    let idx = idx0 % P.per_z;
    let N = P.n;
    let M = P.m;
    let heads = P.heads;
    let d = P.d;
    let n = idx % N;
    let head = (idx / N) % heads;
    let g = idx / (N * heads);
    let w = heads * d;
    let qb = P.q_base + z * P.q_zstride + (g * N + n) * w + head * d;
    let kb0 = P.k_base + z * P.k_zstride;
    let vb0 = P.v_base + z * P.v_zstride;
    let km0 = P.km_base + z * P.km_zstride;
    var qm = 1.0;
    if (P.has_qmask != 0u) { qm = f32(QMask[P.qm_base + z * P.qm_zstride + g * N + n]); }

    var logit: array<f32, MAXM>;
    var mx = -3.0e38;
    for (var m = 0u; m < M; m++) {
        let kb = kb0 + (g * M + m) * w + head * d;
        var s = 0.0;
        for (var j = 0u; j < d; j++) { s = fma(f32(Q[qb + j]) * P.scale, f32(Kt[kb + j]), s); }
        s = s + -1.0e10 * (1.0 - qm * f32(KMask[km0 + g * M + m]));
        logit[m] = s;
        mx = max(mx, s);
    }
    var sum = 0.0;
    for (var m = 0u; m < M; m++) {
        let e = exp(logit[m] - mx);
        logit[m] = e;
        sum += e;
    }
    let inv = 1.0 / sum;
    let yb = P.y_base + z * P.y_zstride + (g * N + n) * w + head * d;
    for (var j = 0u; j < d; j++) {
        var o = 0.0;
        for (var m = 0u; m < M; m++) { o = fma(logit[m], f32(V[vb0 + (g * M + m) * w + head * d + j]), o); }
        Y[yb + j] = st(o * inv);
    }
}
