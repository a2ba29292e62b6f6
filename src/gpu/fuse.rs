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
//! * **Batches**: the nodes of one step of a block the model builder marked as repeated
//!   ([`crate::model::Repeat`]: cross-attention's eight waypoints), with the same op and shapes,
//!   whose operands are one tensor, weights at a constant stride, stacked outputs of an earlier
//!   batch, or views at a constant stride ([`constant_stride`], the test lowering makes too),
//!   run as one dispatch with z = repetition. Their outputs are stacked in one allocation.
//!   Labels play no part in it.

use crate::model::{BlockId, Graph, Op, TensorId, TensorKind};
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

/// The step `step` of the first member of `positions` if every member `k` is at
/// `positions[0] + k * step` with `step > 0` and the same `key` (storage and row layout): the
/// one constant-stride test of batching, made by fusion on the graph's tensors and by lowering
/// on their storage, so that the two cannot disagree.
pub(crate) fn constant_stride<K: PartialEq>(members: &[(K, u64)]) -> Option<u64> {
    let (key0, p0) = members.first()?;
    let step = members.get(1)?.1.checked_sub(*p0).filter(|&s| s > 0)?;
    members.iter().enumerate().all(|(k, (key, p))| key == key0 && *p == p0 + k as u64 * step).then_some(step)
}

/// Fusion decisions so far, changed by each pass of [`fuse`].
struct Fusing {
    units: Vec<Option<Unit>>,
    /// The unit that executes node i (after epilogue / prologue fusion).
    owner: Vec<usize>,
    loc: Vec<Loc>,
    in_place: Vec<bool>,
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
    let mut f = Fusing {
        units: (0..g.nodes.len())
            .map(|i| Some(Unit { members: vec![Member { node: i, add: None, prologue: None }], time: i, nodes: vec![i] }))
            .collect(),
        owner: (0..g.nodes.len()).collect(),
        loc: vec![Loc::Own; nt],
        in_place: vec![false; nt],
    };
    if !opts.enabled {
        return Fusion { units: f.units.into_iter().flatten().collect(), loc: f.loc, stacks: vec![], in_place: f.in_place };
    }
    add_epilogues(&cx, &mut f);
    ref_grid_prologues(&cx, &mut f);
    slices_in_place(&cx, &mut f, opts);
    concat_inputs_in_place(&cx, &mut f, opts);
    batches_in_order(&cx, f, opts)
}

/// 1. A Dense (without residual) or LayerNorm whose only consumer is an `Add` adds the other
///    operand in its epilogue.
fn add_epilogues(cx: &Ctx, f: &mut Fusing) {
    let g = cx.g;
    for a in 0..g.nodes.len() {
        if g.nodes[a].op != (Op::Add { broadcast: None }) {
            continue;
        }
        for i in 0..2 {
            let x = g.nodes[a].inputs[i];
            let other = g.nodes[a].inputs[1 - i];
            let Some(p) = cx.producer[x] else { continue };
            let ok_op = matches!(g.nodes[p].op, Op::Dense { residual: false, .. } | Op::LayerNorm { .. });
            let Some(u) = f.units[p].as_mut() else { continue };
            if !ok_op || cx.kept[x] || cx.consumers[x].len() != 1 || cx.stage(p) != cx.stage(a) || other == x {
                continue;
            }
            if u.members[0].add.is_some() {
                continue;
            }
            u.members[0].add = Some(AddFused { node: a, other });
            u.time = a;
            u.nodes.push(a);
            f.units[a] = None;
            f.owner[a] = p;
            f.loc[x] = Loc::Fused;
            break;
        }
    }
}

/// 2. An AddRefGrid whose only consumer is the deformable attention is computed inside it.
fn ref_grid_prologues(cx: &Ctx, f: &mut Fusing) {
    let g = cx.g;
    for d in 0..g.nodes.len() {
        if !matches!(g.nodes[d].op, Op::DeformAttention { .. }) {
            continue;
        }
        let pos = g.nodes[d].inputs[3];
        let Some(p) = cx.producer[pos] else { continue };
        if g.nodes[p].op != Op::AddRefGrid || cx.kept[pos] || cx.consumers[pos].len() != 1 || cx.stage(p) != cx.stage(d) {
            continue;
        }
        if let Some(u) = f.units[d].as_mut() {
            u.members[0].prologue = Some(p);
            u.nodes.insert(0, p);
            f.units[p] = None;
            f.owner[p] = d;
            f.loc[pos] = Loc::Fused;
        }
    }
}

/// Whether operand `idx` (tensor `t`) of node `c` can be read through a strided view.
fn view_reader(cx: &Ctx, f: &Fusing, opts: &FuseOptions, c: usize, idx: usize, t: TensorId) -> bool {
    let g = cx.g;
    let n = &g.nodes[c];
    match &n.op {
        op if view_capable_dense(op) && idx == 0 => {
            let out = f.units[f.owner[c]].as_ref().and_then(|u| u.members[0].add.map(|a| g.nodes[a.node].output));
            cx.bytes(n.output) <= opts.max_binding && out.is_none_or(|o| cx.bytes(o) <= opts.max_binding)
        }
        Op::LayerNorm { .. } => idx == 0,
        Op::Add { broadcast: None } => {
            // The residual operand of an Add fused into a view-capable producer.
            match f.units[f.owner[c]].as_ref().map(|u| &u.members[0]) {
                Some(m) if m.add.is_some_and(|a| a.node == c && a.other == t) => {
                    matches!(g.nodes[m.node].op, Op::LayerNorm { .. }) || view_capable_dense(&g.nodes[m.node].op)
                }
                _ => false,
            }
        }
        _ => false,
    }
}

/// 3. A `Slice` read only by view-capable operands is not copied: they read it in place.
fn slices_in_place(cx: &Ctx, f: &mut Fusing, opts: &FuseOptions) {
    let g = cx.g;
    for s in 0..g.nodes.len() {
        let Op::Slice { axis, start, len } = g.nodes[s].op else { continue };
        let x = g.nodes[s].inputs[0];
        let y = g.nodes[s].output;
        if cx.kept[y] {
            continue;
        }
        let Some(cs) = cx.eff_consumers(y) else { continue };
        if cs.is_empty() || !cs.iter().all(|&(c, i)| view_reader(cx, f, opts, c, i, g.nodes[c].inputs[i])) {
            continue;
        }
        let xs = &g.tensor(x).shape;
        let last = xs.len() - 1;
        let k = cx.last_dim(y);
        let (of, v) = match f.loc[x] {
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
            f.loc[t] = Loc::View { of, view: v };
        }
    }
}

/// 4. A `Concat` input produced by a Dense or LayerNorm for the concat alone is written
///    straight into its slot of the concat output.
fn concat_inputs_in_place(cx: &Ctx, f: &mut Fusing, opts: &FuseOptions) {
    let g = cx.g;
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
        for &xk in g.nodes[c].inputs.iter() {
            let a_k = g.tensor(xk).shape[axis];
            let this_off = off;
            off += a_k;
            let Some(chain) = slot_writer_chain(cx, f, opts, xk) else { continue };
            let kd = cx.last_dim(chain[chain.len() - 1]);
            let v = if axis == last {
                View { base: this_off, rpo: u32::MAX, outer: 0, ld: total }
            } else {
                let rpo = a_k * inner / kd;
                View { base: this_off * inner, rpo: rpo as u32, outer: total * inner, ld: kd }
            };
            for t in chain {
                f.loc[t] = Loc::View { of: out, view: v };
            }
            f.in_place[xk] = true;
        }
    }
}

/// The tensors from concat input `xk` back through reshapes to the one a Dense or LayerNorm
/// step writes (last), if that step can write it into the concat's slot.
fn slot_writer_chain(cx: &Ctx, f: &Fusing, opts: &FuseOptions, xk: TensorId) -> Option<Vec<TensorId>> {
    let g = cx.g;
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
        return None;
    }
    // The step writing y must be a Dense or LayerNorm (possibly with a fused Add).
    let p = cx.producer[y]?;
    let m = &f.units[f.owner[p]].as_ref()?.members[0];
    let writes_y = m.add.map_or(g.nodes[m.node].output, |a| g.nodes[a.node].output) == y;
    let kind_ok = matches!(g.nodes[m.node].op, Op::LayerNorm { .. }) || view_capable_dense(&g.nodes[m.node].op);
    if !writes_y || !kind_ok || f.loc[y] != Loc::Own || cx.bytes(y) > opts.max_binding {
        return None;
    }
    Some(chain)
}

/// 5. Batches of the same layer of a repeated block, dropping any batch that would make a step
///    run before a step producing what it reads, until none does.
fn batches_in_order(cx: &Ctx, f: Fusing, opts: &FuseOptions) -> Fusion {
    let g = cx.g;
    let mut refused: Vec<BatchKey> = vec![];
    loop {
        let (batched, stacks) = batch(cx, &f.units, &f.owner, &f.loc, opts, &refused);
        let mut units: Vec<Unit> = vec![];
        let mut in_batch = vec![false; g.nodes.len()];
        for (_, b) in &batched {
            for m in &b.members {
                in_batch[m.node] = true;
            }
            units.push(b.clone());
        }
        for u in f.units.iter().flatten() {
            if !in_batch[u.members[0].node] {
                units.push(u.clone());
            }
        }
        units.sort_by_key(|u| u.time);
        match out_of_order_batch(cx, &f, &units, &batched) {
            Some(k) => refused.push(k),
            None => return Fusion { units, loc: f.loc, stacks, in_place: f.in_place },
        }
    }
}

/// A batch of `batched` that makes one of `units` read a tensor produced by a later unit.
fn out_of_order_batch(cx: &Ctx, f: &Fusing, units: &[Unit], batched: &[(BatchKey, Unit)]) -> Option<BatchKey> {
    let g = cx.g;
    let mut unit_of = vec![usize::MAX; g.nodes.len()];
    for (ui, u) in units.iter().enumerate() {
        for &n in &u.nodes {
            unit_of[n] = ui;
        }
    }
    // Nodes that dispatch nothing (reshapes, in-place slices, concatenations written wholly in
    // place) only alias their inputs: look through them.
    let alias = |n: usize| -> bool {
        let nd = &g.nodes[n];
        match nd.op {
            Op::Reshape => true,
            Op::Slice { .. } => f.loc[nd.output].is_view(),
            Op::Concat { .. } => nd.inputs.iter().all(|&t| f.in_place[t]),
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
    for (ui, u) in units.iter().enumerate() {
        if u.members.len() == 1 && alias(u.members[0].node) {
            continue;
        }
        for &n in &u.nodes {
            for &t in &g.nodes[n].inputs {
                let mut ps = vec![];
                producers(g, cx, &alias, t, &mut ps);
                for p in ps {
                    if unit_of[p] > ui {
                        let bad = batched.iter().find(|(_, b)| b.nodes.contains(&n) || b.nodes.contains(&p)).map(|(k, _)| *k);
                        if bad.is_some() {
                            return bad;
                        }
                    }
                }
            }
        }
    }
    None
}

/// What the members of one batch share: the same step of one repeated block, with or without
/// a fused Add.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct BatchKey {
    block: BlockId,
    step: usize,
    add: bool,
}

/// Candidate batches: key -> batched unit; and the stacks of their outputs.
fn batch(
    cx: &Ctx,
    units: &[Option<Unit>],
    owner: &[usize],
    loc: &[Loc],
    opts: &FuseOptions,
    refused: &[BatchKey],
) -> (Vec<(BatchKey, Unit)>, Vec<Vec<TensorId>>) {
    let g = cx.g;
    let mut groups: BTreeMap<usize, (BatchKey, Vec<(usize, usize)>)> = BTreeMap::new();
    let mut by_key: HashMap<BatchKey, usize> = HashMap::new();
    for u in units.iter().flatten() {
        let m = &u.members[0];
        let op = &g.nodes[m.node].op;
        if !(view_capable_dense(op) || matches!(op, Op::LayerNorm { .. } | Op::Attention { .. })) || m.prologue.is_some() {
            continue;
        }
        let Some(r) = g.nodes[m.node].repeat else { continue };
        let key = BatchKey { block: r.block, step: r.step, add: m.add.is_some() };
        if refused.contains(&key) {
            continue;
        }
        let first = *by_key.entry(key).or_insert(m.node);
        groups.entry(first).or_insert_with(|| (key, vec![])).1.push((r.index, m.node));
    }
    // Outputs of accepted batches: tensor -> (batch index, z).
    let mut stacked: HashMap<TensorId, (usize, usize)> = HashMap::new();
    let mut out: Vec<(BatchKey, Unit)> = vec![];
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
        let Some(outs) = batchable(cx, &us, loc, opts, &stacked) else { continue };
        let bi = out.len();
        if outs.iter().all(|&t| loc[t] == Loc::Own) {
            for (z, &t) in outs.iter().enumerate() {
                stacked.insert(t, (bi, z));
            }
            stacks.push(outs);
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

/// The members' outputs if units `us` (one per repetition, in order) can run as one dispatch:
/// the same op, shapes and stage, nothing captured, and every operand column one tensor,
/// weights at a constant stride, the stacked outputs of an earlier batch (`stacked`: tensor ->
/// (batch, z)) or views at a constant stride.
fn batchable(
    cx: &Ctx,
    us: &[&Unit],
    loc: &[Loc],
    opts: &FuseOptions,
    stacked: &HashMap<TensorId, (usize, usize)>,
) -> Option<Vec<TensorId>> {
    let g = cx.g;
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
        return None;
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
            return places.is_some_and(|p| constant_stride(&p).is_some());
        }
        if let Some(&(b, _)) = stacked.get(&ts[0]) {
            return ts.iter().enumerate().all(|(z, t)| stacked.get(t) == Some(&(b, z)));
        }
        // Views of one tensor with one row layout (the view without its base), bases at a
        // constant stride.
        let views: Option<Vec<((TensorId, View), u64)>> = ts
            .iter()
            .map(|&t| match loc[t] {
                Loc::View { of, view } => Some(((of, View { base: 0, ..view }), view.base as u64)),
                _ => None,
            })
            .collect();
        views.is_some_and(|v| constant_stride(&v).is_some())
    };
    if !cols.iter().all(col_ok) {
        return None;
    }
    let outs_own = outs.iter().all(|&t| loc[t] == Loc::Own);
    if !(outs_own || col_ok(&outs)) {
        return None;
    }
    if outs_own && outs.iter().map(|&t| cx.bytes(t)).sum::<u64>() > opts.max_binding {
        return None;
    }
    Some(outs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_strides() {
        assert_eq!(constant_stride(&[(0, 8), (0, 20), (0, 32)]), Some(12));
        assert_eq!(constant_stride(&[(0, 8), (0, 20), (0, 33)]), None, "not arithmetic");
        assert_eq!(constant_stride(&[(0, 8), (1, 20)]), None, "another storage or row layout");
        assert_eq!(constant_stride(&[(0, 20), (0, 8)]), None, "decreasing");
        assert_eq!(constant_stride(&[(0, 8), (0, 8)]), None, "one place");
        assert_eq!(constant_stride(&[(0, 8)]), None, "one member");
    }
}
