//! A plain-data summary of a GPU dispatch plan, for `strajnet graph`, `strajnet bench` and
//! anyone who wants to know what a forward pass will dispatch and allocate: steps (with their
//! kernels, workgroups, buffers, bytes and FLOPs), stages, buffers and memory by role. Planning
//! needs no device.

use super::kernels::Dtype;
use super::plan::{Plan, PlanLimits, PlanOptions, Role};
use crate::config::Preset;
use crate::error::Result;
use crate::options::Precision;

/// What to plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanRequest {
    pub preset: Preset,
    pub batch: usize,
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
    Input,
    Output,
    /// Shared by activations with disjoint lifetimes.
    Pool,
}

/// One step of the plan.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanStep {
    pub section: String,
    pub stage: String,
    pub label: String,
    /// The op family, with what was fused into it.
    pub op: String,
    /// Graph nodes it executes.
    pub nodes: usize,
    /// Its first dispatch's kernel entry point (`None` for aliases and in-place views).
    pub kernel: Option<String>,
    pub dispatches: usize,
    /// Its first dispatch's workgroup counts.
    pub workgroups: Option<[u32; 3]>,
    /// The buffer its output lives in.
    pub buffer: Option<usize>,
    pub out_bytes: u64,
    /// Bytes its dispatches bind (read and written), weights included.
    pub bytes_moved: u64,
    pub flops: u64,
}

/// One stage (one compute pass).
#[derive(Clone, Debug, PartialEq)]
pub struct PlanStage {
    pub name: String,
    pub section: String,
    pub steps: usize,
    pub nodes: usize,
    pub dispatches: usize,
    pub flops: u64,
    pub bytes_moved: u64,
}

/// One device buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanBuffer {
    pub role: BufferRole,
    pub bytes: u64,
    pub tensors: usize,
}

/// Device memory by role, in bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlanMemory {
    pub weights: u64,
    pub inputs: u64,
    pub output: u64,
    pub pool: u64,
    pub pool_no_reuse: u64,
    pub total: u64,
    pub total_no_reuse: u64,
}

/// The whole summary.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanSummary {
    pub request: PlanRequest,
    /// The GEMM kernels the plan uses.
    pub gemm: String,
    pub steps: Vec<PlanStep>,
    pub stages: Vec<PlanStage>,
    pub buffers: Vec<PlanBuffer>,
    pub memory: PlanMemory,
    pub dispatches: usize,
    /// Pipelines (kernel entry points) it compiles.
    pub pipelines: Vec<String>,
    /// FLOPs per forward pass as executed.
    pub flops: u64,
    /// The largest binding and the tensor it binds; the largest buffer.
    pub largest_binding: (u64, String),
    pub largest_buffer: u64,
    /// Graph nodes.
    pub nodes: usize,
}

/// Plan `req` (no device needed) and summarise it.
pub fn plan_summary(req: &PlanRequest) -> Result<PlanSummary> {
    let coop = (req.cooperative_matrix && req.precision == Precision::F16).then_some(super::kernels::CoopConfig {
        size: 16,
        ab: Dtype::F16,
        subgroup: 32,
    });
    let limits =
        PlanLimits { max_binding: req.max_binding, offset_align: 256, direct_gemm: req.software, subgroups: req.subgroups, coop };
    let dtype = match req.precision {
        Precision::F32 => Dtype::F32,
        Precision::F16 => Dtype::F16,
    };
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
        largest_binding: plan.largest_binding(),
        largest_buffer: plan.largest_buffer().0,
        nodes: g.nodes.len(),
    }
}
