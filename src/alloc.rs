//! Liveness-based storage assignment, shared by the CPU session's arena and the GPU plan.
//!
//! A tensor lives from the node that produces it to its last consumer; `Reshape` outputs share
//! their input's storage (the root). Activation roots are placed greedily, largest first, into
//! the first slot whose tenants' lifetimes do not overlap (greedy by size, Pisarchyk & Lee,
//! arXiv 2001.03288); a new slot is opened when none fits. Tensors a caller wants to read after
//! the run (the output, captured intermediates) are kept alive to the end, so a plan can be
//! replayed and read back without special cases.

use crate::model::{Graph, Op, TensorId, TensorKind};

/// Lifetimes of a graph's tensors, in node indices.
#[derive(Clone, Debug)]
pub(crate) struct Liveness {
    /// Storage root of every tensor: itself, or for a reshape output its input's root.
    pub root: Vec<TensorId>,
    /// Node producing each root (`0` for inputs and weights).
    pub first: Vec<usize>,
    /// Last node reading each root (inclusive); `usize::MAX` for roots kept to the end.
    pub last: Vec<usize>,
}

impl Liveness {
    /// The lifetimes of `g`'s tensors; every tensor in `keep` (and the graph output) stays alive
    /// until after the last node.
    pub fn of(g: &Graph, keep: &[TensorId]) -> Liveness {
        let n = g.tensors.len();
        let mut root: Vec<TensorId> = (0..n).collect();
        let mut first = vec![0usize; n];
        let mut last = vec![0usize; n];
        for (i, node) in g.nodes.iter().enumerate() {
            if node.op == Op::Reshape {
                root[node.output] = root[node.inputs[0]];
            }
            first[node.output] = i;
            for &t in &node.inputs {
                let r = root[t];
                last[r] = last[r].max(i);
            }
            let r = root[node.output];
            last[r] = last[r].max(i);
        }
        for &t in keep.iter().chain(std::iter::once(&g.output)) {
            last[root[t]] = usize::MAX;
        }
        Liveness { root, first, last }
    }
}

/// Activation storage: slots shared by tensors with disjoint lifetimes.
#[derive(Clone, Debug)]
pub(crate) struct Slots {
    /// The slot of every tensor stored in one (aliases included), `None` for the others.
    pub slot_of: Vec<Option<usize>>,
    /// Size of each slot, in the unit of the size function (bytes or elements).
    pub size: Vec<u64>,
    /// What the same tensors would need with one slot each (the GPU plan reports it beside the
    /// pool's size; the CPU path has no use for it).
    #[cfg(any(feature = "gpu", test))]
    pub size_without_reuse: u64,
}

impl Slots {
    /// The total size of all slots.
    pub fn total(&self) -> u64 {
        self.size.iter().sum()
    }

    /// The tensors stored in slot `s` (aliases included), in tensor order.
    #[cfg(test)]
    pub fn tenants(&self, s: usize) -> Vec<TensorId> {
        (0..self.slot_of.len()).filter(|&t| self.slot_of[t] == Some(s)).collect()
    }
}

/// Place every activation root for which `pooled(root)` holds into shared slots (`reuse`) or
/// one slot each; `size(root)` gives its size.
pub(crate) fn assign(
    g: &Graph,
    live: &Liveness,
    pooled: impl Fn(TensorId) -> bool,
    size: impl Fn(TensorId) -> u64,
    reuse: bool,
) -> Slots {
    let n = g.tensors.len();
    let mut roots: Vec<TensorId> =
        (0..n).filter(|&t| live.root[t] == t && matches!(g.tensors[t].kind, TensorKind::Activation) && pooled(t)).collect();
    roots.sort_by_key(|&t| (std::cmp::Reverse(size(t)), live.first[t]));
    let mut sizes: Vec<u64> = Vec::new();
    let mut tenants: Vec<Vec<(usize, usize)>> = Vec::new();
    let mut slot_of_root = vec![None; n];
    for &t in &roots {
        let iv = (live.first[t], live.last[t]);
        let fits = |ivs: &Vec<(usize, usize)>| ivs.iter().all(|&(a, b)| iv.1 < a || b < iv.0);
        let slot = if reuse { tenants.iter().position(fits) } else { None };
        let s = match slot {
            Some(s) => s,
            None => {
                sizes.push(size(t));
                tenants.push(Vec::new());
                sizes.len() - 1
            }
        };
        tenants[s].push(iv);
        slot_of_root[t] = Some(s);
    }
    let slot_of = (0..n).map(|t| slot_of_root[live.root[t]]).collect();
    Slots {
        slot_of,
        size: sizes,
        #[cfg(any(feature = "gpu", test))]
        size_without_reuse: roots.iter().map(|&t| size(t)).sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;

    /// Every pair of roots sharing a slot has disjoint lifetimes, every root fits its slot, and
    /// kept tensors live to the end.
    #[test]
    fn slots_never_hold_two_live_tensors() {
        for preset in Preset::ALL {
            let g = crate::model::build(preset, 1);
            let keep = g.intermediates();
            let live = Liveness::of(&g, &keep);
            let size = |t: TensorId| g.tensors[t].bytes() as u64;
            let slots = assign(&g, &live, |_| true, size, true);
            for s in 0..slots.size.len() {
                let roots: Vec<TensorId> = slots.tenants(s).into_iter().filter(|&t| live.root[t] == t).collect();
                for (i, &a) in roots.iter().enumerate() {
                    assert!(size(a) <= slots.size[s]);
                    for &b in &roots[i + 1..] {
                        let (x, y) = ((live.first[a], live.last[a]), (live.first[b], live.last[b]));
                        assert!(x.1 < y.0 || y.1 < x.0, "{preset}: `{}` and `{}` overlap", g.tensors[a].name, g.tensors[b].name);
                    }
                }
            }
            for &t in keep.iter().chain([&g.output]) {
                assert_eq!(live.last[live.root[t]], usize::MAX);
            }
            let no_reuse = assign(&g, &live, |_| true, size, false);
            assert_eq!(no_reuse.total(), no_reuse.size_without_reuse);
            assert_eq!(no_reuse.size_without_reuse, slots.size_without_reuse);
        }
    }

    #[test]
    fn a_chain_needs_two_slots_and_a_reshape_shares_its_input() {
        // x -> a -> b (reshape of a) -> c -> d: with reuse, a/b and d share, c needs another.
        use crate::model::{Graph, Node, TensorDef};
        let t = |name: &str, kind: TensorKind| TensorDef { name: name.into(), shape: vec![4], kind, inter: None };
        let node = |op: Op, i: usize, o: usize| Node {
            section: "x",
            label: format!("n{o}"),
            stage: "s".into(),
            op,
            inputs: vec![i],
            output: o,
            repeat: None,
        };
        let relu = Op::Repeat { n: 1 };
        let g = Graph {
            preset: Preset::Paper,
            batch: 1,
            tensors: vec![
                t("x", TensorKind::Input),
                t("a", TensorKind::Activation),
                t("b", TensorKind::Activation),
                t("c", TensorKind::Activation),
                t("d", TensorKind::Activation),
            ],
            nodes: vec![node(relu.clone(), 0, 1), node(Op::Reshape, 1, 2), node(relu.clone(), 2, 3), node(relu, 3, 4)],
            inputs: vec![("x".into(), 0)],
            output: 4,
        };
        let live = Liveness::of(&g, &[]);
        assert_eq!(live.root[2], 1);
        let slots = assign(&g, &live, |t| t != g.output, |_| 16, true);
        assert_eq!(slots.size, vec![16, 16]);
        assert_eq!(slots.slot_of[1], slots.slot_of[2]);
        assert_ne!(slots.slot_of[1], slots.slot_of[3]);
        assert_eq!(slots.slot_of[4], None, "the output is not pooled");
    }
}
