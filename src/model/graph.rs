//! The graph types: tensors, ops and nodes. Nothing here computes; `cpu` and `gpu` execute it.

use std::fmt;

/// A tensor of the graph, by index into [`Graph::tensors`].
pub type TensorId = usize;

/// An activation fused into the epilogue of an op.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Act {
    /// No activation (identity).
    None,
    /// GELU, tanh approximation (MODEL.md section 1).
    Gelu,
    /// ELU, alpha = 1.
    Elu,
    /// `scale * tanh(x)` (the FG-MSA offsets use scale 8).
    Tanh(f32),
}

/// How a stored weight is turned into the tensor an op consumes (done once at load).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Transform {
    /// The stored data, viewed with the op's shape (e.g. `[4,4,11,96]` as `[176,96]`).
    Reshape,
    /// MHA `query/key/value [h,D,d]` -> `[D, h*d]` (column `head*d + j`).
    MhaIn,
    /// TimeConv `[8,1,1,C,Co]` -> pre-summed taps `[8,C,Co]` (MODEL.md section 1).
    TimeTaps,
    /// 3x3 conv `[3,3,C,Co]` after nearest Up2 -> four 2x2 phase kernels `[2,2,2,2,C,Co]`
    /// indexed `[row phase, col phase, row tap, col tap]` (section 11).
    UpPhases,
    /// `traj.seg_embed.weight [2,384]` -> one row per actor `[64,384]` (section 9).
    SegRows,
}

/// What a tensor of the graph holds, and so where its data comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum TensorKind {
    /// A model input (`input.*` name).
    Input,
    /// A weight: stored tensor `source` of weights.tsv through `transform`.
    Weight {
        /// Name of the stored tensor in weights.tsv / the safetensors file.
        source: String,
        /// How the stored data is turned into this tensor.
        transform: Transform,
    },
    /// Produced by a node.
    Activation,
}

/// One tensor of the graph: its name, logical shape and kind. All tensors are `f32` row-major
/// (NHWC for images), whatever precision a backend stores them in.
#[derive(Clone, Debug)]
pub struct TensorDef {
    /// Unique name: the `input.*` name of an input, the stored name of a weight (`source#Transform`
    /// when transformed), the node label of an activation.
    pub name: String,
    /// Logical shape, outermost axis first (e.g. `[B,256,256,32]`).
    pub shape: Vec<usize>,
    /// Whether it is an input, a weight or an activation.
    pub kind: TensorKind,
    /// The MODEL.md section 14 intermediate this tensor is (`inter.encoder.embed`, ...).
    pub inter: Option<String>,
}

impl TensorDef {
    /// Number of elements (product of `shape`).
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
    /// Size in bytes as `f32` (`4 * numel`).
    pub fn bytes(&self) -> usize {
        4 * self.numel()
    }
}

/// Define the ops once: the [`Op`] enum, the field-less [`OpKind`] with its list
/// [`OpKind::ALL`] and each kind's name, from one entry per op. Everything that must handle
/// every op (the CPU evaluation, the GPU lowering, the FLOP count) matches on `Op` without a
/// catch-all arm, and the op-case table is checked against `OpKind::ALL`, so a new op that one
/// of them misses does not compile or fails a named test.
macro_rules! ops {
    ($($(#[$m:meta])* $v:ident $({ $($(#[$fm:meta])* $f:ident : $t:ty),* $(,)? })? => $name:literal,)+) => {
        /// The operations of the model. Shapes are those of the input/output tensors of the
        /// node; "leading" axes are flattened into independent rows/images/groups.
        #[derive(Clone, Debug, PartialEq)]
        pub enum Op {
            $($(#[$m])* $v $({ $($(#[$fm])* $f: $t),* })?,)+
        }

        /// Which op an [`Op`] is, without its parameters.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum OpKind {
            $(#[doc = concat!("[`Op::", stringify!($v), "`] (`", $name, "`).")] $v,)+
        }

        impl OpKind {
            /// Every op kind, in definition order.
            pub const ALL: &'static [OpKind] = &[$(OpKind::$v),+];
            /// Short name (the op in `strajnet graph`, the op-case families).
            pub fn name(self) -> &'static str {
                match self {
                    $(OpKind::$v => $name,)+
                }
            }
        }

        impl Op {
            /// Which op this is.
            pub fn kind(&self) -> OpKind {
                match self {
                    $(Op::$v { .. } => OpKind::$v,)+
                }
            }
        }
    };
}

ops! {
    /// `y = act(x·W + b) (+ r)`; inputs `x [..,K]`, `W [K,N]`, `b [N]` if `bias`, `r [..,N]` if
    /// `residual` (added after the activation).
    Dense {
        /// Activation applied to `x·W + b`.
        act: Act,
        /// Whether a bias input `b` follows `W`.
        bias: bool,
        /// Whether a residual input `r` is added after the activation.
        residual: bool,
    } => "dense",
    /// LayerNorm over the last axis, then `act`; inputs `x, gamma, beta`.
    LayerNorm {
        /// Added to the variance before the square root.
        eps: f32,
        /// Activation applied after the affine transform.
        act: Act,
    } => "layer_norm",
    /// `a + b`; `b` has `a`'s shape, or `a`'s shape without axis `broadcast` (repeated along it).
    Add {
        /// The axis of `a` that `b` lacks and is repeated along, or `None` when the shapes match.
        broadcast: Option<usize>,
    } => "add",
    /// `[B,H,W,C] -> [B,H/p,W/p,p*p*C]`, patch features ordered `(i, j, c)`: with a Dense after
    /// it, a `p x p` stride-`p` valid conv (section 4).
    Patchify {
        /// Patch side, also the stride.
        p: usize,
    } => "patchify",
    /// Spatial window of `[..,H,W,C]`: `y[r,c] = x[r+top, c+left]`, zero outside `x`
    /// (a centre crop with positive offsets, a zero pad with negative ones).
    Window {
        /// Row offset of the window in `x` (negative: zero rows above).
        top: isize,
        /// Column offset of the window in `x` (negative: zero columns to the left).
        left: isize,
        /// Output height in cells.
        h: usize,
        /// Output width in cells.
        w: usize,
    } => "window",
    /// Swin (shifted-)window attention (section 5 steps 2-5) on `qkv [B,S,S,3C]` with
    /// `rpe_table [225,heads]`; output `[B,S,S,C]` in the unshifted token order.
    WindowAttention {
        /// Number of attention heads (`C` is split evenly among them).
        heads: usize,
        /// Window side in tokens (`dims::WINDOW`).
        window: usize,
        /// Cyclic shift in tokens: 0 for a plain block, `window/2` for a shifted one.
        shift: usize,
    } => "window_attention",
    /// Patch-merging gather `[B,S,S,C] -> [B,S/2,S/2,4C]` (order (0,0),(1,0),(0,1),(1,1)).
    MergeGather => "merge_gather",
    /// Grouped 3x3 `same` conv; inputs `x [..,H,W,Cin]`, `W [9*Cin/g,Cout]` (the
    /// stored `[3,3,Cin/g,Cout]`, row `(i*3+j)*Cin/g + ci`), `b [Cout]`.
    GroupedConv3x3 {
        /// Number of channel groups (`Cin` and `Cout` are split evenly among them).
        groups: usize,
    } => "grouped_conv3x3",
    /// Per group `g`: `act(x[.., g*c..(g+1)*c] · P)`; inputs `x [B,H,W,g*c]`, `P [c,o]`;
    /// output `[B,g,H,W,o]` (the FG-MSA offsets, section 7 step 2).
    GroupProject {
        /// Number of groups `g` the channels are split into.
        groups: usize,
        /// Activation applied to each projection.
        act: Act,
    } => "group_project",
    /// `pos[b,g,r,c] = off[b,g,r,c] + (c, r)` (FG-MSA reference points, section 7 step 3).
    AddRefGrid => "add_ref_grid",
    /// FG-MSA attention (section 7 step 6); inputs `q, k, v [B,H,W,C]`, `pos [B,g,H,W,2]`,
    /// `rpe_table [31*31,g]` (row `a*31 + b`); output `[B,H,W,C]`.
    DeformAttention {
        /// Number of attention heads; also the number of offset groups `g` of `pos`.
        heads: usize,
    } => "deform_attention",
    /// `[B, rest] -> [B, n, rest]`.
    Repeat {
        /// Number of copies (the new axis 1).
        n: usize,
    } => "repeat",
    /// `x[.., start..start+len, ..]` along `axis`.
    Slice {
        /// The axis sliced.
        axis: usize,
        /// First index kept along `axis`.
        start: usize,
        /// Number of indices kept along `axis`.
        len: usize,
    } => "slice",
    /// Concatenate all inputs along `axis`.
    Concat {
        /// The axis the inputs are joined along (all other axes must match).
        axis: usize,
    } => "concat",
    /// Same data, new shape.
    Reshape => "reshape",
    /// Step validity `x[...,0] != 0` of actor features `[B,A,T,F] -> [B,A,T]` (0/1).
    StepMask => "step_mask",
    /// `OR` over the last axis of a 0/1 mask `[..,T] -> [..]`.
    AnyValid => "any_valid",
    /// `x[.., a, :] * m[.., a]`; inputs `x [..,A,D]`, `m [..,A]`.
    MaskRows => "mask_rows",
    /// Masked multi-head attention core (section 1, MHA) on projected `q [..,N,h*d]`,
    /// `k, v [..,M,h*d]`, then optional `qmask [..,N]` and `kmask [..,M]` (0/1): q is scaled
    /// by `1/sqrt(d)`, `logit += -1e10 * (1 - qmask[n]*kmask[m])`; output `[..,N,h*d]`.
    Attention {
        /// Number of heads `h`.
        heads: usize,
        /// Per-head width `d`.
        head_dim: usize,
        /// Whether a `qmask` input precedes `kmask` (the key mask is always present).
        query_mask: bool,
    } => "attention",
    /// Maximum over `axis`.
    MaxPool {
        /// The axis reduced (and removed).
        axis: usize,
    } => "max_pool",
    /// Nearest Up2 then 3x3 `same` conv, computed as four 2x2 phase convs on the low-resolution
    /// map; inputs `x [..,H,W,Cin]`, phase kernels `[2,2,2,2,Cin,Cout]`, `b`; output `[..,2H,2W,Cout]`.
    UpConv3x3 {
        /// Activation applied after the bias.
        act: Act,
    } => "up_conv3x3",
    /// 3x3 `same` conv; inputs `x [..,H,W,Cin]`, `W [9*Cin,Cout]` (row `(i*3+j)*Cin + ci`), `b`.
    Conv3x3 {
        /// Activation applied after the bias.
        act: Act,
    } => "conv3x3",
    /// TimeConv on a tensor repeated 8 times (section 1): `y[b,t] = act(x[b]·Keff[t] + bias)
    /// (+ r[b,t])`; inputs `x [B,H,W,C]`, `Keff [8,C,Co]`, `bias`, `r [B,8,H,W,Co]` if `residual`.
    TimeConv {
        /// Activation applied after the bias.
        act: Act,
        /// Whether the residual input `r` is added after the activation.
        residual: bool,
    } => "time_conv",
    /// Output assembly (section 12): `occ, flow [B,8,H,W,2] -> logits [B,H,W,32]`, channel `4k+c`.
    Logits => "logits",
}

impl Op {
    /// Short name of the op ([`OpKind::name`]): the op in `strajnet graph` and the family its
    /// op cases are filed under.
    pub fn family(&self) -> &'static str {
        self.kind().name()
    }
}

/// A block of layers the model builds several times over (cross-attention's eight waypoints),
/// numbered by the builder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BlockId(pub usize);

/// A node's place in a repeated block: repetition `index` of `block`, the `step`-th node that
/// repetition appends. The nodes with the same block and step are the same layer once per
/// repetition (what the GPU planner may batch into one dispatch); labels play no part in it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Repeat {
    /// The block.
    pub block: BlockId,
    /// Which repetition (a waypoint: 0..8).
    pub index: usize,
    /// The node's position within its repetition.
    pub step: usize,
}

/// One step of the model.
#[derive(Clone, Debug)]
pub struct Node {
    /// MODEL.md section number (`"5"`, `"7"`, ...).
    pub section: &'static str,
    /// Hierarchical label, e.g. `encoder.stage1.block0.attn`.
    pub label: String,
    /// The stage the node belongs to (`encoder.stage1`, `decoder.up2`, ...): consecutive nodes of
    /// one stage are timed together on both backends and form one compute pass on the GPU.
    pub stage: String,
    /// What the node computes.
    pub op: Op,
    /// Input tensors, in the order the op documents.
    pub inputs: Vec<TensorId>,
    /// The tensor the node writes.
    pub output: TensorId,
    /// Where the node sits in a repeated block, if it is in one.
    pub repeat: Option<Repeat>,
}

/// The whole model for one preset and batch size.
#[derive(Clone, Debug)]
pub struct Graph {
    /// The model preset (widths, depths) the graph was built for.
    pub preset: crate::config::Preset,
    /// Batch size `B`: the leading axis of every input and activation.
    pub batch: usize,
    /// Every tensor, indexed by [`TensorId`].
    pub tensors: Vec<TensorDef>,
    /// The nodes in execution order (each reads only tensors produced earlier).
    pub nodes: Vec<Node>,
    /// `input.*` name -> tensor.
    pub inputs: Vec<(String, TensorId)>,
    /// The logits tensor `[B,256,256,32]`.
    pub output: TensorId,
}

/// FLOPs (2 per multiply-add) counted two ways. `model`: as MODEL.md section 16 counts the
/// model (the matrix products and convolutions as the authors' code defines them: an Up2 + 3x3
/// conv as a 3x3 conv on the upsampled map, a TimeConv as its 8-tap Conv3D; element-wise work
/// not counted), the figure to compare models and implementations by. `executed`: the arithmetic
/// both executors actually do (the Up2 convs as four 2x2 phase convs on the low-resolution map,
/// 4/9 of the model's count; a TimeConv on a repeated input as one product with pre-summed taps,
/// 1/8; plus a rough count of the element-wise work), the figure rates (GFLOP/s) and roofline
/// bounds are computed from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Flops {
    /// As MODEL.md section 16 counts the model.
    pub model: u64,
    /// As the executors run it.
    pub executed: u64,
}

impl std::ops::Add for Flops {
    type Output = Flops;
    fn add(self, o: Flops) -> Flops {
        Flops { model: self.model + o.model, executed: self.executed + o.executed }
    }
}

impl std::ops::AddAssign for Flops {
    fn add_assign(&mut self, o: Flops) {
        *self = *self + o;
    }
}

impl std::iter::Sum for Flops {
    fn sum<I: Iterator<Item = Flops>>(it: I) -> Flops {
        it.fold(Flops::default(), |a, b| a + b)
    }
}

/// A run of consecutive nodes of one stage (see [`Node::stage`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stage {
    /// Stage name, as in [`Node::stage`].
    pub name: String,
    /// The MODEL.md section of the stage's first node.
    pub section: &'static str,
    /// The node indices (into [`Graph::nodes`]) of the stage.
    pub nodes: std::ops::Range<usize>,
}

/// The stage a node label belongs to: the first two label parts for the encoder and decoder
/// (`encoder.stage1`, `decoder.up2`), the patch embeddings and skips grouped, the first part
/// elsewhere (`fgmsa`, `traj`, `cross`, `output`), the cross-attention queries on their own.
pub fn stage_of(label: &str) -> String {
    let parts: Vec<&str> = label.split('.').collect();
    match parts.as_slice() {
        ["encoder", "patch_embed" | "flow_norm" | "embed" | "embed_norm", ..] => "encoder.patch_embed".into(),
        ["encoder", "skip", ..] => "encoder.skips".into(),
        [a @ ("encoder" | "decoder"), b, ..] => format!("{a}.{b}"),
        ["cross", "query", ..] => "queries".into(),
        [a, ..] => a.to_string(),
        [] => String::new(),
    }
}

impl Graph {
    /// The definition of tensor `id`.
    pub fn tensor(&self, id: TensorId) -> &TensorDef {
        &self.tensors[id]
    }
    /// The tensor of model input `name` (`input.ogm`, ... as in `crate::io`). Panics if there is none.
    pub fn input(&self, name: &str) -> TensorId {
        self.inputs.iter().find(|(n, _)| n == name).unwrap_or_else(|| panic!("graph has no input `{name}`")).1
    }
    /// Tensors that are weights, in first-use order.
    pub fn weights(&self) -> impl Iterator<Item = (TensorId, &TensorDef)> {
        self.tensors.iter().enumerate().filter(|(_, t)| matches!(t.kind, TensorKind::Weight { .. }))
    }

    /// The FLOPs of node `n`, as the model defines the op and as both executors run it: the one
    /// definition of both counts (see [`Flops`]).
    pub fn op_flops(&self, n: &Node) -> Flops {
        let sh = |i: usize| &self.tensors[n.inputs[i]].shape;
        let out = &self.tensors[n.output].shape;
        let numel = |s: &Vec<usize>| s.iter().product::<usize>() as u64;
        let last = |s: &Vec<usize>| *s.last().unwrap() as u64;
        let same = |f: u64| Flops { model: f, executed: f };
        match &n.op {
            Op::Dense { .. } => same(2 * numel(out) * last(sh(0))),
            // MODEL.md: a 3x3 conv on the upsampled map (9 taps per output); run as four 2x2
            // phase convs on the low-resolution map (4 taps per output).
            Op::UpConv3x3 { .. } => Flops { model: 2 * numel(out) * 9 * last(sh(0)), executed: 2 * numel(out) * 4 * last(sh(0)) },
            Op::Conv3x3 { .. } => same(2 * numel(out) * 9 * last(sh(0))),
            Op::GroupedConv3x3 { groups } => same(2 * numel(out) * 9 * last(sh(0)) / *groups as u64),
            // MODEL.md: the Conv3D's 8 taps per output step; run with the taps pre-summed (the
            // input is one tensor repeated 8 times), one product per step.
            Op::TimeConv { .. } => Flops { model: 2 * numel(out) * last(sh(0)) * 8, executed: 2 * numel(out) * last(sh(0)) },
            Op::GroupProject { .. } => same(2 * numel(out) * sh(1)[0] as u64),
            Op::WindowAttention { window, .. } => {
                // q·k and a·v: per token, 2 * (window^2) * C MACs.
                let c = last(out);
                same(4 * numel(out) / c * (window * window) as u64 * c)
            }
            Op::DeformAttention { .. } => {
                // Every token of an image attends to every token of the same image.
                let per_image = (out[1] * out[2]) as u64;
                same(4 * numel(out) * per_image)
            }
            Op::Attention { .. } => {
                let m = self.tensors[n.inputs[1]].shape[self.tensors[n.inputs[1]].shape.len() - 2] as u64;
                same(4 * numel(out) * m)
            }
            // Element-wise work: section 16 counts none of it; the executed count a rough figure.
            Op::LayerNorm { .. } => Flops { model: 0, executed: 8 * numel(out) },
            Op::Add { .. }
            | Op::Patchify { .. }
            | Op::Window { .. }
            | Op::MergeGather
            | Op::AddRefGrid
            | Op::Repeat { .. }
            | Op::Slice { .. }
            | Op::Concat { .. }
            | Op::Reshape
            | Op::StepMask
            | Op::AnyValid
            | Op::MaskRows
            | Op::MaxPool { .. }
            | Op::Logits => Flops { model: 0, executed: numel(out) },
        }
    }

    /// FLOPs of node `n` as executed ([`Flops::executed`] of [`Graph::op_flops`]).
    pub fn flops(&self, n: &Node) -> u64 {
        self.op_flops(n).executed
    }

    /// FLOPs of node `n` as the model defines its op ([`Flops::model`] of [`Graph::op_flops`]).
    pub fn model_flops(&self, n: &Node) -> u64 {
        self.op_flops(n).model
    }

    /// [`Graph::op_flops`] summed over `nodes` (a stage's, a step's).
    pub fn nodes_flops(&self, nodes: impl IntoIterator<Item = usize>) -> Flops {
        nodes.into_iter().map(|i| self.op_flops(&self.nodes[i])).sum()
    }

    /// Both counts for one forward pass of the batch (all nodes).
    pub fn pass_flops(&self) -> Flops {
        self.nodes_flops(0..self.nodes.len())
    }

    /// FLOPs of one forward pass of the batch as executed (the sum of [`Graph::flops`]).
    pub fn total_flops(&self) -> u64 {
        self.pass_flops().executed
    }

    /// The stages in execution order (maximal runs of consecutive nodes with one stage name).
    pub fn stages(&self) -> Vec<Stage> {
        let mut out: Vec<Stage> = Vec::new();
        for (i, n) in self.nodes.iter().enumerate() {
            match out.last_mut() {
                Some(s) if s.name == n.stage => s.nodes.end = i + 1,
                _ => out.push(Stage { name: n.stage.clone(), section: n.section, nodes: i..i + 1 }),
            }
        }
        out
    }

    /// A graph of one node computing `op` on inputs `in0, in1, ...` (all graph inputs, in the
    /// op's input order) with output `out`: how single kernels are run and tested.
    pub fn single_op(op: &Op, input_shapes: &[&[usize]], out_shape: &[usize]) -> Graph {
        let input =
            |i: usize, s: &[usize]| TensorDef { name: format!("in{i}"), shape: s.to_vec(), kind: TensorKind::Input, inter: None };
        let mut tensors: Vec<TensorDef> = input_shapes.iter().enumerate().map(|(i, s)| input(i, s)).collect();
        let out = tensors.len();
        tensors.push(TensorDef { name: "out".into(), shape: out_shape.to_vec(), kind: TensorKind::Activation, inter: None });
        Graph {
            preset: crate::config::Preset::Paper,
            batch: 1,
            inputs: (0..out).map(|i| (format!("in{i}"), i)).collect(),
            nodes: vec![Node {
                section: "op",
                label: op.family().to_string(),
                stage: op.family().to_string(),
                op: op.clone(),
                inputs: (0..out).collect(),
                output: out,
                repeat: None,
            }],
            tensors,
            output: out,
        }
    }

    /// The nodes `range` as a graph of their own: the tensors they read that are produced before
    /// the range (activations or model inputs) become its inputs, named as in `self`; weights
    /// stay weights; the output is the last node's. Returns the graph and, for each of its
    /// inputs, the tensor of `self` it stands for.
    pub fn subgraph(&self, range: std::ops::Range<usize>) -> (Graph, Vec<TensorId>) {
        let mut new_id: Vec<Option<TensorId>> = vec![None; self.tensors.len()];
        let mut tensors = Vec::new();
        let mut inputs = Vec::new();
        let mut sources = Vec::new();
        let mut nodes = Vec::new();
        for node in &self.nodes[range] {
            let mut ins = Vec::with_capacity(node.inputs.len());
            for &t in &node.inputs {
                let id = *new_id[t].get_or_insert_with(|| {
                    let mut td = self.tensors[t].clone();
                    if !matches!(td.kind, TensorKind::Weight { .. }) {
                        td.kind = TensorKind::Input;
                        inputs.push((td.name.clone(), tensors.len()));
                        sources.push(t);
                    }
                    tensors.push(td);
                    tensors.len() - 1
                });
                ins.push(id);
            }
            tensors.push(self.tensors[node.output].clone());
            new_id[node.output] = Some(tensors.len() - 1);
            nodes.push(Node { inputs: ins, output: tensors.len() - 1, ..node.clone() });
        }
        let output = nodes.last().map_or(0, |n| n.output);
        (Graph { preset: self.preset, batch: self.batch, tensors, nodes, inputs, output }, sources)
    }

    /// The MODEL.md section 14 intermediates of the graph, in tensor order.
    pub fn intermediates(&self) -> Vec<TensorId> {
        (0..self.tensors.len()).filter(|&t| self.tensors[t].inter.is_some()).collect()
    }
}

impl fmt::Display for Op {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self:?}")
    }
}
