// Direct (grouped) 3x3 `same` convolution, one invocation per output element. Used where the
// output has few channels (the decoder heads, 48 -> 2) and for the FG-MSA offset conv; the wide
// convolutions run as implicit GEMMs in matmul.wgsl.
// x [L,H,W,Cin], W [9*Cin/g, Cout] (row (i*3+j)*Cin/g + ci), bias [Cout].

@group(0) @binding(0) var<uniform> P: Conv3x3Params;
@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(2) var<storage, read> X: array<st>;
@group(0) @binding(3) var<storage, read> Wt: array<st>;
@group(0) @binding(4) var<storage, read> Bias: array<st>;

@compute @workgroup_size(256)
fn conv3x3(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= P.n) { return; }
    let H = P.h;
    let W = P.w;
    let cin = P.cin;
    let cout = P.cout;
    let groups = P.groups;
    let cg = cin / groups;
    let o = idx % cout;
    var t = idx / cout;
    let c = i32(t % W);
    t = t / W;
    let r = i32(t % H);
    let l = t / H;
    let cbase = (o / (cout / groups)) * cg;
    var s = 0.0;
    for (var i = 0; i < 3; i++) {
        let rr = r + i - 1;
        if (rr < 0 || rr >= i32(H)) { continue; }
        for (var j = 0; j < 3; j++) {
            let cc = c + j - 1;
            if (cc < 0 || cc >= i32(W)) { continue; }
            let xb = ((l * H + u32(rr)) * W + u32(cc)) * cin + cbase;
            let wb = u32(i * 3 + j) * cg;
            for (var ci = 0u; ci < cg; ci++) {
                s = fma(f32(X[xb + ci]), f32(Wt[(wb + ci) * cout + o]), s);
            }
        }
    }
    Y[idx] = st(act(s + f32(Bias[o]), P.act_kind, P.act_scale));
}
