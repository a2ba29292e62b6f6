// Appended to window_attention.wgsl and softmax_subgroup.wgsl on adapters with subgroups: the
// window attention with one subgroup per query token, its lanes splitting the window's keys.

@compute @workgroup_size(64)
fn window_attention_sg(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) t: u32,
                       @builtin(subgroup_id) sg: u32, @builtin(num_subgroups) nsg: u32,
                       @builtin(subgroup_invocation_id) lane: u32, @builtin(subgroup_size) lanes: u32) {
    let w = window_of(wg);
    window_stage(w, t);
    workgroupBarrier();
    for (var i = sg; i < TOK; i += nsg) {
        var q = window_query(w, i);
        var s = online_new();
        for (var k = lane; k < TOK; k += lanes) {
            let weight = online_key(&s, window_logit(w, i, &q, k), w.d);
            for (var j = 0u; j < w.d; j++) { s.o[j] = fma(weight, Vs[k * MAXD + j], s.o[j]); }
        }
        let inv = online_combine(&s, w.d);
        let out = window_token(w, i) * P.c + w.head * w.d;
        for (var j = lane; j < w.d; j += lanes) { Y[out + j] = st(s.o[j] * inv); }
    }
}
