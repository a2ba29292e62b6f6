// Element-wise and data-movement kernels, one invocation per output element (256 per
// workgroup, workgroups split over x and y); each kernel has its own parameter struct (all at
// binding 0, each used by one entry point), whose `n` is the number of invocations.
// "outer / axis / inner" views flatten the axes before, at and after the axis an op works on.

@group(0) @binding(1) var<storage, read_write> Y: array<st>;
@group(0) @binding(2) var<storage, read> A: array<st>;
@group(0) @binding(3) var<storage, read> B: array<st>;

@group(0) @binding(0) var<uniform> P_add: AddParams;
// a + b, b repeated along one axis of a (axis: that axis' length, 1 if none; inner: the size after it).
@compute @workgroup_size(256)
fn add(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_add.n) { return; }
    let axis = P_add.axis;
    let inner = P_add.inner;
    let bi = (i / (axis * inner)) * inner + i % inner;
    Y[i] = st(f32(A[i]) + f32(B[bi]));
}

@group(0) @binding(0) var<uniform> P_window: WindowParams;
// Spatial window of [L,H,W,C] -> [L,h,w,C]: y[r,c] = x[r+top, c+left], zero outside.
@compute @workgroup_size(256)
fn window(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_window.n) { return; }
    let H = i32(P_window.h_in);
    let W = i32(P_window.w_in);
    let C = P_window.c;
    let h = P_window.h;
    let w = P_window.w;
    let top = P_window.top;
    let left = P_window.left;
    let ch = i % C;
    var t = i / C;
    let c = i32(t % w);
    t = t / w;
    let r = i32(t % h);
    let l = i32(t / h);
    let sr = r + top;
    let sc = c + left;
    var v = 0.0;
    if (sr >= 0 && sr < H && sc >= 0 && sc < W) {
        v = f32(A[u32((l * H + sr) * W + sc) * C + ch]);
    }
    Y[i] = st(v);
}

@group(0) @binding(0) var<uniform> P_slice: SliceParams;
// x[outer, start..start+len, inner] of x [outer, axis, inner].
@compute @workgroup_size(256)
fn slice(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_slice.n) { return; }
    let axis = P_slice.axis;
    let len = P_slice.len;
    let start = P_slice.start;
    let inner = P_slice.inner;
    let e = i % inner;
    let t = i / inner;
    Y[i] = A[((t / len) * axis + start + t % len) * inner + e];
}

@group(0) @binding(0) var<uniform> P_concat_part: ConcatPartParams;
// One input of a concatenation: x [outer, ai, inner] into y [outer, total, inner] at offset.
// Here n is the input's element count and `part` its length along the axis (ai).
@compute @workgroup_size(256)
fn concat_part(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_concat_part.n) { return; }
    let ai = P_concat_part.part;
    let total = P_concat_part.total;
    let off = P_concat_part.offset;
    let inner = P_concat_part.inner;
    let e = i % inner;
    let t = i / inner;
    Y[((t / ai) * total + off + t % ai) * inner + e] = A[i];
}

@group(0) @binding(0) var<uniform> P_repeat: RepeatParams;
// [B, rest] -> [B, n, rest].
@compute @workgroup_size(256)
fn repeat(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_repeat.n) { return; }
    let rest = P_repeat.rest;
    let reps = P_repeat.reps;
    Y[i] = A[(i / (rest * reps)) * rest + i % rest];
}

@group(0) @binding(0) var<uniform> P_step_mask: StepMaskParams;
// Step validity x[...,0] != 0 of [.., F].
@compute @workgroup_size(256)
fn step_mask(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_step_mask.n) { return; }
    Y[i] = st(select(0.0, 1.0, f32(A[i * P_step_mask.features]) != 0.0));
}

@group(0) @binding(0) var<uniform> P_any_valid: AnyValidParams;
// OR over the last axis of a 0/1 mask.
@compute @workgroup_size(256)
fn any_valid(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_any_valid.n) { return; }
    let T = P_any_valid.steps;
    var any = false;
    for (var t = 0u; t < T; t++) { any = any || f32(A[i * T + t]) != 0.0; }
    Y[i] = st(select(0.0, 1.0, any));
}

@group(0) @binding(0) var<uniform> P_mask_rows: MaskRowsParams;
// x[.., a, :] * m[.., a].
@compute @workgroup_size(256)
fn mask_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_mask_rows.n) { return; }
    Y[i] = st(f32(A[i]) * f32(B[i / P_mask_rows.d]));
}

@group(0) @binding(0) var<uniform> P_max_pool: MaxPoolParams;
// Maximum over the middle axis of [outer, axis, inner].
@compute @workgroup_size(256)
fn max_pool(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_max_pool.n) { return; }
    let axis = P_max_pool.axis;
    let inner = P_max_pool.inner;
    let e = i % inner;
    let o = i / inner;
    var m = A[o * axis * inner + e];
    for (var a = 1u; a < axis; a++) { m = max(m, A[(o * axis + a) * inner + e]); }
    Y[i] = m;
}

@group(0) @binding(0) var<uniform> P_patchify: PatchifyParams;
// [B,H,W,C] -> [B,H/p,W/p,p*p*C], features ordered (i, j, c).
@compute @workgroup_size(256)
fn patchify(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_patchify.n) { return; }
    let H = P_patchify.h;
    let W = P_patchify.w;
    let C = P_patchify.c;
    let p = P_patchify.p;
    let F = p * p * C;
    let f = i % F;
    var t = i / F;
    let pc = t % (W / p);
    t = t / (W / p);
    let pr = t % (H / p);
    let b = t / (H / p);
    let c = f % C;
    let j = (f / C) % p;
    let ii = f / (C * p);
    Y[i] = A[((b * H + pr * p + ii) * W + pc * p + j) * C + c];
}

@group(0) @binding(0) var<uniform> P_merge_gather: MergeGatherParams;
// Patch-merging gather [B,S,S,C] -> [B,S/2,S/2,4C], quarter q = (row parity) + 2 (col parity).
@compute @workgroup_size(256)
fn merge_gather(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_merge_gather.n) { return; }
    let S = P_merge_gather.side;
    let C = P_merge_gather.c;
    let h = S / 2u;
    let f = i % (4u * C);
    let q = f / C;
    let c = f % C;
    var t = i / (4u * C);
    let cc = t % h;
    t = t / h;
    let rr = t % h;
    let b = t / h;
    Y[i] = A[((b * S + 2u * rr + (q & 1u)) * S + 2u * cc + (q >> 1u)) * C + c];
}

@group(0) @binding(0) var<uniform> P_add_ref_grid: AddRefGridParams;
// FG-MSA reference points: pos = off + (c, r) on [.., H, W, 2].
@compute @workgroup_size(256)
fn add_ref_grid(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_add_ref_grid.n) { return; }
    let H = P_add_ref_grid.h;
    let W = P_add_ref_grid.w;
    let t = i / 2u;
    let c = t % W;
    let r = (t / W) % H;
    Y[i] = st(f32(A[i]) + f32(select(r, c, i % 2u == 0u)));
}

@group(0) @binding(0) var<uniform> P_logits: LogitsParams;
// Output assembly: occ (A), flow (B) [B,8,HW,2] -> logits [B,HW,32], channel 4k + c.
@compute @workgroup_size(256)
fn logits(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_logits.n) { return; }
    let HW = P_logits.hw;
    let ch = i % 32u;
    let t = i / 32u;
    let p = t % HW;
    let b = t / HW;
    let k = ch / 4u;
    let c = ch % 4u;
    let src = ((b * 8u + k) * HW + p) * 2u + (c % 2u);
    Y[i] = select(B[src], A[src], c < 2u);
}

@group(0) @binding(0) var<uniform> P_group_project: GroupProjectParams;
// Per group g: act(x[.., g*c..(g+1)*c] · P), x [B,HW,g*c], P [c,o] -> [B,g,HW,o].
@compute @workgroup_size(256)
fn group_project(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= P_group_project.n) { return; }
    let HW = P_group_project.hw;
    let G = P_group_project.groups;
    let c = P_group_project.c;
    let o = P_group_project.o;
    let oo = i % o;
    var t = i / o;
    let p = t % HW;
    t = t / HW;
    let g = t % G;
    let b = t / G;
    let base = (b * HW + p) * G * c + g * c;
    var s = 0.0;
    for (var k = 0u; k < c; k++) { s = fma(f32(A[base + k]), f32(B[k * o + oo]), s); }
    Y[i] = st(act(s, P_group_project.act_kind, P_group_project.act_scale));
}
