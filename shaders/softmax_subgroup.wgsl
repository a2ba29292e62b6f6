// The softmax-weighted sum of an attention row split over the lanes of a subgroup, for the
// subgroup variants of the attention kernels (appended after their family's module, with the
// family's `*_subgroup.wgsl`). Each lane folds its share of the keys, one at a time, into a
// running maximum, a running sum of exponentials and running weighted values, rescaled when the
// maximum grows (the online softmax of FlashAttention); the lanes are then combined with
// subgroup reductions. No row of logits is stored, so a lane's state does not grow with the
// number of keys.

// The most channels a row's values have (the kernels fall back to their serial form above).
const ONLINE_MAXV: u32 = 64u;

struct Online { mx: f32, sum: f32, o: array<f32, ONLINE_MAXV> }

fn online_new() -> Online {
    var s: Online;
    s.mx = -3.0e38;
    s.sum = 0.0;
    for (var j = 0u; j < ONLINE_MAXV; j++) { s.o[j] = 0.0; }
    return s;
}

// Fold in a key of logit `logit`: rescale the state to a new maximum, add the key's weight to
// the sum and return the weight, which the caller multiplies into the key's values
// (`o[j] = fma(weight, value_j, o[j])` for j < d).
fn online_key(s: ptr<function, Online>, logit: f32, d: u32) -> f32 {
    if (logit > (*s).mx) {
        let c = exp((*s).mx - logit);
        (*s).sum *= c;
        for (var j = 0u; j < d; j++) { (*s).o[j] *= c; }
        (*s).mx = logit;
    }
    let w = exp(logit - (*s).mx);
    (*s).sum += w;
    return w;
}

// Combine the lanes: afterwards every lane holds the subgroup's weighted sums in `o[0..d]`; the
// return value is 1 / (sum of the weights). A lane without keys weighs exp(-3e38 - max) = 0.
fn online_combine(s: ptr<function, Online>, d: u32) -> f32 {
    let mx = subgroupMax((*s).mx);
    let c = exp((*s).mx - mx);
    let total = subgroupAdd((*s).sum * c);
    for (var j = 0u; j < d; j++) { (*s).o[j] = subgroupAdd((*s).o[j] * c); }
    return 1.0 / total;
}

// Queries per workgroup of the subgroup variants (64 invocations: 8 subgroups of 8 lanes take
// one query each; 2 of 32 take four each), so that the dispatch does not depend on the size.
const SG_QUERIES: u32 = 8u;
