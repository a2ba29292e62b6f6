// The implicit GEMM of gemm_common.wgsl, two ways. `gemm`: workgroup-memory tiles of BM x BK
// (A) and BK x BN (B) per K step, TM x TN outputs per invocation (GPUs). `gemm_direct`: the
// same product and the same BM x BN output tile per workgroup from registers only, operands
// read straight from the storage buffers (software adapters such as lavapipe, where barriers are
// expensive and there is no on-chip memory to stage tiles in). BM, BN, BK are pipeline
// overrides, fed from `GEMM_TILE` in src/gpu/kernels.rs; the per-invocation blocks are fixed.

@group(0) @binding(2) var<storage, read> X: array<st>;
@group(0) @binding(3) var<storage, read> Wt: array<st>;

override BM: u32;
override BN: u32;
override BK: u32;
override A_TILE: u32 = BM * BK;
override B_TILE: u32 = BK * BN;
const TM: u32 = 4u;
const TN: u32 = 4u;

var<workgroup> As: array<f32, A_TILE>; // [BK][BM]
var<workgroup> Bs: array<f32, B_TILE>; // [BK][BN]

@compute @workgroup_size(BN / TN, BM / TM, 1)
fn gemm(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let ph = gemm_phase(wg.z);
    let tx = lid3.x;
    let ty = lid3.y;
    let sx = BN / TN;
    let sy = BM / TM;
    let lid = ty * sx + tx;
    let threads = sx * sy;
    let m0 = wg.y * BM;
    let n0 = wg.x * BN;

    var acc: array<array<f32, TN>, TM>;
    for (var i = 0u; i < TM; i++) { for (var j = 0u; j < TN; j++) { acc[i][j] = 0.0; } }

    for (var k0 = 0u; k0 < P.k; k0 += BK) {
        for (var e = lid; e < BM * BK; e += threads) {
            let mm = e / BK;
            let kk = e % BK;
            let m = m0 + mm;
            let k = k0 + kk;
            var v = 0.0;
            if (m < P.m && k < P.k) {
                let xi = gemm_a_index(ph, m, k);
                if (xi >= 0) { v = f32(X[u32(xi)]); }
            }
            As[kk * BM + mm] = v;
        }
        for (var e = lid; e < BK * BN; e += threads) {
            let kk = e / BN;
            let nn = e % BN;
            let k = k0 + kk;
            let n = n0 + nn;
            var v = 0.0;
            if (k < P.k && n < P.n) { v = f32(Wt[ph.w_off + k * P.n + n]); }
            Bs[kk * BN + nn] = v;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            var a: array<f32, TM>;
            var b: array<f32, TN>;
            for (var i = 0u; i < TM; i++) { a[i] = As[kk * BM + ty + sy * i]; }
            for (var j = 0u; j < TN; j++) { b[j] = Bs[kk * BN + tx + sx * j]; }
            for (var i = 0u; i < TM; i++) {
                for (var j = 0u; j < TN; j++) { acc[i][j] = fma(a[i], b[j], acc[i][j]); }
            }
        }
        workgroupBarrier();
    }

    for (var i = 0u; i < TM; i++) {
        let m = m0 + ty + sy * i;
        if (m >= P.m) { continue; }
        let rows = gemm_out_rows(ph, m);
        for (var j = 0u; j < TN; j++) {
            let n = n0 + tx + sx * j;
            if (n < P.n) { gemm_store(ph, rows, n, acc[i][j]); }
        }
    }
}

// Register-only variant: DTM x DTN outputs per invocation, (BN / DTN) x (BM / DTM) invocations
// (rows ty + sy*i, columns tx + sx*j).
const DTM: u32 = 4u;
const DTN: u32 = 8u;

@compute @workgroup_size(BN / DTN, BM / DTM, 1)
fn gemm_direct(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let ph = gemm_phase(wg.z);
    let tx = lid3.x;
    let ty = lid3.y;
    let sx = BN / DTN;
    let sy = BM / DTM;
    let m0 = wg.y * BM;
    let n0 = wg.x * BN;
    let hw = P.hm * P.wm;

    // The rows' pixels.
    var rl: array<u32, DTM>;
    var rr: array<i32, DTM>;
    var rc: array<i32, DTM>;
    var rvalid: array<bool, DTM>;
    for (var i = 0u; i < DTM; i++) {
        let m = m0 + ty + sy * i;
        rvalid[i] = m < P.m;
        let mm = min(m, P.m - 1u);
        rl[i] = mm / hw;
        rr[i] = i32((mm % hw) / P.wm);
        rc[i] = i32((mm % hw) % P.wm);
    }
    var ncol: array<u32, DTN>;
    for (var j = 0u; j < DTN; j++) { ncol[j] = min(n0 + tx + sx * j, P.n - 1u); }

    var acc: array<array<f32, DTN>, DTM>;
    for (var i = 0u; i < DTM; i++) { for (var j = 0u; j < DTN; j++) { acc[i][j] = 0.0; } }

    for (var ti = 0u; ti < P.kh; ti++) {
        for (var tj = 0u; tj < P.kw; tj++) {
            // Input offset of each row for this tap, or -1 outside the map.
            var xo: array<i32, DTM>;
            for (var i = 0u; i < DTM; i++) {
                let y = rr[i] + i32(ti) + ph.pa - P.pad;
                let x = rc[i] + i32(tj) + ph.pb - P.pad;
                let inside = y >= 0 && y < i32(P.hm) && x >= 0 && x < i32(P.wm);
                xo[i] = select(-1, i32(gemm_x_pixel(ph, rl[i], u32(max(y, 0)), u32(max(x, 0)))), inside);
            }
            let kbase = (ti * P.kw + tj) * P.cin;
            for (var ci = 0u; ci < P.cin; ci++) {
                var a: array<f32, DTM>;
                for (var i = 0u; i < DTM; i++) {
                    a[i] = select(0.0, f32(X[u32(max(xo[i], 0)) + ci]), xo[i] >= 0);
                }
                let wrow = ph.w_off + (kbase + ci) * P.n;
                for (var j = 0u; j < DTN; j++) {
                    let b = f32(Wt[wrow + ncol[j]]);
                    for (var i = 0u; i < DTM; i++) { acc[i][j] = fma(a[i], b, acc[i][j]); }
                }
            }
        }
    }

    for (var i = 0u; i < DTM; i++) {
        if (!rvalid[i]) { continue; }
        let rows = gemm_out_rows(ph, m0 + ty + sy * i);
        for (var j = 0u; j < DTN; j++) {
            let n = n0 + tx + sx * j;
            if (n < P.n) { gemm_store(ph, rows, n, acc[i][j]); }
        }
    }
}
