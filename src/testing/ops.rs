//! One table of op cases, shared by the CPU-vs-GPU kernel tests (`tests/gpu_kernels.rs`, every
//! case on every available device and kernel variant, in the spirit of ggml's test-backend-ops
//! and candle's `test_device!`), the CPU kernel-set tests (`tests/cpu_kernels.rs`, every case on
//! every CPU kernel set the machine runs, [`cpu_check`]) and the kernel benchmarks
//! (`benches/ops.rs`).
//!
//! A case is a small graph: one op (odd sizes, batch > 1, masked rows, offsets leaving the grid,
//! bindings split across dispatches) or a part of the model graph where the GPU planner fuses
//! (cross-attention's batched waypoints, epilogue adds, in-place slices and concatenations),
//! with an input generator and a tolerance (relative L2 and max abs, per precision). The oracle
//! is the CPU path, node by node ([`cpu_reference`]). Inputs come from a seed: [`DEFAULT_SEED`]
//! unless the caller passes another (the tests read `STRAJNET_TEST_SEED`; the library reads no
//! environment variable).
//!
//! ```no_run
//! use strajnet::testing::ops::{cases, OpDevice, DEFAULT_SEED};
//! for dev in OpDevice::all().unwrap() {
//!     for v in dev.variants() {
//!         for case in cases() {
//!             let r = dev.check(&case, v, DEFAULT_SEED).unwrap();
//!             assert!(r.passed, "{}: {r}", case.name());
//!         }
//!     }
//! }
//! ```

use crate::config::Preset;
use crate::cpu::kernels::KernelSet;
use crate::cpu::CpuModel;
#[cfg(feature = "gpu")]
use crate::error::Error;
use crate::error::Result;
#[cfg(feature = "gpu")]
use crate::exec::ExecSession;
use crate::exec::{Capture, ExecModel};
use crate::model::{Act, Graph, Op};
use crate::options::{CpuKernels, Precision};
use crate::tensors::Array;
use crate::weights::PreparedWeights;
use std::sync::{Arc, OnceLock};

/// The seed of the inputs when none is asked for.
pub const DEFAULT_SEED: u64 = 0x005E_ED0F_CA5E;

/// Acceptance limits of one comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// Relative L2 error `||got - want|| / ||want||`.
    pub rel_l2: f64,
    /// Largest absolute difference.
    pub max_abs: f64,
}

/// The per-op limits in f32 (the GPU computes in f32 like the CPU; only the order of sums
/// differs).
pub const F32_OP: Tolerance = Tolerance { rel_l2: 2e-6, max_abs: 1e-4 };
/// Limits for cases of several nodes in f32 (the golden tolerance).
pub const F32_GRAPH: Tolerance = Tolerance { rel_l2: 1e-5, max_abs: 1e-3 };
/// Limits in f16 storage (inputs, weights and every stored tensor rounded to 11 bits).
pub const F16: Tolerance = Tolerance { rel_l2: 1e-2, max_abs: 0.25 };

struct Rng(u64);

impl Rng {
    fn new(seed: u64, salt: u64) -> Rng {
        Rng((seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15)) | 1)
    }
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self, shape: &[usize], scale: f32) -> Array {
        let n = shape.iter().product();
        Array::new(shape, (0..n).map(|_| ((self.next() * 2.0 - 1.0) as f32) * scale).collect())
    }
    fn mask(&mut self, shape: &[usize], p_one: f64) -> Array {
        let n = shape.iter().product();
        Array::new(shape, (0..n).map(|_| (self.next() < p_one) as u8 as f32).collect())
    }
}

type GenFn = Arc<dyn Fn(&mut Rng, &[usize]) -> Array + Send + Sync>;

/// One input of a case: its shape and how its values are drawn.
#[derive(Clone)]
struct Gen {
    shape: Vec<usize>,
    f: GenFn,
}

fn normal(shape: &[usize], scale: f32) -> Gen {
    Gen { shape: shape.to_vec(), f: Arc::new(move |r, s| r.normal(s, scale)) }
}

fn mask(shape: &[usize], p: f64) -> Gen {
    Gen { shape: shape.to_vec(), f: Arc::new(move |r, s| r.mask(s, p)) }
}

fn with(shape: &[usize], f: impl Fn(&mut Rng, &[usize]) -> Array + Send + Sync + 'static) -> Gen {
    Gen { shape: shape.to_vec(), f: Arc::new(f) }
}

#[derive(Clone)]
enum Body {
    /// One op on generated inputs.
    Op { op: Op, inputs: Vec<Gen>, out: Vec<usize> },
    /// Nodes of the model graph (preset, batch, node range) on the values a CPU run of
    /// synthetic inputs gives them (plus seeded noise), with the deterministic weights.
    Model { preset: Preset, batch: usize, first: String, last: String },
}

/// One case of the table.
#[derive(Clone)]
pub struct OpCase {
    name: String,
    family: &'static str,
    body: Body,
    f32_tol: Tolerance,
    f16_tol: Tolerance,
    salt: u64,
    /// A binding limit to plan with (to force split dispatches) and the dispatches expected.
    max_binding: Option<u64>,
    min_dispatches: usize,
    /// The planning error expected instead of a result (words it must contain).
    expect_error: Option<Vec<&'static str>>,
}

impl std::fmt::Debug for OpCase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "OpCase({})", self.name)
    }
}

impl OpCase {
    fn op(name: &str, op: Op, inputs: Vec<Gen>, out: &[usize]) -> OpCase {
        OpCase {
            name: name.to_string(),
            family: op.family(),
            body: Body::Op { op, inputs, out: out.to_vec() },
            f32_tol: F32_OP,
            f16_tol: F16,
            salt: fxhash(name),
            max_binding: None,
            min_dispatches: 1,
            expect_error: None,
        }
    }
    fn model(name: &str, family: &'static str, preset: Preset, batch: usize, first: &str, last: &str) -> OpCase {
        OpCase {
            name: name.to_string(),
            family,
            body: Body::Model { preset, batch, first: first.into(), last: last.into() },
            f32_tol: F32_GRAPH,
            f16_tol: F16,
            salt: fxhash(name),
            max_binding: None,
            min_dispatches: 1,
            expect_error: None,
        }
    }
    fn split(mut self, max_binding: u64) -> OpCase {
        self.max_binding = Some(max_binding);
        self.min_dispatches = 2;
        self
    }

    /// The case's name (unique in the table).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The op family it is filed under (`dense`, `layer_norm`, ..., or `fused` for model parts).
    pub fn family(&self) -> &'static str {
        self.family
    }
    /// Whether the case runs a part of the model graph (several nodes, fused on the GPU).
    pub fn is_model_part(&self) -> bool {
        matches!(self.body, Body::Model { .. })
    }
    /// Every op family the case's graph contains.
    pub fn families(&self) -> Vec<&'static str> {
        let g = self.graph();
        let mut f: Vec<&'static str> = g.nodes.iter().map(|n| n.op.family()).collect();
        f.sort();
        f.dedup();
        f
    }
    /// The shapes of the case's inputs and of its output.
    pub fn shapes(&self) -> (Vec<Vec<usize>>, Vec<usize>) {
        let g = self.graph();
        (g.inputs.iter().map(|(_, t)| g.tensor(*t).shape.clone()).collect(), g.tensor(g.output).shape.clone())
    }
    /// The acceptance limits in `precision`.
    pub fn tolerance(&self, precision: Precision) -> Tolerance {
        match precision {
            Precision::F32 => self.f32_tol,
            Precision::F16 => self.f16_tol,
        }
    }
    /// FLOPs of the case as executed (for benchmarks).
    pub fn flops(&self) -> u64 {
        self.graph().total_flops()
    }

    fn graph(&self) -> Arc<Graph> {
        match &self.body {
            Body::Op { op, inputs, out } => {
                let shapes: Vec<&[usize]> = inputs.iter().map(|g| &g.shape[..]).collect();
                Arc::new(Graph::single_op(op, &shapes, out))
            }
            Body::Model { preset, batch, first, last } => model_part(*preset, *batch, first, last).graph.clone(),
        }
    }

    /// The case's inputs for `seed`.
    pub fn inputs(&self, seed: u64) -> CaseInputs {
        let mut r = Rng::new(seed, self.salt);
        match &self.body {
            Body::Op { inputs, .. } => CaseInputs(inputs.iter().map(|g| (g.f)(&mut r, &g.shape)).collect()),
            Body::Model { preset, batch, first, last } => {
                let part = model_part(*preset, *batch, first, last);
                // The values of a real run, with seeded noise on everything that is not a mask.
                let arrays = part
                    .feeds
                    .iter()
                    .map(|a| {
                        if a.data.iter().all(|&v| v == 0.0 || v == 1.0) {
                            a.clone()
                        } else {
                            let scale = (a.data.iter().map(|v| v.abs()).sum::<f32>() / a.len().max(1) as f32).max(1e-3) * 0.05;
                            let noise = r.normal(&a.shape, scale);
                            Array::new(&a.shape, a.data.iter().zip(&noise.data).map(|(x, e)| x + e).collect())
                        }
                    })
                    .collect();
                CaseInputs(arrays)
            }
        }
    }
}

/// A case's input arrays (opaque).
#[derive(Clone, Debug)]
pub struct CaseInputs(Vec<Array>);

impl CaseInputs {
    /// The arrays, in the case graph's input order.
    pub fn arrays(&self) -> &[Array] {
        &self.0
    }
}

fn fxhash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

/// A part of the model graph with the values it reads in a real run and its weights.
struct ModelPart {
    graph: Arc<Graph>,
    feeds: Vec<Array>,
    weights: Arc<PreparedWeights>,
}

fn model_part(preset: Preset, batch: usize, first: &str, last: &str) -> Arc<ModelPart> {
    type Cache = std::sync::Mutex<Vec<((Preset, usize, String, String), Arc<ModelPart>)>>;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let key = (preset, batch, first.to_string(), last.to_string());
    let cache = CACHE.get_or_init(Default::default);
    if let Some((_, p)) = cache.lock().unwrap().iter().find(|(k, _)| *k == key) {
        return p.clone();
    }
    let full = Arc::new(crate::model::build(preset, batch));
    let weights = Arc::new(PreparedWeights::new(&full, &crate::weights::Weights::deterministic(preset, 1)));
    let pos = |label: &str| full.nodes.iter().position(|n| n.label == label).unwrap_or_else(|| panic!("no node `{label}`"));
    let range = pos(first)..pos(last) + 1;
    let (sub, sources) = full.subgraph(range);
    let inputs = crate::Inputs::synthetic(preset, batch);
    let feeds_full: Vec<&Array> = full.inputs.iter().map(|(n, _)| inputs.by_name(n).unwrap()).collect();
    let cpu = CpuModel::new(weights.clone(), None, KernelSet::best()).expect("cpu model");
    let run = cpu.session().unwrap().run(&full, &feeds_full, Capture::All, false).expect("cpu run");
    let value = |t: usize| -> Array {
        if let Some(i) = full.inputs.iter().position(|(_, id)| *id == t) {
            return feeds_full[i].clone();
        }
        run.captured.iter().find(|(id, _)| *id == t).map(|(_, a)| a.clone()).expect("captured")
    };
    let part = Arc::new(ModelPart { graph: Arc::new(sub), feeds: sources.into_iter().map(value).collect(), weights });
    cache.lock().unwrap().push((key, part.clone()));
    part
}

/// The CPU path's result for a case (node by node, one thread, the best kernel set: the oracle
/// of the GPU checks).
pub fn cpu_reference(case: &OpCase, inputs: &CaseInputs) -> Result<Array> {
    cpu_run(case, inputs, KernelSet::best(), Some(1))
}

/// The case on the CPU path with `kernels` on `threads` threads (`None`: one per core).
fn cpu_run(case: &OpCase, inputs: &CaseInputs, kernels: KernelSet, threads: Option<usize>) -> Result<Array> {
    let (graph, weights) = match &case.body {
        Body::Op { .. } => (case.graph(), Arc::new(PreparedWeights::default())),
        Body::Model { preset, batch, first, last } => {
            let p = model_part(*preset, *batch, first, last);
            (p.graph.clone(), p.weights.clone())
        }
    };
    let model = CpuModel::new(weights, threads, kernels)?;
    let feeds: Vec<&Array> = inputs.0.iter().collect();
    Ok(model.session()?.run(&graph, &feeds, Capture::None, false)?.output)
}

/// Run a case on the CPU path with the kernel set `kernels` (on every core) and compare it with
/// an independent implementation on the same CPU: the fallback (the `gemm` crate) for the own
/// kernels, the best own set for the fallback (itself where the CPU has no own set). Planning
/// error cases (GPU limits) pass without running.
pub fn cpu_check(case: &OpCase, kernels: CpuKernels, seed: u64) -> Result<CaseResult> {
    let set = KernelSet::resolve(kernels)?;
    let tolerance = case.tolerance(Precision::F32);
    if case.expect_error.is_some() {
        return Ok(CaseResult { rel_l2: 0.0, max_abs: 0.0, dispatches: 0, tolerance, passed: true, problem: None });
    }
    let oracle = if set == KernelSet::Fallback { KernelSet::best() } else { KernelSet::Fallback };
    let inputs = case.inputs(seed);
    let want = cpu_run(case, &inputs, oracle, Some(1))?;
    let got = cpu_run(case, &inputs, set, None)?;
    let problem = if got.shape != want.shape {
        Some(format!("shape {:?}, expected {:?}", got.shape, want.shape))
    } else if !got.data.iter().all(|v| v.is_finite()) {
        Some(format!("non-finite values with the {} kernels", set.name()))
    } else {
        None
    };
    let (rel_l2, max_abs, _) =
        if problem.is_none() { super::error_stats(&got.data, &want.data) } else { (f64::NAN, f64::NAN, 0) };
    let passed = problem.is_none() && rel_l2 < tolerance.rel_l2 && max_abs < tolerance.max_abs;
    Ok(CaseResult { rel_l2, max_abs, dispatches: 0, tolerance, passed, problem })
}

/// The ops with no case in the table (by [`crate::model::OpKind::name`]): none, or a new op was
/// added without one. `Reshape` needs none: it only aliases its input and dispatches nothing.
pub fn ops_without_a_case() -> Vec<&'static str> {
    let table = cases();
    crate::model::OpKind::ALL
        .iter()
        .map(|k| k.name())
        .filter(|&name| name != "reshape" && !table.iter().any(|c| c.family() == name))
        .collect()
}

/// The whole table.
pub fn cases() -> Vec<OpCase> {
    let mut v = vec![];
    dense_cases(&mut v);
    layer_norm_cases(&mut v);
    elementwise_cases(&mut v);
    attention_cases(&mut v);
    fgmsa_cases(&mut v);
    conv_cases(&mut v);
    limit_cases(&mut v);
    model_part_cases(&mut v);
    v
}

/// Dense: every epilogue, several tiles, long K, channels multiples of 4 (vec4 loads).
fn dense_cases(v: &mut Vec<OpCase>) {
    let dense = |act, bias, residual| Op::Dense { act, bias, residual };
    v.push(OpCase::op(
        "dense gelu bias residual",
        dense(Act::Gelu, true, true),
        vec![normal(&[3, 5, 7], 1.0), normal(&[7, 9], 0.5), normal(&[9], 0.5), normal(&[3, 5, 9], 1.0)],
        &[3, 5, 9],
    ));
    v.push(OpCase::op(
        "dense elu no bias",
        dense(Act::Elu, false, false),
        vec![normal(&[3, 5, 7], 1.0), normal(&[7, 9], 0.5)],
        &[3, 5, 9],
    ));
    v.push(OpCase::op(
        "dense tanh*8 bias",
        dense(Act::Tanh(8.0), true, false),
        vec![normal(&[3, 5, 7], 1.0), normal(&[7, 9], 0.5), normal(&[9], 0.5)],
        &[3, 5, 9],
    ));
    v.push(OpCase::op(
        "dense 134x131x77",
        dense(Act::None, true, false),
        vec![normal(&[2, 67, 131], 1.0), normal(&[131, 77], 0.2), normal(&[77], 0.5)],
        &[2, 67, 77],
    ));
    v.push(OpCase::op(
        "dense 135x132x76 residual",
        dense(Act::Elu, true, true),
        vec![normal(&[3, 45, 132], 1.0), normal(&[132, 76], 0.2), normal(&[76], 0.5), normal(&[3, 45, 76], 1.0)],
        &[3, 45, 76],
    ));
    v.push(
        OpCase::op(
            "dense split",
            dense(Act::Gelu, true, true),
            vec![normal(&[1024, 48], 1.0), normal(&[48, 40], 0.3), normal(&[40], 0.3), normal(&[1024, 40], 1.0)],
            &[1024, 40],
        )
        .split(64 * 1024),
    );
}

/// LayerNorm: both eps, an activation, C below and above the workgroup size.
fn layer_norm_cases(v: &mut Vec<OpCase>) {
    v.push(OpCase::op(
        "layer_norm eps 1e-3 gelu",
        Op::LayerNorm { eps: 1e-3, act: Act::Gelu },
        vec![normal(&[5, 13], 2.0), normal(&[13], 1.0), normal(&[13], 1.0)],
        &[5, 13],
    ));
    v.push(OpCase::op(
        "layer_norm eps 1e-5",
        Op::LayerNorm { eps: 1e-5, act: Act::None },
        vec![normal(&[2, 9, 96], 3.0), normal(&[96], 1.0), normal(&[96], 1.0)],
        &[2, 9, 96],
    ));
}

/// Element-wise and data movement; the actor masks.
fn elementwise_cases(v: &mut Vec<OpCase>) {
    // Element-wise and data movement.
    v.push(OpCase::op("add", Op::Add { broadcast: None }, vec![normal(&[2, 3, 4], 1.0), normal(&[2, 3, 4], 1.0)], &[2, 3, 4]));
    v.push(OpCase::op(
        "add broadcast 0",
        Op::Add { broadcast: Some(0) },
        vec![normal(&[2, 3, 4], 1.0), normal(&[3, 4], 1.0)],
        &[2, 3, 4],
    ));
    v.push(OpCase::op(
        "add broadcast 1",
        Op::Add { broadcast: Some(1) },
        vec![normal(&[2, 3, 4], 1.0), normal(&[2, 4], 1.0)],
        &[2, 3, 4],
    ));
    v.push(OpCase::op("patchify 4", Op::Patchify { p: 4 }, vec![normal(&[2, 8, 12, 3], 1.0)], &[2, 2, 3, 48]));
    v.push(OpCase::op(
        "window crop",
        Op::Window { top: 1, left: 2, h: 3, w: 4 },
        vec![normal(&[2, 6, 7, 3], 1.0)],
        &[2, 3, 4, 3],
    ));
    v.push(OpCase::op(
        "window pad",
        Op::Window { top: -2, left: -1, h: 9, w: 10 },
        vec![normal(&[2, 6, 7, 3], 1.0)],
        &[2, 9, 10, 3],
    ));
    v.push(OpCase::op("merge gather", Op::MergeGather, vec![normal(&[2, 6, 6, 5], 1.0)], &[2, 3, 3, 20]));
    v.push(OpCase::op("repeat 3", Op::Repeat { n: 3 }, vec![normal(&[2, 4, 5], 1.0)], &[2, 3, 4, 5]));
    v.push(OpCase::op("slice axis 1", Op::Slice { axis: 1, start: 2, len: 3 }, vec![normal(&[2, 7, 4], 1.0)], &[2, 3, 4]));
    v.push(OpCase::op("slice axis 2", Op::Slice { axis: 2, start: 1, len: 2 }, vec![normal(&[2, 7, 4], 1.0)], &[2, 7, 2]));
    v.push(OpCase::op(
        "concat axis 1",
        Op::Concat { axis: 1 },
        vec![normal(&[2, 7, 4], 1.0), normal(&[2, 5, 4], 1.0)],
        &[2, 12, 4],
    ));
    v.push(OpCase::op(
        "concat axis 2",
        Op::Concat { axis: 2 },
        vec![normal(&[2, 7, 4], 1.0), normal(&[2, 7, 3], 1.0)],
        &[2, 7, 7],
    ));
    // Actor features with invalid steps, and one actor with no valid step at all.
    let features = |r: &mut Rng, s: &[usize]| {
        let mut f = r.normal(s, 1.0);
        let (t, fe) = (s[2], s[3]);
        for (i, v) in f.data.iter_mut().enumerate() {
            if (i / fe) % 3 == 0 || i / (t * fe) == 4 {
                *v = 0.0;
            }
        }
        f
    };
    v.push(OpCase::op("step mask", Op::StepMask, vec![with(&[2, 5, 11, 8], features)], &[2, 5, 11]));
    v.push(OpCase::op(
        "any valid",
        Op::AnyValid,
        vec![with(&[2, 5, 11], move |r, _| {
            let f = features(r, &[2, 5, 11, 8]);
            super::cpu_eval_op(&Op::StepMask, &[&f], &[2, 5, 11]).unwrap()
        })],
        &[2, 5],
    ));
    v.push(OpCase::op("mask rows", Op::MaskRows, vec![normal(&[2, 5, 7], 1.0), mask(&[2, 5], 0.5)], &[2, 5, 7]));
    v.push(OpCase::op("max pool axis 2", Op::MaxPool { axis: 2 }, vec![normal(&[2, 3, 11, 5], 1.0)], &[2, 3, 5]));
    v.push(OpCase::op("add ref grid", Op::AddRefGrid, vec![normal(&[2, 3, 4, 5, 2], 3.0)], &[2, 3, 4, 5, 2]));
    v.push(OpCase::op("logits", Op::Logits, vec![normal(&[2, 8, 3, 5, 2], 1.0), normal(&[2, 8, 3, 5, 2], 1.0)], &[2, 3, 5, 32]));
    v.push(OpCase::op(
        "group project tanh*8",
        Op::GroupProject { groups: 3, act: Act::Tanh(8.0) },
        vec![normal(&[2, 4, 5, 12], 1.0), normal(&[4, 2], 1.0)],
        &[2, 3, 4, 5, 2],
    ));
}

/// Swin window attention and the masked MHA core.
fn attention_cases(v: &mut Vec<OpCase>) {
    // Attention: Swin windows with both shifts; masked MHA with all-masked groups and masked
    // queries (uniform rows); the most keys the kernel takes with cross-attention's head size.
    for shift in [0, 4] {
        v.push(OpCase::op(
            &format!("window attention shift {shift}"),
            Op::WindowAttention { heads: 3, window: 8, shift },
            vec![normal(&[2, 16, 16, 144], 1.0), normal(&[225, 3], 1.0)],
            &[2, 16, 16, 48],
        ));
    }
    let key_mask = |r: &mut Rng, s: &[usize]| {
        let mut km = r.mask(s, 0.6);
        km.data[6..12].fill(0.0); // group 1: no valid key
        km
    };
    let query_mask = |r: &mut Rng, s: &[usize]| {
        let mut qm = r.mask(s, 0.6);
        qm.data[0] = 0.0;
        qm
    };
    v.push(OpCase::op(
        "attention query+key masks",
        Op::Attention { heads: 2, head_dim: 5, query_mask: true },
        vec![
            normal(&[3, 4, 10], 1.0),
            normal(&[3, 6, 10], 1.0),
            normal(&[3, 6, 10], 1.0),
            with(&[3, 4], query_mask),
            with(&[3, 6], key_mask),
        ],
        &[3, 4, 10],
    ));
    v.push(OpCase::op(
        "attention key mask only",
        Op::Attention { heads: 2, head_dim: 5, query_mask: false },
        vec![normal(&[3, 4, 10], 1.0), normal(&[3, 6, 10], 1.0), normal(&[3, 6, 10], 1.0), with(&[3, 6], key_mask)],
        &[3, 4, 10],
    ));
    v.push(OpCase::op(
        "attention 64 keys",
        Op::Attention { heads: 3, head_dim: 42, query_mask: false },
        vec![normal(&[2, 9, 126], 1.0), normal(&[2, 64, 126], 1.0), normal(&[2, 64, 126], 1.0), mask(&[2, 64], 0.3)],
        &[2, 9, 126],
    ));
    // A head too large for the subgroup kernel (the serial one runs in every variant).
    v.push(OpCase::op(
        "attention 70-channel head",
        Op::Attention { heads: 1, head_dim: 70, query_mask: false },
        vec![normal(&[1, 5, 70], 1.0), normal(&[1, 7, 70], 1.0), normal(&[1, 7, 70], 1.0), mask(&[1, 7], 0.3)],
        &[1, 5, 70],
    ));
}

/// FG-MSA: the grouped conv and the deformable attention.
fn fgmsa_cases(v: &mut Vec<OpCase>) {
    // FG-MSA: grouped conv, offsets reaching far outside the table (|off| up to 20), the paper's
    // shape (16x16 tokens, 8 heads of 48).
    v.push(OpCase::op(
        "grouped conv3x3 g=4",
        Op::GroupedConv3x3 { groups: 4 },
        vec![normal(&[2, 5, 7, 8], 1.0), normal(&[18, 12], 0.5), normal(&[12], 0.5)],
        &[2, 5, 7, 12],
    ));
    let positions = |scale: f32| {
        move |r: &mut Rng, s: &[usize]| {
            let off = r.normal(s, scale);
            super::cpu_eval_op(&Op::AddRefGrid, &[&off], s).unwrap()
        }
    };
    v.push(OpCase::op(
        "deform attention, offsets off the grid",
        Op::DeformAttention { heads: 2 },
        vec![
            normal(&[2, 5, 6, 14], 1.0),
            normal(&[2, 5, 6, 14], 1.0),
            normal(&[2, 5, 6, 14], 1.0),
            with(&[2, 2, 5, 6, 2], positions(20.0)),
            normal(&[961, 2], 1.0),
        ],
        &[2, 5, 6, 14],
    ));
    // 25 queries: the last workgroup of the subgroup kernel is partly empty.
    v.push(OpCase::op(
        "deform attention 5x5, one head",
        Op::DeformAttention { heads: 1 },
        vec![
            normal(&[1, 5, 5, 6], 1.0),
            normal(&[1, 5, 5, 6], 1.0),
            normal(&[1, 5, 5, 6], 1.0),
            with(&[1, 1, 5, 5, 2], positions(3.0)),
            normal(&[961, 1], 1.0),
        ],
        &[1, 5, 5, 6],
    ));
    v.push(OpCase::op(
        "deform attention 16x16x384",
        Op::DeformAttention { heads: 8 },
        vec![
            normal(&[1, 16, 16, 384], 1.0),
            normal(&[1, 16, 16, 384], 1.0),
            normal(&[1, 16, 16, 384], 1.0),
            with(&[1, 8, 16, 16, 2], positions(8.0)),
            normal(&[961, 8], 1.0),
        ],
        &[1, 16, 16, 384],
    ));
}

/// The convolutions and their split dispatches.
fn conv_cases(v: &mut Vec<OpCase>) {
    // Convolutions: implicit-GEMM up-convs and TimeConvs (odd and multiple-of-4 channels), the
    // direct 3x3 conv, and split dispatches of each.
    v.push(OpCase::op(
        "up conv3x3 elu (6 -> 70)",
        Op::UpConv3x3 { act: Act::Elu },
        vec![normal(&[3, 5, 7, 6], 1.0), normal(&[2, 2, 2, 2, 6, 70], 0.3), normal(&[70], 0.3)],
        &[3, 10, 14, 70],
    ));
    v.push(OpCase::op(
        "up conv3x3 elu (12 -> 68)",
        Op::UpConv3x3 { act: Act::Elu },
        vec![normal(&[3, 5, 7, 12], 1.0), normal(&[2, 2, 2, 2, 12, 68], 0.3), normal(&[68], 0.3)],
        &[3, 10, 14, 68],
    ));
    v.push(OpCase::op(
        "conv3x3 (7 -> 2)",
        Op::Conv3x3 { act: Act::None },
        vec![normal(&[3, 5, 6, 7], 1.0), normal(&[63, 2], 0.3), normal(&[2], 0.3)],
        &[3, 5, 6, 2],
    ));
    v.push(OpCase::op(
        "conv3x3 elu (7 -> 5)",
        Op::Conv3x3 { act: Act::Elu },
        vec![normal(&[3, 5, 6, 7], 1.0), normal(&[63, 5], 0.3), normal(&[5], 0.3)],
        &[3, 5, 6, 5],
    ));
    v.push(OpCase::op(
        "time conv elu + residual (12 -> 20)",
        Op::TimeConv { act: Act::Elu, residual: true },
        vec![normal(&[2, 5, 6, 12], 1.0), normal(&[8, 12, 20], 0.3), normal(&[20], 0.3), normal(&[2, 8, 5, 6, 20], 1.0)],
        &[2, 8, 5, 6, 20],
    ));
    v.push(OpCase::op(
        "time conv elu + residual (7 -> 9)",
        Op::TimeConv { act: Act::Elu, residual: true },
        vec![normal(&[2, 5, 6, 7], 1.0), normal(&[8, 7, 9], 0.3), normal(&[9], 0.3), normal(&[2, 8, 5, 6, 9], 1.0)],
        &[2, 8, 5, 6, 9],
    ));
    v.push(
        OpCase::op(
            "up conv split",
            Op::UpConv3x3 { act: Act::Elu },
            vec![normal(&[6, 8, 8, 16], 1.0), normal(&[2, 2, 2, 2, 16, 32], 0.3), normal(&[32], 0.3)],
            &[6, 16, 16, 32],
        )
        .split(64 * 1024),
    );
    v.push(
        OpCase::op(
            "conv3x3 split",
            Op::Conv3x3 { act: Act::None },
            vec![normal(&[6, 16, 16, 16], 1.0), normal(&[144, 2], 0.3), normal(&[2], 0.3)],
            &[6, 16, 16, 2],
        )
        .split(64 * 1024),
    );
    v.push(
        OpCase::op(
            "time conv split",
            Op::TimeConv { act: Act::Elu, residual: true },
            vec![normal(&[3, 8, 8, 16], 1.0), normal(&[8, 16, 16], 0.3), normal(&[16], 0.3), normal(&[3, 8, 8, 8, 16], 1.0)],
            &[3, 8, 8, 8, 16],
        )
        .split(64 * 1024),
    );
}

/// Planning errors the caller sees.
fn limit_cases(v: &mut Vec<OpCase>) {
    // A tensor that cannot be split below the limit is a clear error naming the step.
    let mut too_big =
        OpCase::op("merge gather too big to split", Op::MergeGather, vec![normal(&[1, 128, 128, 8], 1.0)], &[1, 64, 64, 32]);
    too_big.max_binding = Some(64 * 1024);
    too_big.expect_error = Some(vec!["merge_gather", "max_storage_buffer_binding_size"]);
    v.push(too_big);
}

/// Parts of the model graph where the GPU planner fuses.
fn model_part_cases(v: &mut Vec<OpCase>) {
    // Parts of the model where the GPU planner fuses: cross-attention's eight waypoints batched
    // (LayerNorm + Add epilogue, in-place query slices and output slots), at batch 1 and 2;
    // FG-MSA (dense + residual epilogue, AddRefGrid inside the deformable attention); the
    // trajectory branch (slices read in place, LayerNorms written into their concat slots).
    v.push(OpCase::model(
        "fused: cross-attention, 8 waypoints batched",
        "fused",
        Preset::Paper,
        1,
        "cross.wp0.query",
        "cross.out",
    ));
    v.push(OpCase::model("fused: cross-attention, batch 2", "fused", Preset::Paper, 2, "cross.wp0.query", "cross.out"));
    v.push(OpCase::model("fused: FG-MSA", "fused", Preset::Paper, 1, "fgmsa.proj_q", "fgmsa.residual"));
    v.push(OpCase::model("fused: trajectory branch", "fused", Preset::Paper, 1, "traj.actors", "traj.out"));
    v.push(OpCase::model(
        "fused: Swin block",
        "fused",
        Preset::Paper,
        1,
        "encoder.stage3.block1.norm1",
        "encoder.stage3.block1.mlp.fc2",
    ));
}

/// One way of running the GPU kernels: GEMM variant, subgroup reductions, storage precision,
/// wgpu's shader runtime checks.
#[cfg(feature = "gpu")]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Variant {
    /// The register-only GEMM (else the workgroup-tiled one).
    pub direct_gemm: bool,
    /// Subgroup reductions in the layer norm and attention.
    pub subgroups: bool,
    /// Storage precision of weights and activations (f16 needs `shader-f16`).
    pub precision: Precision,
    /// Kernels compiled with wgpu's runtime checks ([`crate::ModelOptions::shader_checks`]).
    pub shader_checks: bool,
}

#[cfg(feature = "gpu")]
impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} gemm, {}, {}{}",
            if self.direct_gemm { "direct" } else { "tiled" },
            if self.subgroups { "subgroups" } else { "workgroup reductions" },
            match self.precision {
                Precision::F32 => "f32",
                Precision::F16 => "f16",
            },
            if self.shader_checks { ", shader checks" } else { "" }
        )
    }
}

/// One GPU adapter to run cases on.
#[cfg(feature = "gpu")]
pub struct OpDevice {
    name: String,
    describe: String,
    f16: bool,
    subgroups: bool,
    /// One op executor per (precision, shader checks): each compiles its own pipelines.
    ops: std::sync::Mutex<Vec<((Precision, bool), crate::gpu::ops::GpuOps)>>,
}

/// The result of one case on one device and variant.
#[derive(Clone, Debug)]
pub struct CaseResult {
    /// Relative L2 error of the GPU result against the CPU reference (NaN if not compared).
    pub rel_l2: f64,
    /// Largest absolute difference from the CPU reference (NaN if not compared).
    pub max_abs: f64,
    /// Compute dispatches the case recorded.
    pub dispatches: usize,
    /// The limits the case was held to.
    pub tolerance: Tolerance,
    /// Whether both errors are within `tolerance` and there was no `problem` (for an error case:
    /// whether planning failed with the expected words).
    pub passed: bool,
    /// What went wrong besides the numbers (too few dispatches, non-finite values, ...).
    pub problem: Option<String>,
}

impl std::fmt::Display for CaseResult {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rel L2 {:.2e} (limit {:.0e}), max abs {:.2e} (limit {:.0e}), {} dispatch(es){}",
            self.rel_l2,
            self.tolerance.rel_l2,
            self.max_abs,
            self.tolerance.max_abs,
            self.dispatches,
            self.problem.as_ref().map(|p| format!(": {p}")).unwrap_or_default()
        )
    }
}

#[cfg(feature = "gpu")]
fn gpu_opts(name: &str, variant: Variant) -> crate::gpu::execute::GpuOptions {
    crate::gpu::execute::GpuOptions {
        adapter: crate::options::AdapterOptions { backends: None, name: Some(name.to_string()) },
        dtype: variant.precision.into(),
        shader_checks: variant.shader_checks,
        ..Default::default()
    }
}

#[cfg(feature = "gpu")]
impl OpDevice {
    /// Every adapter wgpu sees (hardware and software), or an error saying how to get one.
    pub fn all() -> Result<Vec<OpDevice>> {
        let adapters = crate::gpu::device::adapter_features(&Default::default());
        if adapters.is_empty() {
            return Err(Error::NoAdapter(
                "no GPU adapter: install Mesa's Vulkan driver (apt-get install mesa-vulkan-drivers) and set WGPU_BACKEND=vulkan"
                    .into(),
            ));
        }
        let mut seen = vec![];
        let mut out = vec![];
        for a in adapters {
            if seen.contains(&a.name) {
                continue;
            }
            seen.push(a.name.clone());
            out.push(OpDevice {
                name: a.name,
                describe: a.describe,
                f16: a.f16,
                subgroups: a.subgroups,
                ops: Default::default(),
            });
        }
        Ok(out)
    }

    /// The adapter's name, API, type and driver.
    pub fn describe(&self) -> &str {
        &self.describe
    }

    /// The variants this adapter can run: both GEMM kernels, subgroup reductions where it has
    /// subgroups, f16 where it has f16 shaders, all without shader runtime checks (the default);
    /// then the f32 ones again with the checks.
    pub fn variants(&self) -> Vec<Variant> {
        let mut v = vec![];
        for shader_checks in [false, true] {
            for direct_gemm in [true, false] {
                for subgroups in [false, true] {
                    if subgroups && !self.subgroups {
                        continue;
                    }
                    v.push(Variant { direct_gemm, subgroups, precision: Precision::F32, shader_checks });
                }
            }
            if self.f16 && !shader_checks {
                v.push(Variant { direct_gemm: true, subgroups: false, precision: Precision::F16, shader_checks });
                v.push(Variant { direct_gemm: false, subgroups: self.subgroups, precision: Precision::F16, shader_checks });
            }
        }
        v
    }

    fn with_ops<T>(&self, variant: Variant, f: impl FnOnce(&mut crate::gpu::ops::GpuOps) -> Result<T>) -> Result<T> {
        let key = (variant.precision, variant.shader_checks);
        let mut all = self.ops.lock().unwrap_or_else(|e| e.into_inner());
        if !all.iter().any(|(k, _)| *k == key) {
            all.push((key, crate::gpu::ops::GpuOps::with_options(&gpu_opts(&self.name, variant))?));
        }
        let ops = &mut all.iter_mut().find(|(k, _)| *k == key).unwrap().1;
        f(ops)
    }

    /// Run a case on this device: its output and the number of dispatches of its plan.
    pub fn run(&self, case: &OpCase, variant: Variant, inputs: &CaseInputs) -> Result<(Array, usize)> {
        let feeds: Vec<&Array> = inputs.0.iter().collect();
        match &case.body {
            Body::Op { .. } => self.with_ops(variant, |ops| {
                let mut plan = ops.default_plan();
                plan.limits.direct_gemm = variant.direct_gemm;
                plan.limits.subgroups = variant.subgroups;
                if let Some(mb) = case.max_binding {
                    // The same split in f16, whose tensors are half the size.
                    plan.limits.max_binding = if variant.precision == Precision::F16 { mb / 2 } else { mb };
                }
                ops.plan = plan;
                let graph = case.graph();
                let out = ops.eval_graph(&graph, &feeds)?;
                Ok((out, crate::gpu::ops::GpuOps::dispatches_for(&graph, plan)?))
            }),
            Body::Model { preset, batch, first, last } => {
                let part = model_part(*preset, *batch, first, last);
                let mut opts = gpu_opts(&self.name, variant);
                opts.gemm = if variant.direct_gemm { crate::GemmVariant::Direct } else { crate::GemmVariant::Tiled };
                opts.subgroups = variant.subgroups;
                let model = crate::gpu::execute::GpuModel::new(&part.weights, Some(part.graph.clone()), &opts)?;
                let mut session = crate::gpu::execute::GpuSession::new(model.shared.clone());
                let out = session.run(&part.graph, &feeds, Capture::None, false)?.output;
                let plan =
                    crate::gpu::plan::Plan::from_graph(part.graph.clone(), session.plan, &[], Some(model.shared.layout.clone()))?;
                Ok((out, plan.dispatch_count()))
            }
        }
    }

    /// Run a case and compare it with the CPU path.
    pub fn check(&self, case: &OpCase, variant: Variant, seed: u64) -> Result<CaseResult> {
        let inputs = case.inputs(seed);
        let tolerance = case.tolerance(variant.precision);
        if let Some(words) = &case.expect_error {
            let r = self.run(case, variant, &inputs);
            let (passed, problem) = match r {
                Err(e) => {
                    let m = e.to_string();
                    (words.iter().all(|w| m.contains(w)), Some(format!("expected error: {m}")))
                }
                Ok(_) => (false, Some("expected a planning error, got a result".into())),
            };
            return Ok(CaseResult { rel_l2: 0.0, max_abs: 0.0, dispatches: 0, tolerance, passed, problem });
        }
        let want = cpu_reference(case, &inputs)?;
        let (got, dispatches) = self.run(case, variant, &inputs)?;
        let mut problem = None;
        if got.shape != want.shape {
            problem = Some(format!("shape {:?}, expected {:?}", got.shape, want.shape));
        } else if !got.data.iter().all(|v| v.is_finite()) {
            problem = Some("non-finite GPU values".into());
        } else if dispatches < case.min_dispatches {
            problem = Some(format!("expected at least {} dispatches (a split), got {dispatches}", case.min_dispatches));
        }
        let (rel_l2, max_abs, _) =
            if problem.is_none() { super::error_stats(&got.data, &want.data) } else { (f64::NAN, f64::NAN, 0) };
        let passed = problem.is_none() && rel_l2 < tolerance.rel_l2 && max_abs < tolerance.max_abs;
        Ok(CaseResult { rel_l2, max_abs, dispatches, tolerance, passed, problem })
    }

    /// The bilinear flow warp kernel (the occupancy-flow metrics' sampler): origin `[L,H,W,C]`,
    /// flow `[L,H,W,2]`.
    pub fn flow_warp(&self, origin: &Array, flow: &Array) -> Result<Array> {
        let v = Variant { direct_gemm: true, subgroups: false, precision: Precision::F32, shader_checks: false };
        self.with_ops(v, |ops| ops.flow_warp(origin, flow))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_inputs_are_seeded() {
        let c = cases();
        let mut names: Vec<&str> = c.iter().map(|c| c.name()).collect();
        names.sort();
        let n = names.len();
        names.dedup();
        assert_eq!(names.len(), n);
        let a = c[0].inputs(1);
        assert_eq!(a.arrays()[0].data, c[0].inputs(1).arrays()[0].data);
        assert_ne!(a.arrays()[0].data, c[0].inputs(2).arrays()[0].data);
    }

    /// A new op fails here until the table has a case for it.
    #[test]
    fn every_op_has_a_case() {
        assert_eq!(ops_without_a_case(), Vec::<&str>::new(), "ops with no case in `testing::ops::cases`");
    }
}
