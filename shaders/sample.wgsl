// Bilinear flow warp (the sampler of MODEL.md section 1, as used by the occupancy-flow metrics'
// flow-traced occupancy): warped[l,r,c,:] = bilinear(origin[l], x = c + dx[l,r,c], y = r + dy[l,r,c]),
// zero outside, integer pixel centres. origin [L,H,W,C], flow [L,H,W,2] (dx, dy).

@group(0) @binding(0) var<uniform> P: FlowWarpParams;
@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(2) var<storage, read> Origin: array<st>;
@group(0) @binding(3) var<storage, read> Flow: array<st>;

@compute @workgroup_size(256)
fn flow_warp(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P.n) { return; }
    let H = P.h;
    let W = P.w;
    let C = P.c;
    let ch = i % C;
    let px = i / C; // pixel index l*H*W + r*W + c
    let c = px % W;
    let r = (px / W) % H;
    let l = px / (H * W);
    let x = f32(c) + f32(Flow[px * 2u]);
    let y = f32(r) + f32(Flow[px * 2u + 1u]);
    let s = bilinear_at(x, y, i32(H), i32(W));
    var v = vec4<f32>(0.0);
    for (var k = 0; k < 4; k++) {
        if (s.idx[k] >= 0) { v[k] = f32(Origin[(l * H * W + u32(s.idx[k])) * C + ch]); }
    }
    Y[i] = st(bilerp(v, s));
}
