//! A plain-data summary of a GPU dispatch plan, for `strajnet graph`, `strajnet bench` and
//! anyone who wants to know what a forward pass will dispatch and allocate: steps (with their
//! kernels, workgroups, buffers, bytes and FLOPs), stages, buffers and memory by role. Planning
//! needs no device.

use super::kernels::CoopConfig;
use super::plan::{Plan, PlanLimits, PlanOptions, Role};
use crate::config::Preset;
use crate::error::Result;
use crate::options::Precision;

/// What to plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanRequest {
    /// The model preset to plan.
    pub preset: Preset,
    /// Batch size `B` of the forward pass.
    pub batch: usize,
    /// Storage precision of weights and activations on the device.
    pub precision: Precision,
    /// Share activation buffers by liveness.
    pub buffer_reuse: bool,
    /// Fuse neighbouring ops (epilogues, in-place views, batches).
    pub fuse: bool,
    /// The adapter's largest storage binding, in bytes (128 MiB on lavapipe and by WebGPU default).
    pub max_binding: u64,
    /// Plan for a software adapter (register-only GEMM) instead of a GPU (tiled GEMM).
    pub software: bool,
    /// Subgroup reductions.
    pub subgroups: bool,
    /// Plan the GEMMs on cooperative matrices (16x16 f16 fragments; f16 precision only).
    pub cooperative_matrix: bool,
}

impl PlanRequest {
    /// A request for `preset` at batch `batch` with the defaults: f32, buffer reuse and fusion on,
    /// a 128 MiB binding limit, a GPU (not software) adapter, no subgroups, no cooperative matrices.
    pub fn new(preset: Preset, batch: usize) -> Self {
        PlanRequest {
            preset,
            batch,
            precision: Precision::F32,
            buffer_reuse: true,
            fuse: true,
            max_binding: 128 << 20,
            software: false,
            subgroups: false,
            cooperative_matrix: false,
        }
    }
}

/// The role of a device buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum BufferRole {
    /// A weight arena.
    Weights,
    /// The model inputs (`input.*`), uploaded per run.
    Input,
    /// The logits, read back per run.
    Output,
    /// Shared by activations with disjoint lifetimes.
    Pool,
}

/// One step of the plan.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanStep {
    /// MODEL.md section of the step's main node.
    pub section: String,
    /// The stage (compute pass) the step belongs to.
    pub stage: String,
    /// Label of the step's main node, with `(+add)` for a fused residual and `wp*` for
    /// waypoints batched into one step.
    pub label: String,
    /// The op family, with what was fused into it.
    pub op: String,
    /// Graph nodes it executes.
    pub nodes: usize,
    /// Its first dispatch's kernel entry point (`None` for aliases and in-place views).
    pub kernel: Option<String>,
    /// Number of compute dispatches it records.
    pub dispatches: usize,
    /// Its first dispatch's workgroup counts.
    pub workgroups: Option<[u32; 3]>,
    /// The buffer its output lives in.
    pub buffer: Option<usize>,
    /// Size of its output tensor in the plan's precision, in bytes.
    pub out_bytes: u64,
    /// Bytes its dispatches bind (read and written), weights included.
    pub bytes_moved: u64,
    /// FLOPs of the nodes it executes (2 per multiply-add), as executed
    /// ([`crate::model::Flops::executed`]).
    pub flops: u64,
    /// FLOPs of the same nodes as the model defines them (MODEL.md section 16).
    pub model_flops: u64,
}

/// One stage (one compute pass).
#[derive(Clone, Debug, PartialEq)]
pub struct PlanStage {
    /// Stage name (`encoder.stage1`, ...).
    pub name: String,
    /// MODEL.md section of its first node.
    pub section: String,
    /// Number of plan steps in it.
    pub steps: usize,
    /// Number of graph nodes in it.
    pub nodes: usize,
    /// Number of dispatches in it.
    pub dispatches: usize,
    /// FLOPs of its steps, as executed.
    pub flops: u64,
    /// FLOPs of its steps as the model defines them (MODEL.md section 16).
    pub model_flops: u64,
    /// Bytes its dispatches bind, summed over its steps.
    pub bytes_moved: u64,
}

/// One device buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanBuffer {
    /// What the buffer holds.
    pub role: BufferRole,
    /// Size in bytes.
    pub bytes: u64,
    /// Number of tensors placed in it.
    pub tensors: usize,
}

/// Device memory by role, in bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlanMemory {
    /// The weight arenas.
    pub weights: u64,
    /// The input buffers.
    pub inputs: u64,
    /// The output (logits) buffer.
    pub output: u64,
    /// The activation pools as planned (with buffer reuse if requested).
    pub pool: u64,
    /// What the activation pools would take if every activation had its own memory (no reuse).
    pub pool_no_reuse: u64,
    /// `weights + inputs + output + pool`.
    pub total: u64,
    /// `weights + inputs + output + pool_no_reuse`.
    pub total_no_reuse: u64,
}

/// The whole summary.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanSummary {
    /// The request that was planned.
    pub request: PlanRequest,
    /// The GEMM kernels the plan uses.
    pub gemm: String,
    /// The steps in execution order.
    pub steps: Vec<PlanStep>,
    /// The stages in execution order.
    pub stages: Vec<PlanStage>,
    /// Every device buffer.
    pub buffers: Vec<PlanBuffer>,
    /// Device memory by role.
    pub memory: PlanMemory,
    /// Dispatches per forward pass.
    pub dispatches: usize,
    /// Pipelines (kernel entry points) it compiles.
    pub pipelines: Vec<String>,
    /// FLOPs per forward pass as executed.
    pub flops: u64,
    /// FLOPs per forward pass as the model defines them (MODEL.md section 16).
    pub model_flops: u64,
    /// The largest binding, in bytes, and the name of the tensor it binds.
    pub largest_binding: (u64, String),
    /// The size of the largest device buffer, in bytes.
    pub largest_buffer: u64,
    /// Graph nodes.
    pub nodes: usize,
}

/// Plan `req` (no device needed) and summarise it.
pub fn plan_summary(req: &PlanRequest) -> Result<PlanSummary> {
    let coop = (req.cooperative_matrix && req.precision == Precision::F16).then_some(CoopConfig::DEFAULT);
    let limits =
        PlanLimits { max_binding: req.max_binding, offset_align: 256, direct_gemm: req.software, subgroups: req.subgroups, coop };
    let dtype = req.precision.into();
    let plan = Plan::build(req.preset, req.batch, PlanOptions { limits, reuse: req.buffer_reuse, dtype, fuse: req.fuse })?;
    Ok(summarise(&plan, *req))
}

pub(crate) fn summarise(plan: &Plan, request: PlanRequest) -> PlanSummary {
    let g = &plan.graph;
    let steps: Vec<PlanStep> = plan
        .steps
        .iter()
        .map(|s| {
            let out = s.nodes.last().map(|&n| g.nodes[n].output).unwrap_or(g.output);
            PlanStep {
                section: s.section.to_string(),
                stage: s.stage.clone(),
                label: s.label.clone(),
                op: s.op.clone(),
                nodes: s.nodes.len(),
                kernel: s.dispatches.first().map(|d| d.kernel.entry().to_string()),
                dispatches: s.dispatches.len(),
                workgroups: s.dispatches.first().map(|d| d.workgroups),
                buffer: plan.storage.buffer_of[out],
                out_bytes: g.tensor(out).numel() as u64 * plan.options.dtype.bytes(),
                bytes_moved: plan.step_bytes(s),
                flops: s.flops,
                model_flops: s.model_flops,
            }
        })
        .collect();
    let stages = plan
        .stages
        .iter()
        .map(|st| PlanStage {
            name: st.name.clone(),
            section: st.section.to_string(),
            steps: st.steps.len(),
            nodes: st.nodes,
            dispatches: steps[st.steps.clone()].iter().map(|s| s.dispatches).sum(),
            flops: steps[st.steps.clone()].iter().map(|s| s.flops).sum(),
            model_flops: steps[st.steps.clone()].iter().map(|s| s.model_flops).sum(),
            bytes_moved: steps[st.steps.clone()].iter().map(|s| s.bytes_moved).sum(),
        })
        .collect();
    let buffers = plan
        .buffers
        .iter()
        .map(|b| PlanBuffer {
            role: match b.role {
                Role::Weight => BufferRole::Weights,
                Role::Input => BufferRole::Input,
                Role::Output => BufferRole::Output,
                Role::Pool => BufferRole::Pool,
            },
            bytes: b.bytes,
            tensors: b.tensors.len(),
        })
        .collect();
    let m = plan.memory();
    let gemm = if plan.options.limits.coop.is_some() {
        "gemm_coop (cooperative matrices)"
    } else if plan.options.limits.direct_gemm {
        "gemm_direct"
    } else {
        "gemm / gemm_vec4 (workgroup tiles)"
    };
    PlanSummary {
        request,
        gemm: gemm.to_string(),
        steps,
        stages,
        buffers,
        memory: PlanMemory {
            weights: m.weights,
            inputs: m.inputs,
            output: m.output,
            pool: m.pool,
            pool_no_reuse: m.pool_no_reuse,
            total: m.total(),
            total_no_reuse: m.total_no_reuse(),
        },
        dispatches: plan.dispatch_count(),
        pipelines: plan.kernels().iter().map(|k| k.entry().to_string()).collect(),
        flops: g.total_flops(),
        model_flops: g.pass_flops().model,
        largest_binding: plan.largest_binding(),
        largest_buffer: plan.largest_buffer().0,
        nodes: g.nodes.len(),
    }
}
