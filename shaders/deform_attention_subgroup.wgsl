// Appended to deform_attention.wgsl and softmax_subgroup.wgsl on adapters with subgroups: the
// FG-MSA attention with one subgroup per query, its lanes splitting the keys (requires d <= 64).

@compute @workgroup_size(64)
fn deform_attention_sg(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(subgroup_id) sg: u32, @builtin(num_subgroups) nsg: u32,
                       @builtin(subgroup_invocation_id) lane: u32, @builtin(subgroup_size) lanes: u32) {
    let first = (wg.x + wg.y * nwg.x) * SG_QUERIES;
    let HW = P.h * P.w;
    for (var i = sg; i < SG_QUERIES; i += nsg) {
        let idx = first + i;
        if (idx >= P.total) { break; } // uniform within the subgroup
        let a = deform_query(idx);
        var s = online_new();
        for (var j = lane; j < HW; j += lanes) {
            let w = online_key(&s, deform_logit(a, j), a.d);
            let vb = deform_key(a, j);
            for (var e = 0u; e < a.d; e++) { s.o[e] = fma(w, f32(V[vb + e]), s.o[e]); }
        }
        let inv = online_combine(&s, a.d);
        for (var e = lane; e < a.d; e += lanes) { Y[a.q + e] = st(s.o[e] * inv); }
    }
}
