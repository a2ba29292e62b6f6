//! A small builder that appends tensors and nodes to a [`Graph`], with helpers for the
//! layer patterns the model repeats (dense, layer norm, ...).

use super::graph::*;
use crate::config::Preset;
use crate::weights::manifest;

/// Builds a [`Graph`] node by node; the model's section builders (`embed`, `swin`, `fgmsa`, ...)
/// all append through it, so every node gets its MODEL.md section and stage.
pub struct Builder {
    /// The graph built so far (`output` is set by the caller once the logits node exists).
    pub g: Graph,
    section: &'static str,
    /// Blocks started so far (the next [`BlockId`]).
    blocks: usize,
    /// The repetition the following nodes belong to, with the step the next one gets.
    repeat: Option<Repeat>,
}

impl Builder {
    /// An empty graph for `preset` and batch size `batch`.
    pub fn new(preset: Preset, batch: usize) -> Self {
        Builder {
            g: Graph { preset, batch, tensors: vec![], nodes: vec![], inputs: vec![], output: usize::MAX },
            section: "",
            blocks: 0,
            repeat: None,
        }
    }

    /// The batch size `B` of the graph being built.
    pub fn batch(&self) -> usize {
        self.g.batch
    }

    /// Set the MODEL.md section that the following nodes compute.
    pub fn section(&mut self, s: &'static str) {
        self.section = s;
    }

    /// Start a block of layers that the caller builds several times over; mark each
    /// repetition with [`Self::repeat`] and close the block with [`Self::end_repeat`].
    pub fn repeated_block(&mut self) -> BlockId {
        self.blocks += 1;
        BlockId(self.blocks - 1)
    }

    /// The nodes appended from here on are repetition `index` of `block`.
    pub fn repeat(&mut self, block: BlockId, index: usize) {
        self.repeat = Some(Repeat { block, index, step: 0 });
    }

    /// The nodes appended from here on are in no repeated block.
    pub fn end_repeat(&mut self) {
        self.repeat = None;
    }

    /// The shape of tensor `t`.
    pub fn shape(&self, t: TensorId) -> &[usize] {
        &self.g.tensors[t].shape
    }

    fn push_tensor(&mut self, name: String, shape: Vec<usize>, kind: TensorKind) -> TensorId {
        self.g.tensors.push(TensorDef { name, shape, kind, inter: None });
        self.g.tensors.len() - 1
    }

    /// Declare model input `name` (an `input.*` name) of the given shape.
    pub fn input(&mut self, name: &str, shape: &[usize]) -> TensorId {
        let t = self.push_tensor(name.to_string(), shape.to_vec(), TensorKind::Input);
        self.g.inputs.push((name.to_string(), t));
        t
    }

    /// A weight of weights.tsv viewed through `transform`; the shape follows from the stored one.
    pub fn weight_as(&mut self, source: &str, transform: Transform) -> TensorId {
        let spec = manifest::find(source).unwrap_or_else(|| panic!("weights.tsv has no `{source}`"));
        assert!(spec.in_preset(self.g.preset), "`{source}` is not a weight of preset {}", self.g.preset);
        let s = &spec.shape;
        let shape = match transform {
            // Reshape views keep [rows, last]: e.g. [4,4,11,96] -> [176,96], [1,1,a,b] -> [a,b].
            Transform::Reshape if s.len() == 1 => s.clone(),
            Transform::Reshape => vec![s[..s.len() - 1].iter().product(), s[s.len() - 1]],
            Transform::MhaIn => vec![s[1], s[0] * s[2]],
            Transform::TimeTaps => vec![8, s[3], s[4]],
            Transform::UpPhases => vec![2, 2, 2, 2, s[2], s[3]],
            Transform::SegRows => vec![crate::config::dims::ALL_ACTORS, s[1]],
        };
        let name = match transform {
            Transform::Reshape => source.to_string(),
            other => format!("{source}#{other:?}"),
        };
        if let Some(i) = self.g.tensors.iter().position(|t| t.name == name) {
            return i;
        }
        self.push_tensor(name, shape, TensorKind::Weight { source: source.to_string(), transform })
    }

    /// A weight of weights.tsv used with its stored shape, flattened to `[rows, last]`
    /// (`Transform::Reshape`).
    pub fn weight(&mut self, source: &str) -> TensorId {
        self.weight_as(source, Transform::Reshape)
    }

    /// Append a node computing a new activation tensor.
    pub fn node(&mut self, label: &str, op: Op, inputs: &[TensorId], out_shape: Vec<usize>) -> TensorId {
        let out = self.push_tensor(label.to_string(), out_shape, TensorKind::Activation);
        self.g.nodes.push(Node {
            section: self.section,
            label: label.to_string(),
            stage: stage_of(label),
            op,
            inputs: inputs.to_vec(),
            output: out,
            repeat: self.repeat,
        });
        if let Some(r) = &mut self.repeat {
            r.step += 1;
        }
        out
    }

    /// Name tensor `t` as MODEL.md section 14 intermediate `inter`.
    pub fn mark(&mut self, t: TensorId, inter: &str) {
        self.g.tensors[t].inter = Some(inter.to_string());
    }

    // ---- layer patterns -------------------------------------------------------------------

    /// Dense layer `prefix.weight` (+ `prefix.bias`), then `act`, then `+ residual`.
    pub fn dense(&mut self, prefix: &str, x: TensorId, bias: bool, act: Act, residual: Option<TensorId>) -> TensorId {
        let w = self.weight(&format!("{prefix}.weight"));
        self.dense_with(prefix, x, w, bias, act, residual)
    }

    /// Dense with an already-declared (possibly transformed) kernel tensor.
    pub fn dense_with(
        &mut self,
        prefix: &str,
        x: TensorId,
        w: TensorId,
        bias: bool,
        act: Act,
        residual: Option<TensorId>,
    ) -> TensorId {
        let k = self.shape(w)[0];
        let n = self.shape(w)[1];
        let xs = self.shape(x).to_vec();
        assert_eq!(*xs.last().unwrap(), k, "{prefix}: input width {xs:?} vs kernel {k}x{n}");
        let mut inputs = vec![x, w];
        if bias {
            inputs.push(self.weight(&format!("{prefix}.bias")));
        }
        let mut out = xs;
        *out.last_mut().unwrap() = n;
        if let Some(r) = residual {
            assert_eq!(self.shape(r), &out[..], "{prefix}: residual shape");
            inputs.push(r);
        }
        self.node(prefix, Op::Dense { act, bias, residual: residual.is_some() }, &inputs, out)
    }

    /// LayerNorm `prefix.gamma/.beta`.
    pub fn layer_norm(&mut self, prefix: &str, x: TensorId, eps: f32, act: Act) -> TensorId {
        let g = self.weight(&format!("{prefix}.gamma"));
        let b = self.weight(&format!("{prefix}.beta"));
        let s = self.shape(x).to_vec();
        self.node(prefix, Op::LayerNorm { eps, act }, &[x, g, b], s)
    }

    /// `a + b`, `b` either of `a`'s shape or missing axis `broadcast` (see [`Op::Add`]).
    pub fn add(&mut self, label: &str, a: TensorId, b: TensorId, broadcast: Option<usize>) -> TensorId {
        let s = self.shape(a).to_vec();
        let mut expect = s.clone();
        if let Some(ax) = broadcast {
            expect.remove(ax);
        }
        assert_eq!(self.shape(b), &expect[..], "{label}: add shapes");
        self.node(label, Op::Add { broadcast }, &[a, b], s)
    }

    /// `x[.., start..start+len, ..]` along `axis` (see [`Op::Slice`]).
    pub fn slice(&mut self, label: &str, x: TensorId, axis: usize, start: usize, len: usize) -> TensorId {
        let mut s = self.shape(x).to_vec();
        assert!(start + len <= s[axis]);
        s[axis] = len;
        self.node(label, Op::Slice { axis, start, len }, &[x], s)
    }

    /// The same data with a new shape of equal element count.
    pub fn reshape(&mut self, label: &str, x: TensorId, shape: &[usize]) -> TensorId {
        assert_eq!(self.shape(x).iter().product::<usize>(), shape.iter().product::<usize>(), "{label}: reshape");
        self.node(label, Op::Reshape, &[x], shape.to_vec())
    }

    /// Concatenation of `xs` along `axis`; the other axes must match.
    pub fn concat(&mut self, label: &str, xs: &[TensorId], axis: usize) -> TensorId {
        let mut s = self.shape(xs[0]).to_vec();
        s[axis] = xs.iter().map(|&x| self.shape(x)[axis]).sum();
        self.node(label, Op::Concat { axis }, xs, s)
    }

    /// Spatial window of `[..,H,W,C]` (see [`Op::Window`]).
    pub fn window(&mut self, label: &str, x: TensorId, top: isize, left: isize, h: usize, w: usize) -> TensorId {
        let mut s = self.shape(x).to_vec();
        let n = s.len();
        s[n - 3] = h;
        s[n - 2] = w;
        self.node(label, Op::Window { top, left, h, w }, &[x], s)
    }
}
