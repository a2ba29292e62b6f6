//! Materialising a [`Plan`] on a device and running it: buffers and bind groups are created once
//! per plan, weights uploaded once per executor; a run writes the inputs, records every stage
//! (one compute pass per MODEL.md section) into one command encoder, submits once and reads
//! back the logits.

use super::device::{AdapterChoice, GpuContext, Needs};
use super::kernels::PipelineCache;
use super::plan::{Plan, PlanLimits, Role};
use crate::config::Preset;
use crate::error::{Error, Result};
use crate::io::Inputs;
use crate::model::TensorId;
use crate::tensors::Array;
use crate::weights::Weights;
use std::collections::{BTreeMap, HashMap};
use std::time::Instant;

fn gpu_err(msg: impl Into<String>) -> Error {
    Error::Gpu(msg.into())
}

const PARAM_STRIDE: u64 = 256;

/// One-time costs of loading, in seconds.
#[derive(Clone, Copy, Debug, Default)]
pub struct LoadTimes {
    pub plan_s: f64,
    pub device_s: f64,
    pub pipelines_s: f64,
    pub weight_upload_s: f64,
    pub buffers_s: f64,
}

/// GPU time per stage of the last profiled run.
#[derive(Clone, Debug)]
pub struct StageTime {
    pub section: &'static str,
    pub steps: usize,
    pub seconds: f64,
    pub flops: u64,
}

struct Timestamps {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    period_ns: f64,
}

/// A plan with its device buffers and bind groups.
pub struct Prepared {
    pub plan: Plan,
    pub(crate) buffers: Vec<wgpu::Buffer>,
    pub(crate) bind_groups: Vec<Vec<wgpu::BindGroup>>,
    pub(crate) readback: wgpu::Buffer,
    timestamps: Option<Timestamps>,
    _params: wgpu::Buffer,
}

/// The kernels' static needs from an adapter (besides the plan's bindings).
const STORAGE_BUFFERS_PER_STAGE: u32 = 6;
const WORKGROUP_STORAGE: u32 = 16384;

pub fn needs(plan: &Plan) -> Needs {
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

/// The weights of one preset on a device, uploaded once, by graph tensor name.
pub(crate) struct DeviceWeights {
    pub(crate) buffers: HashMap<String, wgpu::Buffer>,
}

pub struct Executor {
    pub ctx: GpuContext,
    pipelines: PipelineCache,
    weights: DeviceWeights,
    host_weights: Weights,
    dummy: wgpu::Buffer,
    pub prepared: Prepared,
    pub load: LoadTimes,
    reuse: bool,
    /// Record timestamps per stage (when the adapter has them).
    pub profile: bool,
    pub last_stage_times: Vec<StageTime>,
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

impl Executor {
    pub fn new(weights: Weights, hardware_only: bool, batch: usize, reuse: bool) -> Result<Executor> {
        let t0 = Instant::now();
        let choice: AdapterChoice = super::device::choose_adapter(hardware_only)?;
        let al = choice.adapter.limits();
        let limits = PlanLimits {
            max_binding: al.max_storage_buffer_binding_size,
            offset_align: al.min_storage_buffer_offset_alignment as u64,
            direct_gemm: super::device::prefer_direct_gemm(&choice.info),
        };
        let plan = Plan::build(weights.preset, batch, limits, reuse)?;
        let plan_s = t0.elapsed().as_secs_f64();

        let t1 = Instant::now();
        // The binding limit requested is what this plan binds at most; plans for other batch
        // sizes are split to fit it. Buffers cannot be split, so the buffer-size limit is the
        // adapter's (a bigger batch needs bigger pool buffers).
        let mut need = needs(&plan);
        need.max_buffer = need.max_buffer.max(al.max_buffer_size);
        let ctx = GpuContext::new(choice, &need)?;
        let device_s = t1.elapsed().as_secs_f64();

        let t2 = Instant::now();
        let mut pipelines = PipelineCache::new();
        ctx.scoped("creating pipelines", || {
            for k in plan.kernels() {
                pipelines.get_or_create(&ctx.device, k);
            }
        })?;
        // Pipelines compile lazily on some drivers; a wait makes the figure honest.
        ctx.wait()?;
        let pipelines_s = t2.elapsed().as_secs_f64();

        let t3 = Instant::now();
        let host = crate::model::prepare::weights(&plan.graph, &weights);
        let dev_weights = ctx.scoped("uploading weights", || {
            let mut buffers = HashMap::new();
            for (id, arr) in &host {
                let name = plan.graph.tensor(*id).name.clone();
                let b = storage_buffer(&ctx.device, &name, 4 * arr.len() as u64, wgpu::BufferUsages::empty());
                ctx.queue.write_buffer(&b, 0, bytemuck::cast_slice(&arr.data));
                buffers.insert(name, b);
            }
            DeviceWeights { buffers }
        })?;
        ctx.queue.submit([]);
        ctx.wait()?;
        let weight_upload_s = t3.elapsed().as_secs_f64();

        let dummy = storage_buffer(&ctx.device, "dummy", 16, wgpu::BufferUsages::empty());
        let t4 = Instant::now();
        let prepared = prepare(&ctx, &mut pipelines, &dev_weights, &dummy, plan)?;
        let buffers_s = t4.elapsed().as_secs_f64();
        Ok(Executor {
            ctx,
            pipelines,
            weights: dev_weights,
            host_weights: weights,
            dummy,
            prepared,
            load: LoadTimes { plan_s, device_s, pipelines_s, weight_upload_s, buffers_s },
            reuse,
            profile: false,
            last_stage_times: vec![],
        })
    }

    pub fn preset(&self) -> Preset {
        self.host_weights.preset
    }

    pub fn host_weights(&self) -> &Weights {
        &self.host_weights
    }

    /// Make sure the prepared plan is for `batch` (re-plan once when it changes).
    pub fn ensure_batch(&mut self, batch: usize) -> Result<()> {
        if self.prepared.plan.graph.batch == batch {
            return Ok(());
        }
        let limits = PlanLimits {
            max_binding: self.ctx.limits.max_storage_buffer_binding_size,
            offset_align: self.ctx.limits.min_storage_buffer_offset_alignment as u64,
            direct_gemm: self.prepared.plan.limits.direct_gemm,
        };
        let plan = Plan::build(self.preset(), batch, limits, self.reuse)?;
        let n = needs(&plan);
        if n.max_binding > self.ctx.limits.max_storage_buffer_binding_size || n.max_buffer > self.ctx.limits.max_buffer_size {
            return Err(gpu_err(format!(
                "batch {batch} needs a {}-byte binding (`{}`) and a {}-byte buffer (`{}`), beyond the device's limits",
                n.max_binding, n.binding_tensor, n.max_buffer, n.buffer_tensor
            )));
        }
        // Free the old plan's buffers before allocating the new ones.
        self.prepared.buffers.clear();
        self.prepared.bind_groups.clear();
        self.prepared = prepare(&self.ctx, &mut self.pipelines, &self.weights, &self.dummy, plan)?;
        Ok(())
    }

    fn write_inputs(&self, inputs: &Inputs) -> Result<()> {
        let p = &self.prepared;
        for (name, t) in &p.plan.graph.inputs {
            let arr = input_array(inputs, name)?;
            let want = &p.plan.graph.tensor(*t).shape;
            if &arr.shape != want {
                return Err(Error::tensor(name, format!("shape {:?}, the plan expects {:?}", arr.shape, want)));
            }
            self.ctx.queue.write_buffer(&p.buffers[p.plan.buffer_of[*t]], 0, bytemuck::cast_slice(&arr.data));
        }
        Ok(())
    }

    fn record_step(&self, pass: &mut wgpu::ComputePass<'_>, step: usize) {
        let p = &self.prepared;
        for (d, bg) in p.plan.steps[step].dispatches.iter().zip(&p.bind_groups[step]) {
            pass.set_pipeline(self.pipelines.get(d.kernel));
            pass.set_bind_group(0, bg, &[]);
            let [x, y, z] = d.workgroups;
            pass.dispatch_workgroups(x, y, z);
        }
    }

    /// One forward pass. `capture`: tensors to read back besides the logits (intermediates);
    /// when non-empty every step gets its own pass so that each tensor can be copied out right
    /// after its producer (before its pool buffer is reused).
    pub fn run(&mut self, inputs: &Inputs, capture: &[TensorId]) -> Result<(Array, BTreeMap<TensorId, Array>)> {
        self.ensure_batch(inputs.batch())?;
        self.ctx.take_error()?;
        self.write_inputs(inputs)?;
        let p = &self.prepared;
        let device = &self.ctx.device;
        let g = &p.plan.graph;
        let mut staging: Vec<(TensorId, wgpu::Buffer)> = Vec::new();
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("forward") });
        let profile = self.profile && p.timestamps.is_some() && capture.is_empty();
        if capture.is_empty() {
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
                    enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(stage.section), timestamp_writes: tw });
                for s in stage.steps.clone() {
                    self.record_step(&mut pass, s);
                }
            }
        } else {
            for (si, step) in p.plan.steps.iter().enumerate() {
                {
                    let mut pass =
                        enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(&step.label), timestamp_writes: None });
                    self.record_step(&mut pass, si);
                }
                let out = g.nodes[step.node].output;
                if capture.contains(&out) {
                    let bytes = g.tensor(out).bytes() as u64;
                    let sb = readback_buffer(device, &g.tensor(out).name, bytes);
                    enc.copy_buffer_to_buffer(&p.buffers[p.plan.buffer_of[out]], 0, &sb, 0, bytes);
                    staging.push((out, sb));
                }
            }
        }
        let out = g.output;
        let out_bytes = g.tensor(out).bytes() as u64;
        enc.copy_buffer_to_buffer(&p.buffers[p.plan.buffer_of[out]], 0, &p.readback, 0, out_bytes);
        if let (Some(ts), true) = (&p.timestamps, profile) {
            let n = 2 * p.plan.stages.len() as u32;
            enc.resolve_query_set(&ts.set, 0..n, &ts.resolve, 0);
            enc.copy_buffer_to_buffer(&ts.resolve, 0, &ts.read, 0, 8 * n as u64);
        }
        self.ctx.scoped("recording the forward pass", || {
            self.ctx.queue.submit([enc.finish()]);
        })?;
        let logits = Array::new(&g.tensor(out).shape, self.ctx.read_f32(&p.readback, out_bytes)?);
        let mut inter = BTreeMap::new();
        for (t, sb) in &staging {
            let td = g.tensor(*t);
            inter.insert(*t, Array::new(&td.shape, self.ctx.read_f32(sb, td.bytes() as u64)?));
        }
        if let (Some(ts), true) = (&p.timestamps, profile) {
            let n = 2 * p.plan.stages.len();
            let raw = self.ctx.read_u64(&ts.read, 8 * n as u64)?;
            self.last_stage_times = p
                .plan
                .stages
                .iter()
                .enumerate()
                .map(|(i, st)| StageTime {
                    section: st.section,
                    steps: st.steps.len(),
                    seconds: raw[2 * i + 1].saturating_sub(raw[2 * i]) as f64 * ts.period_ns * 1e-9,
                    flops: p.plan.steps[st.steps.clone()].iter().map(|s| s.flops).sum(),
                })
                .collect();
        }
        Ok((logits, inter))
    }

    /// Run step by step, handing each step's output to `f` right after it was computed
    /// (one submission per step; for debugging). `f` returns false to stop.
    pub fn run_stepwise(&mut self, inputs: &Inputs, mut f: impl FnMut(usize, Array) -> Result<bool>) -> Result<()> {
        self.ensure_batch(inputs.batch())?;
        self.ctx.take_error()?;
        self.write_inputs(inputs)?;
        let p = &self.prepared;
        let g = &p.plan.graph;
        let largest = g.nodes.iter().map(|n| g.tensor(n.output).bytes()).max().unwrap_or(4) as u64;
        let staging = readback_buffer(&self.ctx.device, "stepwise readback", largest);
        for (si, step) in p.plan.steps.iter().enumerate() {
            let mut enc = self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(&step.label) });
            {
                let mut pass =
                    enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(&step.label), timestamp_writes: None });
                self.record_step(&mut pass, si);
            }
            let out = g.nodes[step.node].output;
            let bytes = g.tensor(out).bytes() as u64;
            enc.copy_buffer_to_buffer(&p.buffers[p.plan.buffer_of[out]], 0, &staging, 0, bytes);
            self.ctx.queue.submit([enc.finish()]);
            let data = self.ctx.read_f32(&staging, bytes)?;
            if !f(si, Array::new(&g.tensor(out).shape, data))? {
                break;
            }
        }
        Ok(())
    }
}

/// The `Inputs` field for a graph input name.
pub fn input_array<'a>(inputs: &'a Inputs, name: &str) -> Result<&'a Array> {
    use crate::io::*;
    Ok(match name {
        OGM => &inputs.ogm,
        MAP_IMAGE => &inputs.map_image,
        VEC_FLOW => &inputs.vec_flow,
        ACTORS => &inputs.actors,
        OCCL_ACTORS => &inputs.occl_actors,
        other => return Err(gpu_err(format!("the graph wants an input `{other}` that Inputs does not have"))),
    })
}

/// Allocate a plan's buffers (weights shared) and bind groups.
pub(crate) fn prepare(
    ctx: &GpuContext,
    pipelines: &mut PipelineCache,
    weights: &DeviceWeights,
    dummy: &wgpu::Buffer,
    plan: Plan,
) -> Result<Prepared> {
    let device = &ctx.device;
    ctx.scoped("allocating the plan's buffers", || -> Result<Prepared> {
        let mut buffers = Vec::with_capacity(plan.buffers.len());
        for (i, b) in plan.buffers.iter().enumerate() {
            let first = plan.graph.tensor(b.tensors[0]).name.clone();
            buffers.push(match b.role {
                Role::Weight => {
                    weights.buffers.get(&first).cloned().ok_or_else(|| gpu_err(format!("weight `{first}` was not uploaded")))?
                }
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
        let mut bind_groups = Vec::with_capacity(plan.steps.len());
        let mut di = 0usize;
        for step in &plan.steps {
            let mut groups = Vec::with_capacity(step.dispatches.len());
            for d in &step.dispatches {
                blob[di * PARAM_STRIDE as usize..][..64].copy_from_slice(bytemuck::cast_slice(&d.params));
                let layout = pipelines.get_or_create(device, d.kernel).get_bind_group_layout(0);
                let res = |b: &super::plan::Binding| {
                    let buffer = match b.tensor {
                        Some(t) => &buffers[plan.buffer_of[t]],
                        None => dummy,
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
                groups.push(device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some(&step.label),
                    layout: &layout,
                    entries: &entries,
                }));
                di += 1;
            }
            bind_groups.push(groups);
        }
        ctx.queue.write_buffer(&params, 0, &blob);
        let out_bytes = plan.graph.tensor(plan.graph.output).bytes() as u64;
        let readback = readback_buffer(device, "logits readback", out_bytes);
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
        Ok(Prepared { plan, buffers, bind_groups, readback, timestamps, _params: params })
    })?
}
