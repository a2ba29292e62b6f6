//! Fusion: which graph nodes one plan step executes, and where tensors live when a neighbour
//! reads or writes them in place. Done in the planner only; the model graph (shared with the
//! CPU path) is not changed, and nothing is fused whose intermediate tensor a run captures
//! (`Capture::All` keeps every node's output, so `--check` stays per node).
//!
//! * **Epilogues**: a Dense (without residual) or a LayerNorm whose only consumer is an `Add`
//!   (no broadcast) adds the other operand in its epilogue.
//! * **Prologues**: an `AddRefGrid` whose only consumer is the deformable attention is computed
//!   inside it.
//! * **Views**: a `Slice` read only by view-capable operands (GEMM input rows, layer-norm input
//!   rows, a fused residual) is not copied: they read the slice in place through a strided view.
//!   A `Concat` input produced by a Dense or LayerNorm for the concat alone is written straight
//!   into its slot of the concat output.
//! * **Batches**: steps whose labels differ only in a `wp<k>` part (cross-attention's eight
//!   waypoints), with the same op and shapes, whose operands are one tensor, weights at a
//!   constant stride, stacked outputs of an earlier batch, or views at a constant stride, run as
//!   one dispatch with z = member. Their outputs are stacked in one allocation.

use crate::model::{Graph, Op, TensorId, TensorKind};
use std::collections::{BTreeMap, HashMap};

/// A strided view of a larger tensor, in elements: row `r` starts at
/// `base + (r / rpo) * outer + (r % rpo) * ld` of the tensor it views.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct View {
    pub base: usize,
    pub rpo: u32,
    pub outer: usize,
    pub ld: usize,
}

/// Where a tensor lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Loc {
    /// Its own storage (or, for a reshape, its input's).
    Own,
    /// Inside tensor `of` (which is `Own`), through a strided view.
    View { of: TensorId, view: View },
    /// Never materialised: computed and consumed inside one fused step.
    Fused,
}

impl Loc {
    pub fn is_view(&self) -> bool {
        matches!(self, Loc::View { .. })
    }
}

/// An `Add` fused into a producer's epilogue: the add node and its other operand.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AddFused {
    pub node: usize,
    pub other: TensorId,
}

/// One node as executed by a step, with what was fused into it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Member {
    pub node: usize,
    pub add: Option<AddFused>,
    /// A node computed inside this one's kernel (AddRefGrid in the deformable attention).
    pub prologue: Option<usize>,
}

/// One plan step: one member, or several isomorphic members batched into one dispatch.
#[derive(Clone, Debug)]
pub struct Unit {
    pub members: Vec<Member>,
    /// The node at whose position the step runs (its last node).
    pub time: usize,
    /// Every graph node the step covers.
    pub nodes: Vec<usize>,
}

/// The planner's fusion decisions for one graph and capture set.
#[derive(Clone, Debug)]
pub struct Fusion {
    pub units: Vec<Unit>,
    pub loc: Vec<Loc>,
    /// Groups of tensors stored back to back in one allocation (a batch's outputs), in z order.
    pub stacks: Vec<Vec<TensorId>>,
    in_place: Vec<bool>,
}

impl Fusion {
    /// Whether concat input `t` was written into its slot by its producer.
    pub fn written_in_place(&self, t: TensorId) -> bool {
        self.in_place[t]
    }
}

/// What fusion needs to know beyond the graph.
pub struct FuseOptions<'a> {
    pub enabled: bool,
    /// Tensors bound whole by a view-capable kernel must fit one binding.
    pub max_binding: u64,
    /// The weight arena and byte offset of a weight tensor (batches need their members'
    /// weights at a constant stride in one arena).
    pub weight_place: &'a dyn Fn(TensorId) -> Option<(usize, u64)>,
}

struct Ctx<'a> {
    g: &'a Graph,
    kept: Vec<bool>,
    producer: Vec<Option<usize>>,
    consumers: Vec<Vec<(usize, usize)>>,
}

impl Ctx<'_> {
    fn last_dim(&self, t: TensorId) -> usize {
        *self.g.tensor(t).shape.last().unwrap_or(&1)
    }
    fn bytes(&self, t: TensorId) -> u64 {
        self.g.tensor(t).bytes() as u64
    }
    fn stage(&self, node: usize) -> &str {
        &self.g.nodes[node].stage
    }
    /// The consumers of `t`, looking through reshapes that keep the last axis (and whose
    /// outputs are not kept); `None` if a reshape changes the row length or is kept.
    fn eff_consumers(&self, t: TensorId) -> Option<Vec<(usize, usize)>> {
        let mut out = vec![];
        for &(c, i) in &self.consumers[t] {
            let n = &self.g.nodes[c];
            if n.op == Op::Reshape {
                if self.kept[n.output] || self.last_dim(n.output) != self.last_dim(t) {
                    return None;
                }
                out.extend(self.eff_consumers(n.output)?);
            } else {
                out.push((c, i));
            }
        }
        Some(out)
    }
    /// Reshape outputs reachable from `t` (the tensors that share its location).
    fn reshape_chain(&self, t: TensorId, out: &mut Vec<TensorId>) {
        for &(c, _) in &self.consumers[t] {
            if self.g.nodes[c].op == Op::Reshape {
                out.push(self.g.nodes[c].output);
                self.reshape_chain(self.g.nodes[c].output, out);
            }
        }
    }
}

fn view_capable_dense(op: &Op) -> bool {
    matches!(op, Op::Dense { .. })
}

/// `label` with its `wp<k>` part replaced by `wp*`, and k.
fn template(label: &str) -> Option<(String, usize)> {
    let mut k = None;
    let parts: Vec<String> = label
        .split('.')
        .map(|p| match p.strip_prefix("wp").and_then(|d| d.parse::<usize>().ok()) {
            Some(v) if k.is_none() => {
                k = Some(v);
                "wp*".to_string()
            }
            _ => p.to_string(),
        })
        .collect();
    k.map(|k| (parts.join("."), k))
}

/// The fusion of `g` when `keep` is captured.
pub fn fuse(g: &Graph, keep: &[TensorId], opts: &FuseOptions) -> Fusion {
    let nt = g.tensors.len();
    let mut kept = vec![false; nt];
    for &t in keep.iter().chain(std::iter::once(&g.output)) {
        kept[t] = true;
    }
    let mut producer = vec![None; nt];
    let mut consumers = vec![vec![]; nt];
    for (i, n) in g.nodes.iter().enumerate() {
        producer[n.output] = Some(i);
        for (k, &t) in n.inputs.iter().enumerate() {
            consumers[t].push((i, k));
        }
    }
    let cx = Ctx { g, kept, producer, consumers };
    let mut loc = vec![Loc::Own; nt];
    let mut in_place = vec![false; nt];
    let mut units: Vec<Option<Unit>> = (0..g.nodes.len())
        .map(|i| Some(Unit { members: vec![Member { node: i, add: None, prologue: None }], time: i, nodes: vec![i] }))
        .collect();
    if !opts.enabled {
        return Fusion { units: units.into_iter().flatten().collect(), loc, stacks: vec![], in_place };
    }
    // The unit that executes node i (after epilogue / prologue fusion).
    let mut owner: Vec<usize> = (0..g.nodes.len()).collect();

    // 1. Add epilogues.
    for a in 0..g.nodes.len() {
        if g.nodes[a].op != (Op::Add { broadcast: None }) {
            continue;
        }
        for i in 0..2 {
            let x = g.nodes[a].inputs[i];
            let other = g.nodes[a].inputs[1 - i];
            let Some(p) = cx.producer[x] else { continue };
            let ok_op = matches!(g.nodes[p].op, Op::Dense { residual: false, .. } | Op::LayerNorm { .. });
            let Some(u) = units[p].as_mut() else { continue };
            if !ok_op || cx.kept[x] || cx.consumers[x].len() != 1 || cx.stage(p) != cx.stage(a) || other == x {
                continue;
            }
            if u.members[0].add.is_some() {
                continue;
            }
            u.members[0].add = Some(AddFused { node: a, other });
            u.time = a;
            u.nodes.push(a);
            units[a] = None;
            owner[a] = p;
            loc[x] = Loc::Fused;
            break;
        }
    }

    // 2. AddRefGrid inside the deformable attention.
    for d in 0..g.nodes.len() {
        if !matches!(g.nodes[d].op, Op::DeformAttention { .. }) {
            continue;
        }
        let pos = g.nodes[d].inputs[3];
        let Some(p) = cx.producer[pos] else { continue };
        if g.nodes[p].op != Op::AddRefGrid || cx.kept[pos] || cx.consumers[pos].len() != 1 || cx.stage(p) != cx.stage(d) {
            continue;
        }
        if let Some(u) = units[d].as_mut() {
            u.members[0].prologue = Some(p);
            u.nodes.insert(0, p);
            units[p] = None;
            owner[p] = d;
            loc[pos] = Loc::Fused;
        }
    }

    // Whether operand `idx` of node `c` can be read through a strided view.
    let view_reader = |units: &[Option<Unit>], owner: &[usize], c: usize, idx: usize, t: TensorId| -> bool {
        let n = &g.nodes[c];
        match &n.op {
            op if view_capable_dense(op) && idx == 0 => {
                let out = units[owner[c]].as_ref().and_then(|u| u.members[0].add.map(|a| g.nodes[a.node].output));
                cx.bytes(n.output) <= opts.max_binding && out.is_none_or(|o| cx.bytes(o) <= opts.max_binding)
            }
            Op::LayerNorm { .. } => idx == 0,
            Op::Add { broadcast: None } => {
                // The residual operand of an Add fused into a view-capable producer.
                let u = &units[owner[c]];
                match u.as_ref().map(|u| &u.members[0]) {
                    Some(m) if m.add.is_some_and(|a| a.node == c && a.other == t) => {
                        matches!(g.nodes[m.node].op, Op::LayerNorm { .. }) || view_capable_dense(&g.nodes[m.node].op)
                    }
                    _ => false,
                }
            }
            _ => false,
        }
    };

    // 3. Slices read in place.
    for s in 0..g.nodes.len() {
        let Op::Slice { axis, start, len } = g.nodes[s].op else { continue };
        let x = g.nodes[s].inputs[0];
        let y = g.nodes[s].output;
        if cx.kept[y] {
            continue;
        }
        let Some(cs) = cx.eff_consumers(y) else { continue };
        if cs.is_empty() || !cs.iter().all(|&(c, i)| view_reader(&units, &owner, c, i, g.nodes[c].inputs[i])) {
            continue;
        }
        let xs = &g.tensor(x).shape;
        let last = xs.len() - 1;
        let k = cx.last_dim(y);
        let (of, v) = match loc[x] {
            Loc::Own if axis == last => (x, View { base: start, rpo: u32::MAX, outer: 0, ld: xs[last] }),
            Loc::Own => {
                let inner: usize = xs[axis + 1..].iter().product();
                let rpo = len * inner / k;
                if rpo > u32::MAX as usize - 1 {
                    continue;
                }
                (x, View { base: start * inner, rpo: rpo as u32, outer: xs[axis] * inner, ld: k })
            }
            // A slice of the last axis of a view: same rows, later columns.
            Loc::View { of, view } if axis == last => (of, View { base: view.base + start, ..view }),
            _ => continue,
        };
        if cx.bytes(of) > opts.max_binding {
            continue;
        }
        let mut chain = vec![y];
        cx.reshape_chain(y, &mut chain);
        for t in chain {
            loc[t] = Loc::View { of, view: v };
        }
    }

    // 4. Concat inputs written in place by their producers.
    for c in 0..g.nodes.len() {
        let Op::Concat { axis } = g.nodes[c].op else { continue };
        let out = g.nodes[c].output;
        if cx.bytes(out) > opts.max_binding {
            continue;
        }
        let os = g.tensor(out).shape.clone();
        let last = os.len() - 1;
        let total = os[axis];
        let inner: usize = os[axis + 1..].iter().product();
        let mut off = 0;
        for &xk in g.nodes[c].inputs.clone().iter() {
            let a_k = g.tensor(xk).shape[axis];
            let this_off = off;
            off += a_k;
            // Walk back through reshapes to the producing tensor.
            let mut chain = vec![xk];
            let mut y = xk;
            let mut ok = !cx.kept[xk];
            while let Some(p) = cx.producer[y] {
                if g.nodes[p].op != Op::Reshape {
                    break;
                }
                y = g.nodes[p].inputs[0];
                ok &= !cx.kept[y] && cx.last_dim(y) == cx.last_dim(xk) && cx.consumers[y].len() == 1;
                chain.push(y);
            }
            if !ok || cx.consumers[xk].len() != 1 || cx.consumers[y].len() != 1 && y != xk {
                continue;
            }
            // The step writing y must be a Dense or LayerNorm (possibly with a fused Add).
            let Some(p) = cx.producer[y] else { continue };
            let Some(u) = units[owner[p]].as_ref() else { continue };
            let m = &u.members[0];
            let writes_y = m.add.map_or(g.nodes[m.node].output, |a| g.nodes[a.node].output) == y;
            let kind_ok = matches!(g.nodes[m.node].op, Op::LayerNorm { .. }) || view_capable_dense(&g.nodes[m.node].op);
            if !writes_y || !kind_ok || loc[y] != Loc::Own || cx.bytes(y) > opts.max_binding {
                continue;
            }
            let kd = cx.last_dim(y);
            let v = if axis == last {
                View { base: this_off, rpo: u32::MAX, outer: 0, ld: total }
            } else {
                let rpo = a_k * inner / kd;
                View { base: this_off * inner, rpo: rpo as u32, outer: total * inner, ld: kd }
            };
            for t in chain {
                loc[t] = Loc::View { of: out, view: v };
            }
            in_place[xk] = true;
        }
    }

    // 5. Batches of isomorphic `wp<k>` steps.
    let mut blacklist: Vec<String> = vec![];
    loop {
        let (batched, stacks) = batch(&cx, &units, &owner, &loc, opts, &blacklist);
        // Every step must run after the steps producing what it reads.
        let mut final_units: Vec<Unit> = vec![];
        let mut in_batch = vec![false; g.nodes.len()];
        for (_, b) in &batched {
            for m in &b.members {
                in_batch[m.node] = true;
            }
            final_units.push(b.clone());
        }
        for u in units.iter().flatten() {
            if !in_batch[u.members[0].node] {
                final_units.push(u.clone());
            }
        }
        final_units.sort_by_key(|u| u.time);
        let mut unit_of = vec![usize::MAX; g.nodes.len()];
        for (ui, u) in final_units.iter().enumerate() {
            for &n in &u.nodes {
                unit_of[n] = ui;
            }
        }
        // Nodes that dispatch nothing (reshapes, in-place slices, concatenations written
        // wholly in place) only alias their inputs: look through them.
        let alias = |n: usize| -> bool {
            let nd = &g.nodes[n];
            match nd.op {
                Op::Reshape => true,
                Op::Slice { .. } => loc[nd.output].is_view(),
                Op::Concat { .. } => nd.inputs.iter().all(|&t| in_place[t]),
                _ => false,
            }
        };
        fn producers(g: &Graph, cx: &Ctx, alias: &dyn Fn(usize) -> bool, t: TensorId, out: &mut Vec<usize>) {
            if let Some(p) = cx.producer[t] {
                if alias(p) {
                    for &i in &g.nodes[p].inputs {
                        producers(g, cx, alias, i, out);
                    }
                } else {
                    out.push(p);
                }
            }
        }
        let mut bad: Option<String> = None;
        'check: for (ui, u) in final_units.iter().enumerate() {
            if u.members.len() == 1 && alias(u.members[0].node) {
                continue;
            }
            for &n in &u.nodes {
                for &t in &g.nodes[n].inputs {
                    let mut ps = vec![];
                    producers(g, &cx, &alias, t, &mut ps);
                    for p in ps {
                        if unit_of[p] > ui {
                            bad = batched
                                .iter()
                                .find(|(_, b)| b.nodes.contains(&n) || b.nodes.contains(&p))
                                .map(|(k, _)| k.clone());
                            if bad.is_some() {
                                break 'check;
                            }
                        }
                    }
                }
            }
        }
        match bad {
            Some(k) => blacklist.push(k),
            None => {
                return Fusion { units: final_units, loc, stacks, in_place };
            }
        }
    }
}

/// Candidate batches: template -> batched unit; and the stacks of their outputs.
fn batch(
    cx: &Ctx,
    units: &[Option<Unit>],
    owner: &[usize],
    loc: &[Loc],
    opts: &FuseOptions,
    blacklist: &[String],
) -> (Vec<(String, Unit)>, Vec<Vec<TensorId>>) {
    let g = cx.g;
    let mut groups: BTreeMap<usize, (String, Vec<(usize, usize)>)> = BTreeMap::new();
    let mut by_key: HashMap<String, usize> = HashMap::new();
    for u in units.iter().flatten() {
        let m = &u.members[0];
        let op = &g.nodes[m.node].op;
        if !(view_capable_dense(op) || matches!(op, Op::LayerNorm { .. } | Op::Attention { .. })) || m.prologue.is_some() {
            continue;
        }
        let Some((tpl, k)) = template(&g.nodes[m.node].label) else { continue };
        let key = format!("{tpl}|{}|{}", op.family(), m.add.is_some());
        if blacklist.contains(&key) {
            continue;
        }
        let first = *by_key.entry(key.clone()).or_insert(m.node);
        groups.entry(first).or_insert_with(|| (key, vec![])).1.push((k, m.node));
    }
    // Outputs of accepted batches: tensor -> (batch index, z).
    let mut stacked: HashMap<TensorId, (usize, usize)> = HashMap::new();
    let mut out: Vec<(String, Unit)> = vec![];
    let mut stacks = vec![];
    for (_, (key, mut members)) in groups {
        if members.len() < 2 {
            continue;
        }
        members.sort();
        if members.iter().enumerate().any(|(i, &(k, _))| i != k) {
            continue;
        }
        let us: Vec<&Unit> = members.iter().map(|&(_, n)| units[owner[n]].as_ref().unwrap()).collect();
        let m0 = &us[0].members[0];
        let n0 = &g.nodes[m0.node];
        let shapes = |n: usize| -> Vec<Vec<usize>> {
            g.nodes[n].inputs.iter().chain(std::iter::once(&g.nodes[n].output)).map(|&t| g.tensor(t).shape.clone()).collect()
        };
        let out_of = |m: &Member| m.add.map_or(g.nodes[m.node].output, |a| g.nodes[a.node].output);
        let same = us.iter().all(|u| {
            let m = &u.members[0];
            let n = &g.nodes[m.node];
            n.op == n0.op && shapes(m.node) == shapes(m0.node) && n.stage == n0.stage && !cx.kept[out_of(m)]
        });
        if !same {
            continue;
        }
        // Operand columns: inputs, the fused residual, the output.
        let mut cols: Vec<Vec<TensorId>> =
            (0..n0.inputs.len()).map(|i| us.iter().map(|u| g.nodes[u.members[0].node].inputs[i]).collect()).collect();
        if m0.add.is_some() {
            cols.push(us.iter().map(|u| u.members[0].add.unwrap().other).collect());
        }
        let outs: Vec<TensorId> = us.iter().map(|u| out_of(&u.members[0])).collect();
        let col_ok = |ts: &Vec<TensorId>| -> bool {
            if ts.iter().all(|&t| t == ts[0]) {
                return true;
            }
            if ts.iter().all(|&t| matches!(g.tensor(t).kind, TensorKind::Weight { .. })) {
                let places: Option<Vec<(usize, u64)>> = ts.iter().map(|&t| (opts.weight_place)(t)).collect();
                let Some(p) = places else { return false };
                let step = p[1].1.wrapping_sub(p[0].1);
                return p.iter().enumerate().all(|(k, &(a, o))| a == p[0].0 && o == p[0].1 + k as u64 * step) && p[1].1 > p[0].1;
            }
            if let Some(&(b, _)) = stacked.get(&ts[0]) {
                return ts.iter().enumerate().all(|(z, t)| stacked.get(t) == Some(&(b, z)));
            }
            let views: Option<Vec<(TensorId, View)>> = ts
                .iter()
                .map(|&t| match loc[t] {
                    Loc::View { of, view } => Some((of, view)),
                    _ => None,
                })
                .collect();
            let Some(vs) = views else { return false };
            let step = vs[1].1.base.wrapping_sub(vs[0].1.base);
            vs.iter().enumerate().all(|(k, (of, v))| {
                *of == vs[0].0
                    && (v.rpo, v.outer, v.ld) == (vs[0].1.rpo, vs[0].1.outer, vs[0].1.ld)
                    && v.base == vs[0].1.base + k * step
            }) && vs[1].1.base > vs[0].1.base
        };
        if !cols.iter().all(col_ok) {
            continue;
        }
        let outs_own = outs.iter().all(|&t| loc[t] == Loc::Own);
        if !(outs_own || col_ok(&outs)) {
            continue;
        }
        if outs_own && outs.iter().map(|&t| cx.bytes(t)).sum::<u64>() > opts.max_binding {
            continue;
        }
        let bi = out.len();
        if outs_own {
            for (z, &t) in outs.iter().enumerate() {
                stacked.insert(t, (bi, z));
            }
            stacks.push(outs.clone());
        }
        let mut nodes: Vec<usize> = us.iter().flat_map(|u| u.nodes.iter().copied()).collect();
        nodes.sort();
        out.push((
            key,
            Unit {
                members: us.iter().map(|u| u.members[0].clone()).collect(),
                time: us.iter().map(|u| u.time).max().unwrap(),
                nodes,
            },
        ));
    }
    (out, stacks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates() {
        assert_eq!(template("cross.wp3.attn.query"), Some(("cross.wp*.attn.query".into(), 3)));
        assert_eq!(template("encoder.stage1.block0"), None);
    }
}
