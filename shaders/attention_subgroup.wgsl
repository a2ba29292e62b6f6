// Appended to attention.wgsl and softmax_subgroup.wgsl on adapters with subgroups: the masked
// attention with one subgroup per query, its lanes splitting the keys (requires d <= 64).

@compute @workgroup_size(64)
fn attention_sg(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(subgroup_id) sg: u32, @builtin(num_subgroups) nsg: u32,
                @builtin(subgroup_invocation_id) lane: u32, @builtin(subgroup_size) lanes: u32) {
    let first = (wg.x + wg.y * nwg.x) * SG_QUERIES;
    let d = P.d;
    for (var i = sg; i < SG_QUERIES; i += nsg) {
        let idx = first + i;
        if (idx >= P.total) { break; } // uniform within the subgroup
        let a = attention_query(idx);
        var s = online_new();
        for (var m = lane; m < P.m; m += lanes) {
            let w = online_key(&s, attention_logit(a, m), d);
            for (var j = 0u; j < d; j++) { s.o[j] = fma(w, f32(V[a.v + m * a.row + j]), s.o[j]); }
        }
        let inv = online_combine(&s, d);
        for (var j = lane; j < d; j += lanes) { Y[a.y + j] = st(s.o[j] * inv); }
    }
}
