//! Running plans on a device. The [`GpuModel`] is loaded once (device, pipelines, weight buffers)
//! and shared; each [`GpuSession`] materialises the plans it runs (activation buffers, bind
//! groups, parameter blocks, read-back buffers, timestamp queries), once per graph and capture
//! set. A run writes the inputs, records every stage as one compute pass into one command
//! encoder, copies the output and the captured tensors out, submits once and reads back.

use super::device::{AdapterChoice, GpuContext, Needs};
use super::kernels::PipelineCache;
use super::plan::{Plan, PlanLimits, Role};
use crate::cpu::PreparedWeights;
use crate::error::{Error, Result};
use crate::exec::{Capture, ExecModel, ExecSession, PlanCache, RunOutput, StageTime};
use crate::model::{Graph, TensorId};
use crate::options::{AdapterOptions, GemmVariant};
use crate::tensors::Array;
use std::collections::HashMap;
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
#[derive(Clone, Debug, Default)]
pub(crate) struct GpuOptions {
    pub adapter: AdapterOptions,
    pub gemm: GemmVariant,
    pub buffer_reuse: bool,
    /// Refuse software adapters (for `Backend::Auto`), unless `adapter` names one.
    pub hardware_only: bool,
}

/// The kernels' static needs from an adapter (besides the plan's bindings).
const STORAGE_BUFFERS_PER_STAGE: u32 = 6;
const WORKGROUP_STORAGE: u32 = 16384;

pub(crate) fn needs(plan: &Plan) -> Needs {
    let (max_binding, binding_tensor) = plan.largest_binding();
    let (max_buffer, buffer_tensor) = plan.largest_buffer();
    Needs {
        max_binding,
        binding_tensor,
        max_buffer,
        buffer_tensor,
        storage_buffers_per_stage: STORAGE_BUFFERS_PER_STAGE,
        workgroup_storage: WORKGROUP_STORAGE,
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

/// What every session of one GPU model shares.
pub(crate) struct GpuShared {
    pub ctx: GpuContext,
    pipelines: Mutex<PipelineCache>,
    /// Weight buffers by graph tensor name (uploaded once).
    weights: HashMap<String, wgpu::Buffer>,
    /// The limits plans are made with (the device's, and the GEMM variant).
    pub limits: PlanLimits,
    pub reuse: bool,
    pub load: LoadTimes,
    dummy: wgpu::Buffer,
}

impl GpuShared {
    /// The pipeline of kernel `k` (compiled on first use).
    pub fn pipeline(&self, k: super::kernels::Kernel) -> wgpu::ComputePipeline {
        self.pipelines.lock().unwrap_or_else(|e| e.into_inner()).get_or_create(&self.ctx.device, k).clone()
    }
}

/// The GPU backend's shared part.
pub(crate) struct GpuModel {
    pub shared: Arc<GpuShared>,
}

impl GpuModel {
    /// Choose the adapter, plan `plan_graph` (the model at batch 1) to learn the limits to
    /// request, create the device, compile the plan's pipelines and upload `weights`.
    pub fn new(weights: &PreparedWeights, plan_graph: Option<Arc<Graph>>, opts: &GpuOptions) -> Result<GpuModel> {
        let t0 = Instant::now();
        let choice: AdapterChoice = super::device::choose_adapter(&opts.adapter, opts.hardware_only)?;
        let al = choice.adapter.limits();
        let limits = PlanLimits {
            max_binding: al.max_storage_buffer_binding_size,
            offset_align: al.min_storage_buffer_offset_alignment as u64,
            direct_gemm: super::device::prefer_direct_gemm(&choice.info, opts.gemm),
        };
        let plan = plan_graph.map(|g| Plan::from_graph(g, limits, opts.buffer_reuse, &[])).transpose()?;
        let plan_s = t0.elapsed().as_secs_f64();

        let t1 = Instant::now();
        // The binding limit requested is what the model's plan binds at most (plans of other
        // batch sizes are split to fit it); buffers cannot be split, so the buffer-size limit is
        // the adapter's (a bigger batch needs bigger pool buffers).
        let mut need = match &plan {
            Some(p) => needs(p),
            None => Needs {
                max_binding: al.max_storage_buffer_binding_size.min(1 << 30),
                binding_tensor: String::new(),
                max_buffer: 0,
                buffer_tensor: String::new(),
                storage_buffers_per_stage: STORAGE_BUFFERS_PER_STAGE,
                workgroup_storage: WORKGROUP_STORAGE,
            },
        };
        need.max_buffer = need.max_buffer.max(al.max_buffer_size.min(1 << 40));
        let ctx = GpuContext::new(choice, &need)?;
        let device_s = t1.elapsed().as_secs_f64();
        let limits = PlanLimits {
            max_binding: ctx.limits.max_storage_buffer_binding_size,
            offset_align: ctx.limits.min_storage_buffer_offset_alignment as u64,
            direct_gemm: limits.direct_gemm,
        };

        let t2 = Instant::now();
        let mut pipelines = PipelineCache::new();
        if let Some(p) = &plan {
            ctx.scoped("creating pipelines", || {
                for k in p.kernels() {
                    pipelines.get_or_create(&ctx.device, k);
                }
            })?;
        }
        // Pipelines compile lazily on some drivers; a wait makes the figure honest.
        ctx.wait()?;
        let pipelines_s = t2.elapsed().as_secs_f64();

        let t3 = Instant::now();
        let buffers = ctx.scoped("uploading weights", || {
            let mut buffers = HashMap::new();
            for (name, arr) in &weights.by_name {
                let b = storage_buffer(&ctx.device, name, 4 * arr.len() as u64, wgpu::BufferUsages::empty());
                ctx.queue.write_buffer(&b, 0, bytemuck::cast_slice(&arr.data));
                buffers.insert(name.clone(), b);
            }
            buffers
        })?;
        ctx.queue.submit([]);
        ctx.wait()?;
        let weight_upload_s = t3.elapsed().as_secs_f64();
        let dummy = storage_buffer(&ctx.device, "dummy", 16, wgpu::BufferUsages::empty());
        Ok(GpuModel {
            shared: Arc::new(GpuShared {
                ctx,
                pipelines: Mutex::new(pipelines),
                weights: buffers,
                limits,
                reuse: opts.buffer_reuse,
                load: LoadTimes { plan_s, device_s, pipelines_s, weight_upload_s },
                dummy,
            }),
        })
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
    /// The limits plans are made with (the model's; smaller in tests that exercise splitting).
    pub limits: PlanLimits,
}

impl GpuSession {
    pub fn new(shared: Arc<GpuShared>) -> GpuSession {
        let limits = shared.limits;
        GpuSession { shared, plans: PlanCache::new(4), limits }
    }

    /// The plan for `(graph, capture)`, materialised on first use.
    pub(crate) fn prepared(&mut self, graph: &Arc<Graph>, capture: Capture) -> Result<&mut Prepared> {
        let (shared, limits) = (&self.shared, self.limits);
        self.plans.get_or_try_insert(graph, capture, || {
            let plan = Plan::from_graph(graph.clone(), limits, shared.reuse, &capture.tensors(graph))?;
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
        for ((_, t), arr) in p.plan.graph.inputs.iter().zip(feeds) {
            ctx.queue.write_buffer(&p.buffers[p.plan.buffer_of[*t]], 0, bytemuck::cast_slice(&arr.data));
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
            let bytes = g.tensor(*t).bytes() as u64;
            enc.copy_buffer_to_buffer(&p.buffers[p.plan.buffer_of[*t]], 0, rb, 0, bytes);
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
            read.push((*t, Array::new(&td.shape, ctx.read_f32(rb, td.bytes() as u64)?)));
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
                        nodes: st.steps.len(),
                        seconds: raw[2 * i + 1].saturating_sub(raw[2 * i]) as f64 * ts.period_ns * 1e-9,
                        flops: p.plan.steps[st.steps.clone()].iter().map(|s| s.flops).sum(),
                    })
                    .collect()
            }
            _ => vec![],
        };
        let output = read.remove(0).1;
        Ok(RunOutput { output, captured: read, stages })
    }

    fn activation_bytes(&self, graph: &Graph, capture: Capture) -> Result<u64> {
        let plan = Plan::from_graph(Arc::new(graph.clone()), self.limits, self.shared.reuse, &capture.tensors(graph))?;
        let m = plan.memory();
        Ok(m.pool + m.output)
    }
}

/// Allocate a plan's buffers (weights shared) and bind groups.
fn prepare(shared: &GpuShared, plan: Plan) -> Result<Prepared> {
    let ctx = &shared.ctx;
    let device = &ctx.device;
    ctx.scoped("allocating the plan's buffers", || -> Result<Prepared> {
        let mut buffers = Vec::with_capacity(plan.buffers.len());
        for (i, b) in plan.buffers.iter().enumerate() {
            let first = plan.graph.tensor(b.tensors[0]).name.clone();
            buffers.push(match b.role {
                Role::Weight => shared
                    .weights
                    .get(&first)
                    .cloned()
                    .ok_or_else(|| Error::weight(&first, "is not among the model's prepared weights"))?,
                _ => storage_buffer(device, &format!("buffer {i} ({first})"), b.bytes, wgpu::BufferUsages::empty()),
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
                blob[di * PARAM_STRIDE as usize..][..64].copy_from_slice(bytemuck::cast_slice(&d.params));
                let pipeline = pipelines.get_or_create(device, d.kernel).clone();
                let layout = pipeline.get_bind_group_layout(0);
                let res = |b: &super::plan::Binding| {
                    let buffer = match b.tensor {
                        Some(t) => &buffers[plan.buffer_of[t]],
                        None => &shared.dummy,
                    };
                    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer,
                        offset: b.offset,
                        size: std::num::NonZeroU64::new(b.size),
                    })
                };
                let mut entries = vec![
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: &params,
                            offset: di as u64 * PARAM_STRIDE,
                            size: std::num::NonZeroU64::new(64),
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
            .map(|t| (t, readback_buffer(device, &g.tensor(t).name, g.tensor(t).bytes() as u64)))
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
