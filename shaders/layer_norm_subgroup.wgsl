// Appended to layer_norm.wgsl on adapters with subgroups (a separate module: subgroup
// operations may not appear in a module compiled for a device without the feature).

// Subgroup sums, then one partial per subgroup (written by its first invocation) in workgroup
// memory, added in a fixed order.
fn reduce_sum_sg(lid: u32, sg_lane: u32, v: f32) -> f32 {
    let s = subgroupAdd(v);
    red[lid] = select(0.0, s, sg_lane == 0u);
    workgroupBarrier();
    var total = 0.0;
    for (var i = 0u; i < LN_THREADS; i++) { total += red[i]; }
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(64, 1, 1)
fn layer_norm_sg(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32, @builtin(subgroup_invocation_id) sg_lane: u32) {
    let row = wg.x + wg.y * nwg.x;
    if (row >= P.rows) { return; } // uniform per workgroup
    let o = ln_row(row);
    let C = P.c;
    var s = 0.0;
    for (var i = lid; i < C; i += LN_THREADS) { s += f32(X[o.x + i]); }
    let mean = reduce_sum_sg(lid, sg_lane, s) / f32(C);
    var s2 = 0.0;
    for (var i = lid; i < C; i += LN_THREADS) { let d = f32(X[o.x + i]) - mean; s2 += d * d; }
    let variance = reduce_sum_sg(lid, sg_lane, s2) / f32(C);
    let inv = 1.0 / sqrt(variance + P.eps);
    for (var i = lid; i < C; i += LN_THREADS) {
        ln_store(o, i, (f32(X[o.x + i]) - mean) * inv * f32(Gamma[o.g + i]) + f32(Beta[o.b + i]));
    }
}
