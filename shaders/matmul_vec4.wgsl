// The tiled implicit GEMM of matmul.wgsl with vectorised loads: used when the input channels,
// the output channels and every view offset and stride are multiples of 4, so that four
// consecutive K indices share a tap and every 4-element group is aligned. Each load fetches one
// vec4 of the A tile (4 consecutive K of one row) or of the B tile (4 consecutive columns).

@group(0) @binding(2) var<storage, read> X4: array<st4>;
@group(0) @binding(3) var<storage, read> Wt4: array<st4>;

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
fn gemm_vec4(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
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
        for (var e = lid; e < BM * BK / 4u; e += threads) {
            let mm = e / (BK / 4u);
            let kk = (e % (BK / 4u)) * 4u;
            let m = m0 + mm;
            let k = k0 + kk;
            var v = vec4<f32>(0.0);
            if (m < P.m && k < P.k) {
                let xi = gemm_a_index(ph, m, k);
                if (xi >= 0) { v = vec4<f32>(X4[u32(xi) / 4u]); }
            }
            for (var q = 0u; q < 4u; q++) { As[(kk + q) * BM + mm] = v[q]; }
        }
        for (var e = lid; e < BK * BN / 4u; e += threads) {
            let kk = e / (BN / 4u);
            let nn = (e % (BN / 4u)) * 4u;
            let k = k0 + kk;
            let n = n0 + nn;
            var v = vec4<f32>(0.0);
            if (k < P.k && n < P.n) { v = vec4<f32>(Wt4[(ph.w_off + k * P.n + n) / 4u]); }
            for (var q = 0u; q < 4u; q++) { Bs[kk * BN + nn + q] = v[q]; }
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
