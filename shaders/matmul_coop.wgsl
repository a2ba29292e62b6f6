// The implicit GEMM of gemm_common.wgsl on cooperative matrices (tensor cores), wgpu's
// `wgpu_cooperative_matrix` extension. The module header (generated in src/gpu/kernels.rs from
// the configuration the adapter reports) defines FM (the square fragment side), the fragment
// types frag_a / frag_b / frag_c and the operand scalar `ab`. One workgroup of CSG invocations
// (one subgroup) computes a (2 FM) x (2 FM) output tile as 2 x 2 fragments: A and B tiles are
// staged in workgroup memory by the same implicit-GEMM indexing as `gemm`, multiplied on
// fragments, and the accumulators are stored to workgroup memory so that the fused epilogue
// (bias, activation, residual, strided and phase-dependent output) stays exactly as in `gemm`.

@group(0) @binding(2) var<storage, read> X: array<st>;
@group(0) @binding(3) var<storage, read> Wt: array<st>;

override CSG: u32 = 32u;
const CBM: u32 = 2u * FM;
const CBN: u32 = 2u * FM;
const CBK: u32 = FM;

var<workgroup> Ac: array<ab, CBM * CBK>; // [CBM][CBK]
var<workgroup> Bc: array<ab, CBK * CBN>; // [CBK][CBN]
var<workgroup> Cc: array<f32, CBM * CBN>; // [CBM][CBN]

@compute @workgroup_size(CSG, 1, 1)
fn gemm_coop(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let ph = gemm_phase(wg.z);
    let m0 = wg.y * CBM;
    let n0 = wg.x * CBN;
    for (var e = lid; e < CBM * CBN; e += CSG) { Cc[e] = 0.0; }
    workgroupBarrier();
    var c00 = coopLoadT<frag_c>(&Cc[0], CBN);
    var c01 = coopLoadT<frag_c>(&Cc[FM], CBN);
    var c10 = coopLoadT<frag_c>(&Cc[FM * CBN], CBN);
    var c11 = coopLoadT<frag_c>(&Cc[FM * CBN + FM], CBN);
    for (var k0 = 0u; k0 < P.k; k0 += CBK) {
        workgroupBarrier();
        for (var e = lid; e < CBM * CBK; e += CSG) {
            let m = m0 + e / CBK;
            let k = k0 + e % CBK;
            var v = 0.0;
            if (m < P.m && k < P.k) {
                let xi = gemm_a_index(ph, m, k);
                if (xi >= 0) { v = f32(X[u32(xi)]); }
            }
            Ac[e] = ab(v);
        }
        for (var e = lid; e < CBK * CBN; e += CSG) {
            let k = k0 + e / CBN;
            let n = n0 + e % CBN;
            var v = 0.0;
            if (k < P.k && n < P.n) { v = f32(Wt[ph.w_off + k * P.n + n]); }
            Bc[e] = ab(v);
        }
        workgroupBarrier();
        let a0 = coopLoadT<frag_a>(&Ac[0], CBK);
        let a1 = coopLoadT<frag_a>(&Ac[FM * CBK], CBK);
        let b0 = coopLoadT<frag_b>(&Bc[0], CBN);
        let b1 = coopLoadT<frag_b>(&Bc[FM], CBN);
        c00 = coopMultiplyAdd(a0, b0, c00);
        c01 = coopMultiplyAdd(a0, b1, c01);
        c10 = coopMultiplyAdd(a1, b0, c10);
        c11 = coopMultiplyAdd(a1, b1, c11);
    }
    workgroupBarrier();
    coopStoreT(c00, &Cc[0], CBN);
    coopStoreT(c01, &Cc[FM], CBN);
    coopStoreT(c10, &Cc[FM * CBN], CBN);
    coopStoreT(c11, &Cc[FM * CBN + FM], CBN);
    workgroupBarrier();
    for (var e = lid; e < CBM * CBN; e += CSG) {
        let m = m0 + e / CBN;
        let n = n0 + e % CBN;
        if (m < P.m && n < P.n) { gemm_store(ph, gemm_out_rows(ph, m), n, Cc[e]); }
    }
}
