//! Running plans on a device. The [`GpuModel`] is loaded once (device, pipelines, the weight
//! arenas) and shared; each [`GpuSession`] materialises the plans it runs (activation buffers,
//! bind groups, parameter blocks, read-back buffers, timestamp queries), once per graph and
//! capture set. A run writes the inputs, records every stage as one compute pass into one
//! command encoder, copies the output and the captured tensors out, submits once and reads back.

use super::device::{AdapterChoice, GpuContext, Needs};
use super::kernels::{choose_coop, CoopCaps, Dtype, Kernel, PipelineCache};
use super::plan::{Plan, PlanLimits, PlanOptions, Role, WeightLayout};
use crate::error::{Error, Result};
use crate::exec::{Capture, ExecModel, ExecSession, PlanCache, RunOutput, StageTime};
use crate::model::{Graph, TensorId};
use crate::options::{AdapterOptions, GemmVariant};
use crate::tensors::Array;
use crate::weights::PreparedWeights;
use std::sync::{Arc, Mutex};
use std::time::Instant;

const PARAM_STRIDE: u64 = 256;

/// One-time costs of loading a model on a GPU, in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LoadTimes {
    /// Planning the model graph at batch 1 (to learn the limits to request).
    pub plan_s: f64,
    /// Choosing the adapter and creating the device.
    pub device_s: f64,
    /// Compiling the pipelines the plan uses.
    pub pipelines_s: f64,
    /// Uploading the weights.
    pub weight_upload_s: f64,
}

/// How a GPU model is loaded.
#[derive(Clone, Debug)]
pub(crate) struct GpuOptions {
    pub adapter: AdapterOptions,
    pub gemm: GemmVariant,
    pub buffer_reuse: bool,
    /// Refuse software adapters (for `Backend::Auto`), unless `adapter` names one.
    pub hardware_only: bool,
    pub dtype: Dtype,
    /// Use subgroup reductions where the adapter has subgroups.
    pub subgroups: bool,
    /// Fuse neighbouring ops in the planner.
    pub fuse: bool,
    /// Compile the kernels with wgpu's runtime checks (`kernels::shader_runtime_checks`).
    pub shader_checks: bool,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            adapter: AdapterOptions::default(),
            gemm: GemmVariant::Auto,
            buffer_reuse: true,
            hardware_only: false,
            dtype: Dtype::F32,
            subgroups: true,
            fuse: true,
            shader_checks: false,
        }
    }
}

/// The kernels' static needs from an adapter (besides the plan's bindings).
const STORAGE_BUFFERS_PER_STAGE: u32 = 6;
const WORKGROUP_STORAGE: u32 = 16384;

/// What `plan` needs from an adapter.
pub(crate) fn needs(plan: &Plan) -> Needs {
    needs_with(&plan.options, plan.largest_binding(), plan.largest_buffer())
}

/// What plans made with `options` need from an adapter when they bind at most `binding` bytes
/// and allocate at most `buffer` bytes in one buffer (each with the tensor that needs it).
fn needs_with(options: &PlanOptions, binding: (u64, String), buffer: (u64, String)) -> Needs {
    let ((max_binding, binding_tensor), (max_buffer, buffer_tensor)) = (binding, buffer);
    Needs {
        max_binding,
        binding_tensor,
        max_buffer,
        buffer_tensor,
        storage_buffers_per_stage: STORAGE_BUFFERS_PER_STAGE,
        workgroup_storage: WORKGROUP_STORAGE,
        f16: options.dtype == Dtype::F16,
        subgroups: options.limits.subgroups,
        cooperative_matrix: options.limits.coop.is_some(),
    }
}

pub(crate) fn storage_buffer(device: &wgpu::Device, label: &str, bytes: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(4),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC | extra,
        mapped_at_creation: false,
    })
}

fn readback_buffer(device: &wgpu::Device, label: &str, bytes: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(8),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// Host values in a storage precision, padded to a multiple of 4 bytes.
pub(crate) fn encode(data: &[f32], dtype: Dtype) -> Vec<u8> {
    let mut out = match dtype {
        Dtype::F32 => bytemuck::cast_slice(data).to_vec(),
        Dtype::F16 => data.iter().flat_map(|&v| half::f16::from_f32(v).to_bits().to_le_bytes()).collect(),
    };
    out.resize(out.len().next_multiple_of(4), 0);
    out
}

/// Stored values back to f32.
pub(crate) fn decode(bytes: &[u8], n: usize, dtype: Dtype) -> Vec<f32> {
    match dtype {
        Dtype::F32 => bytemuck::pod_collect_to_vec::<u8, f32>(&bytes[..4 * n]),
        Dtype::F16 => {
            bytes[..2 * n].chunks_exact(2).map(|c| half::f16::from_bits(u16::from_le_bytes([c[0], c[1]])).to_f32()).collect()
        }
    }
}

/// Bytes a tensor of `numel` elements takes, rounded up to a copy-aligned size.
fn stored_bytes(numel: usize, dtype: Dtype) -> u64 {
    (numel as u64 * dtype.bytes()).next_multiple_of(4)
}

/// What every session of one GPU model shares.
pub(crate) struct GpuShared {
    pub ctx: GpuContext,
    pipelines: Mutex<PipelineCache>,
    /// Where the weights live, and their arena buffers (uploaded once).
    pub layout: Arc<WeightLayout>,
    arenas: Vec<wgpu::Buffer>,
    /// The options plans are made with (the device's limits, GEMM variant, precision).
    pub plan: PlanOptions,
    pub load: LoadTimes,
    dummy: wgpu::Buffer,
    /// Messages about choices made at load, for the caller (the library never prints).
    pub notes: Vec<String>,
}

impl GpuShared {
    /// The pipeline of kernel `k` in the model's precision (compiled on first use).
    pub fn pipeline(&self, k: Kernel, dtype: Dtype) -> wgpu::ComputePipeline {
        self.pipelines.lock().unwrap_or_else(|e| e.into_inner()).get_or_create(&self.ctx.device, (k, dtype)).clone()
    }
}

/// The GPU backend's shared part.
pub(crate) struct GpuModel {
    pub shared: Arc<GpuShared>,
}

impl GpuModel {
    /// Choose the adapter, plan `plan_graph` (the model at batch 1) to learn the limits to
    /// request, create the device, compile the plan's pipelines and upload `weights` into the
    /// arenas laid out from `plan_graph`.
    pub fn new(weights: &PreparedWeights, plan_graph: Option<Arc<Graph>>, opts: &GpuOptions) -> Result<GpuModel> {
        let t0 = Instant::now();
        let choice: AdapterChoice = super::device::choose_adapter(&opts.adapter, opts.hardware_only)?;
        let limits = adapter_plan_limits(&choice, opts)?;
        let popts = PlanOptions { limits, reuse: opts.buffer_reuse, dtype: opts.dtype, fuse: opts.fuse };
        let plan = plan_graph.as_ref().map(|g| Plan::from_graph(g.clone(), popts, &[], None)).transpose()?;
        let plan_s = t0.elapsed().as_secs_f64();

        let t1 = Instant::now();
        let ctx = request_device(choice, plan.as_ref(), &popts)?;
        let device_s = t1.elapsed().as_secs_f64();
        let limits = PlanLimits {
            max_binding: ctx.limits.max_storage_buffer_binding_size,
            offset_align: ctx.limits.min_storage_buffer_offset_alignment as u64,
            ..limits
        };
        let popts = PlanOptions { limits, ..popts };
        let layout = Arc::new(match &plan_graph {
            Some(g) => WeightLayout::of(g, opts.dtype, limits),
            None => WeightLayout::default(),
        });

        let t2 = Instant::now();
        let (pipelines, popts, notes) = compile_pipelines(&ctx, opts, popts, plan, plan_graph.as_ref())?;
        let pipelines_s = t2.elapsed().as_secs_f64();

        let t3 = Instant::now();
        let arenas = upload_weights(&ctx, &layout, weights, opts.dtype)?;
        let weight_upload_s = t3.elapsed().as_secs_f64();
        let dummy = storage_buffer(&ctx.device, "dummy", 16, wgpu::BufferUsages::empty());
        let mut shared = Arc::new(GpuShared {
            ctx,
            pipelines: Mutex::new(pipelines),
            layout,
            arenas,
            plan: popts,
            load: LoadTimes { plan_s, device_s, pipelines_s, weight_upload_s },
            dummy,
            notes,
        });
        if let Some(cfg) = popts.limits.coop {
            let verdict = coop_self_check(&shared);
            let s = Arc::get_mut(&mut shared).expect("no session holds the model yet");
            match verdict {
                Ok(rel) => s.notes.push(format!(
                    "cooperative matrices: {s}x{s} {} fragments for Dense, TimeConv and the decoder convolutions \
                     (self-check against the tiled kernel: relative L2 {rel:.1e})",
                    cfg.ab.name(),
                    s = cfg.size
                )),
                Err(why) => {
                    s.plan.limits.coop = None;
                    s.notes.push(format!("cooperative matrices not used: {why}; using the tiled GEMM"));
                }
            }
        }
        Ok(GpuModel { shared })
    }
}

/// The planner's limits on the adapter of `choice` before a device exists: its binding limits,
/// the GEMM it prefers, subgroups and a usable cooperative-matrix configuration (tensor cores:
/// f32 accumulation, the storage precision's operands, one fixed subgroup size) unless a GEMM is
/// forced. An f16 model on an adapter without f16 shaders is an error.
fn adapter_plan_limits(choice: &AdapterChoice, opts: &GpuOptions) -> Result<PlanLimits> {
    let al = choice.adapter.limits();
    let features = choice.adapter.features();
    if opts.dtype == Dtype::F16 && !features.contains(wgpu::Features::SHADER_F16) {
        return Err(Error::DeviceLimits(format!("adapter `{}` has no f16 shaders (SHADER_F16)", choice.info.name)));
    }
    let coop = if features.contains(wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX) && opts.gemm == GemmVariant::Auto {
        let caps: Vec<CoopCaps> = choice.adapter.cooperative_matrix_properties().iter().map(CoopCaps::from).collect();
        let (lo, hi) = (choice.info.subgroup_min_size, choice.info.subgroup_max_size);
        choose_coop(&caps, opts.dtype, if lo == hi { hi } else { 0 })
    } else {
        None
    };
    Ok(PlanLimits {
        max_binding: al.max_storage_buffer_binding_size,
        offset_align: al.min_storage_buffer_offset_alignment as u64,
        direct_gemm: super::device::prefer_direct_gemm(&choice.info, opts.gemm),
        // The subgroup kernels run workgroups of 64 invocations made of whole subgroups.
        subgroups: opts.subgroups && features.contains(wgpu::Features::SUBGROUP) && choice.info.subgroup_max_size <= 64,
        coop,
    })
}

/// Create the device. The binding limit requested is what the model's `plan` binds at most
/// (plans of other batch sizes are split to fit it; without a plan, the adapter's up to 1 GiB);
/// buffers cannot be split, so the buffer-size limit is the adapter's (a bigger batch needs
/// bigger pool buffers).
fn request_device(choice: AdapterChoice, plan: Option<&Plan>, popts: &PlanOptions) -> Result<GpuContext> {
    let al = choice.adapter.limits();
    let (binding, buffer) = match plan {
        Some(p) => (p.largest_binding(), p.largest_buffer()),
        None => ((al.max_storage_buffer_binding_size.min(1 << 30), String::new()), (0, String::new())),
    };
    let mut need = needs_with(popts, binding, buffer);
    need.max_buffer = need.max_buffer.max(al.max_buffer_size.min(1 << 40));
    GpuContext::new(choice, &need)
}

/// Compile the pipelines `plan` uses. The cooperative-matrix GEMM compiles first in its own
/// error scope: a driver that rejects it gets the tiled GEMM (the options and plan without
/// cooperative matrices) and a note, not a failed load. Returns the pipelines, the options plans
/// are made with and the notes.
fn compile_pipelines(
    ctx: &GpuContext,
    opts: &GpuOptions,
    mut popts: PlanOptions,
    mut plan: Option<Plan>,
    plan_graph: Option<&Arc<Graph>>,
) -> Result<(PipelineCache, PlanOptions, Vec<String>)> {
    let mut pipelines = PipelineCache::new(opts.shader_checks);
    pipelines.coop = popts.limits.coop;
    let mut notes = vec![];
    if popts.limits.coop.is_some() {
        let compiled = ctx.scoped("compiling the cooperative-matrix GEMM", || {
            pipelines.get_or_create(&ctx.device, (Kernel::GemmCoop, opts.dtype));
        });
        if let Err(e) = compiled {
            notes.push(format!("cooperative matrices not used: the kernel did not compile ({e}); using the tiled GEMM"));
            popts.limits.coop = None;
            pipelines = PipelineCache::new(opts.shader_checks);
            plan = plan_graph.map(|g| Plan::from_graph(g.clone(), popts, &[], None)).transpose()?;
        }
    }
    if let Some(p) = &plan {
        ctx.scoped("creating pipelines", || {
            for k in p.kernels() {
                pipelines.get_or_create(&ctx.device, (k, opts.dtype));
            }
        })?;
    }
    // Pipelines compile lazily on some drivers; a wait makes the figure honest.
    ctx.wait()?;
    Ok((pipelines, popts, notes))
}

/// The weight arenas of `layout`, with `weights` uploaded in storage precision `dtype`.
fn upload_weights(ctx: &GpuContext, layout: &WeightLayout, weights: &PreparedWeights, dtype: Dtype) -> Result<Vec<wgpu::Buffer>> {
    let arenas = ctx.scoped("uploading weights", || {
        let arenas: Vec<wgpu::Buffer> = layout
            .arenas
            .iter()
            .enumerate()
            .map(|(i, &b)| storage_buffer(&ctx.device, &format!("weights {i}"), b, wgpu::BufferUsages::empty()))
            .collect();
        for (name, arr) in &weights.by_name {
            if let Some(&(a, off)) = layout.place.get(name) {
                ctx.queue.write_buffer(&arenas[a], off, &encode(&arr.data, dtype));
            }
        }
        arenas
    })?;
    ctx.queue.submit([]);
    ctx.wait()?;
    Ok(arenas)
}

/// Run a small dense product (odd sizes, bias, activation, residual) with the cooperative-matrix
/// GEMM and with the tiled one; their relative L2 difference, or why they disagree.
fn coop_self_check(shared: &Arc<GpuShared>) -> std::result::Result<f64, String> {
    use crate::model::{Act, Op};
    let (m, k, n) = (70usize, 40usize, 36usize);
    let gen = |len: usize, seed: u32| -> Vec<f32> {
        (0..len)
            .map(|i| (((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) % 2001) as f32 / 1000.0 - 1.0)
            .collect()
    };
    let x = Array::new(&[m, k], gen(m * k, 1));
    let w = Array::new(&[k, n], gen(k * n, 2));
    let b = Array::new(&[n], gen(n, 3));
    let r = Array::new(&[m, n], gen(m * n, 4));
    let op = Op::Dense { act: Act::Gelu, bias: true, residual: true };
    let graph = Arc::new(Graph::single_op(&op, &[&x.shape, &w.shape, &b.shape, &r.shape], &[m, n]));
    let feeds = [&x, &w, &b, &r];
    let mut s = GpuSession::new(shared.clone());
    let coop = s.run(&graph, &feeds, Capture::None, false).map_err(|e| format!("the cooperative-matrix GEMM failed ({e})"))?;
    s.plan.limits.coop = None;
    s.plan.limits.direct_gemm = false;
    let tiled = s.run(&graph, &feeds, Capture::None, false).map_err(|e| format!("the tiled GEMM failed ({e})"))?;
    let (rel, _, _) = crate::stats::error_stats(&coop.output.data, &tiled.output.data);
    let limit = match shared.plan.dtype {
        Dtype::F32 => 1e-5,
        Dtype::F16 => 1e-2,
    };
    if rel.is_finite() && rel <= limit {
        Ok(rel)
    } else {
        Err(format!("they differ from the tiled kernel on a {m}x{k}x{n} product (relative L2 {rel:.2e}, limit {limit:.0e})"))
    }
}

impl GpuModel {
    /// What loading decided that a caller may want to know (tensor cores used or not, ...).
    pub fn notes(&self) -> &[String] {
        &self.shared.notes
    }
}

impl ExecModel for GpuModel {
    fn describe(&self) -> String {
        format!("gpu: {}", self.shared.ctx.describe())
    }

    fn is_gpu(&self) -> bool {
        true
    }

    fn session(&self) -> Result<Box<dyn ExecSession>> {
        Ok(Box::new(GpuSession::new(self.shared.clone())))
    }
}

struct Timestamps {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    period_ns: f64,
}

/// A plan with its device buffers and bind groups.
pub(crate) struct Prepared {
    pub plan: Plan,
    buffers: Vec<wgpu::Buffer>,
    /// Per step, per dispatch: the pipeline and its bind group.
    dispatches: Vec<Vec<(wgpu::ComputePipeline, wgpu::BindGroup)>>,
    /// Read-back buffers of the output and the kept tensors.
    readback: Vec<(TensorId, wgpu::Buffer)>,
    timestamps: Option<Timestamps>,
    _params: wgpu::Buffer,
}

/// One stream of GPU runs on a shared model.
pub(crate) struct GpuSession {
    shared: Arc<GpuShared>,
    plans: PlanCache<Prepared>,
    /// The options plans are made with (the model's; smaller limits or another GEMM variant in
    /// tests that exercise splitting and every kernel).
    pub plan: PlanOptions,
    /// The options the cached plans were made with.
    cached_options: PlanOptions,
}

impl GpuSession {
    pub fn new(shared: Arc<GpuShared>) -> GpuSession {
        let plan = shared.plan;
        GpuSession { shared, plans: PlanCache::new(4), plan, cached_options: plan }
    }

    /// The plan for `(graph, capture)`, materialised on first use.
    pub(crate) fn prepared(&mut self, graph: &Arc<Graph>, capture: Capture) -> Result<&mut Prepared> {
        // Plans made with other options are other plans.
        if self.cached_options != self.plan {
            self.plans = PlanCache::new(4);
            self.cached_options = self.plan;
        }
        let (shared, popts) = (&self.shared, self.plan);
        self.plans.get_or_try_insert(graph, capture, || {
            let plan = Plan::from_graph(graph.clone(), popts, &capture.tensors(graph), Some(shared.layout.clone()))?;
            let n = needs(&plan);
            let have = &shared.ctx.limits;
            if n.max_binding > have.max_storage_buffer_binding_size || n.max_buffer > have.max_buffer_size {
                return Err(Error::DeviceLimits(format!(
                    "batch {} needs a {}-byte binding (`{}`) and a {}-byte buffer (`{}`), beyond the device's limits",
                    graph.batch, n.max_binding, n.binding_tensor, n.max_buffer, n.buffer_tensor
                )));
            }
            prepare(shared, plan)
        })
    }
}

impl ExecSession for GpuSession {
    fn run(&mut self, graph: &Arc<Graph>, feeds: &[&Array], capture: Capture, profile: bool) -> Result<RunOutput> {
        let shared = self.shared.clone();
        let ctx = &shared.ctx;
        ctx.take_error()?;
        let p = self.prepared(graph, capture)?;
        let dtype = p.plan.options.dtype;
        for ((_, t), arr) in p.plan.graph.inputs.iter().zip(feeds) {
            let b = p.plan.storage.buffer_of[*t].expect("inputs have buffers");
            ctx.queue.write_buffer(&p.buffers[b], 0, &encode(&arr.data, dtype));
        }
        let g = &p.plan.graph;
        let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("forward") });
        let profile = profile && p.timestamps.is_some();
        for (si, stage) in p.plan.stages.iter().enumerate() {
            let tw = match (&p.timestamps, profile) {
                (Some(ts), true) => Some(wgpu::ComputePassTimestampWrites {
                    query_set: &ts.set,
                    beginning_of_pass_write_index: Some(2 * si as u32),
                    end_of_pass_write_index: Some(2 * si as u32 + 1),
                }),
                _ => None,
            };
            let mut pass =
                enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(&stage.name), timestamp_writes: tw });
            for s in stage.steps.clone() {
                for ((pipeline, bg), d) in p.dispatches[s].iter().zip(&p.plan.steps[s].dispatches) {
                    pass.set_pipeline(pipeline);
                    pass.set_bind_group(0, bg, &[]);
                    let [x, y, z] = d.workgroups;
                    pass.dispatch_workgroups(x, y, z);
                }
            }
        }
        for (t, rb) in &p.readback {
            let bytes = stored_bytes(g.tensor(*t).numel(), dtype);
            let b = p.plan.storage.buffer_of[*t].expect("read-back tensors have buffers");
            enc.copy_buffer_to_buffer(&p.buffers[b], p.plan.storage.offset[*t], rb, 0, bytes);
        }
        if let (Some(ts), true) = (&p.timestamps, profile) {
            let n = 2 * p.plan.stages.len() as u32;
            enc.resolve_query_set(&ts.set, 0..n, &ts.resolve, 0);
            enc.copy_buffer_to_buffer(&ts.resolve, 0, &ts.read, 0, 8 * n as u64);
        }
        ctx.scoped("recording the forward pass", || ctx.queue.submit([enc.finish()]))?;
        let mut read: Vec<(TensorId, Array)> = Vec::with_capacity(p.readback.len());
        for (t, rb) in &p.readback {
            let td = g.tensor(*t);
            let raw = ctx.read_bytes(rb, stored_bytes(td.numel(), dtype))?;
            read.push((*t, Array::new(&td.shape, decode(&raw, td.numel(), dtype))));
        }
        let stages = match (&p.timestamps, profile) {
            (Some(ts), true) => {
                let n = 2 * p.plan.stages.len();
                let raw = ctx.read_u64(&ts.read, 8 * n as u64)?;
                p.plan
                    .stages
                    .iter()
                    .enumerate()
                    .map(|(i, st)| StageTime {
                        stage: st.name.clone(),
                        section: st.section,
                        nodes: st.nodes,
                        seconds: raw[2 * i + 1].saturating_sub(raw[2 * i]) as f64 * ts.period_ns * 1e-9,
                        flops: p.plan.steps[st.steps.clone()].iter().map(|s| s.flops).sum(),
                        model_flops: p.plan.steps[st.steps.clone()].iter().map(|s| s.model_flops).sum(),
                    })
                    .collect()
            }
            _ => vec![],
        };
        let output = read.remove(0).1;
        Ok(RunOutput { output, captured: read, stages })
    }

    fn activation_bytes(&self, graph: &Graph, capture: Capture) -> Result<u64> {
        let plan =
            Plan::from_graph(Arc::new(graph.clone()), self.plan, &capture.tensors(graph), Some(self.shared.layout.clone()))?;
        let m = plan.memory();
        Ok(m.pool + m.output)
    }

    fn lose_device(&self) {
        self.shared.ctx.device.destroy();
    }
}

/// Allocate a plan's buffers (weight arenas shared) and bind groups.
fn prepare(shared: &GpuShared, plan: Plan) -> Result<Prepared> {
    let ctx = &shared.ctx;
    let device = &ctx.device;
    let dtype = plan.options.dtype;
    ctx.scoped("allocating the plan's buffers", || -> Result<Prepared> {
        let mut buffers = Vec::with_capacity(plan.buffers.len());
        let mut arena = 0usize;
        for (i, b) in plan.buffers.iter().enumerate() {
            buffers.push(match b.role {
                Role::Weight => {
                    let a = shared.arenas.get(arena).cloned().ok_or_else(|| {
                        Error::weight(
                            b.tensors.first().map(|&t| plan.graph.tensor(t).name.as_str()).unwrap_or("?"),
                            "is not among the model's prepared weights",
                        )
                    })?;
                    arena += 1;
                    a
                }
                _ => {
                    let first = b.tensors.first().map(|&t| plan.graph.tensor(t).name.clone()).unwrap_or_default();
                    storage_buffer(device, &format!("buffer {i} ({first})"), b.bytes, wgpu::BufferUsages::empty())
                }
            });
        }
        // All dispatch parameters in one uniform buffer, 256 bytes apart.
        let count = plan.dispatch_count().max(1);
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("dispatch parameters"),
            size: count as u64 * PARAM_STRIDE,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut blob = vec![0u8; count * PARAM_STRIDE as usize];
        let mut dispatches = Vec::with_capacity(plan.steps.len());
        let mut di = 0usize;
        let mut pipelines = shared.pipelines.lock().unwrap_or_else(|e| e.into_inner());
        for step in &plan.steps {
            let mut groups = Vec::with_capacity(step.dispatches.len());
            for d in &step.dispatches {
                blob[di * PARAM_STRIDE as usize..][..d.params.len()].copy_from_slice(&d.params);
                let pipeline = pipelines.get_or_create(device, (d.kernel, dtype)).clone();
                let layout = pipeline.get_bind_group_layout(0);
                let res = |b: &super::lower::Binding| {
                    let buffer = match plan.binding_buffer(b) {
                        Some(i) => &buffers[i],
                        None => &shared.dummy,
                    };
                    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer,
                        offset: if b.tensor.is_some() { plan.binding_offset(b) } else { 0 },
                        size: std::num::NonZeroU64::new(b.size.next_multiple_of(4)),
                    })
                };
                let mut entries = vec![
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: &params,
                            offset: di as u64 * PARAM_STRIDE,
                            size: std::num::NonZeroU64::new((d.params.len() as u64).next_multiple_of(16)),
                        }),
                    },
                    wgpu::BindGroupEntry { binding: 1, resource: res(&d.output) },
                ];
                for (k, b) in d.inputs.iter().enumerate() {
                    entries.push(wgpu::BindGroupEntry { binding: 2 + k as u32, resource: res(b) });
                }
                let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some(&step.label),
                    layout: &layout,
                    entries: &entries,
                });
                groups.push((pipeline, bg));
                di += 1;
            }
            dispatches.push(groups);
        }
        drop(pipelines);
        ctx.queue.write_buffer(&params, 0, &blob);
        let g = &plan.graph;
        let readback = std::iter::once(g.output)
            .chain(plan.keep.iter().copied())
            .map(|t| (t, readback_buffer(device, &g.tensor(t).name, stored_bytes(g.tensor(t).numel(), dtype))))
            .collect();
        let timestamps = if ctx.timestamps {
            let n = 2 * plan.stages.len() as u32;
            Some(Timestamps {
                set: device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("stage times"),
                    ty: wgpu::QueryType::Timestamp,
                    count: n,
                }),
                resolve: device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("timestamp resolve"),
                    size: 8 * n as u64,
                    usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                }),
                read: readback_buffer(device, "timestamp readback", 8 * n as u64),
                period_ns: ctx.queue.get_timestamp_period() as f64,
            })
        } else {
            None
        };
        Ok(Prepared { plan, buffers, dispatches, readback, timestamps, _params: params })
    })?
}
