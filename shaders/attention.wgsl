// Masked multi-head attention core (MODEL.md section 1, MHA) on projected q [G,N,h*d] and
// k, v [G,M,h*d] with 0/1 masks qmask [G,N] (optional) and kmask [G,M]. q is scaled by 1/sqrt(d);
// the mask is applied by literally adding -1e10 * (1 - qmask*kmask) in f32, so a row with no
// valid key becomes a uniform average over all M keys, exactly like the reference.
// `attention`: one invocation per (member, group, head, query); z = idx / per_z is the member of
// a batched dispatch (operands `*_zstride` apart), 0 otherwise. attention_subgroup.wgsl adds
// `attention_sg`, one subgroup per query, for adapters with subgroups.

@group(0) @binding(0) var<uniform> P: AttentionParams;
@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(2) var<storage, read> Q: array<st>;
@group(0) @binding(3) var<storage, read> Kt: array<st>;
@group(0) @binding(4) var<storage, read> V: array<st>;
@group(0) @binding(5) var<storage, read> QMask: array<st>;
@group(0) @binding(6) var<storage, read> KMask: array<st>;

const MAXM: u32 = 64u;

// One query row: where its q, its keys' and values' rows (key 0, `row` elements apart), its key
// mask and its output start, and its query-mask value.
struct Query { q: u32, k: u32, v: u32, km: u32, y: u32, row: u32, qm: f32 }

fn attention_query(idx0: u32) -> Query {
    let z = idx0 / P.per_z;
    let idx = idx0 % P.per_z;
    let N = P.n;
    let M = P.m;
    let d = P.d;
    let n = idx % N;
    let head = (idx / N) % P.heads;
    let g = idx / (N * P.heads);
    var a: Query;
    a.row = P.heads * d;
    a.q = P.q_base + z * P.q_zstride + (g * N + n) * a.row + head * d;
    a.k = P.k_base + z * P.k_zstride + g * M * a.row + head * d;
    a.v = P.v_base + z * P.v_zstride + g * M * a.row + head * d;
    a.km = P.km_base + z * P.km_zstride + g * M;
    a.y = P.y_base + z * P.y_zstride + (g * N + n) * a.row + head * d;
    a.qm = 1.0;
    if (P.has_qmask != 0u) { a.qm = f32(QMask[P.qm_base + z * P.qm_zstride + g * N + n]); }
    return a;
}

// The masked, scaled logit of key m.
fn attention_logit(a: Query, m: u32) -> f32 {
    let kb = a.k + m * a.row;
    var s = 0.0;
    for (var j = 0u; j < P.d; j++) { s = fma(f32(Q[a.q + j]) * P.scale, f32(Kt[kb + j]), s); }
    return s + -1.0e10 * (1.0 - a.qm * f32(KMask[a.km + m]));
}

@compute @workgroup_size(256)
fn attention(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx0 = linear_id(gid, nwg);
    if (idx0 >= P.total) { return; }
    let a = attention_query(idx0);
    let M = P.m;
    var logit: array<f32, MAXM>;
    var mx = -3.0e38;
    for (var m = 0u; m < M; m++) {
        let s = attention_logit(a, m);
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
    for (var j = 0u; j < P.d; j++) {
        var o = 0.0;
        for (var m = 0u; m < M; m++) { o = fma(logit[m], f32(V[a.v + m * a.row + j]), o); }
        Y[a.y + j] = st(o * inv);
    }
}
