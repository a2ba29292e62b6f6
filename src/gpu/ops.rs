//! Single kernels on host arrays: one graph op (planned exactly as in the model's plan) or the
//! bilinear flow warp. Buffers are created per call, so this is for tests and small jobs, not
//! for the forward pass.

use super::device::{choose_adapter, GpuContext, Needs};
use super::execute::{prepare, storage_buffer, DeviceWeights};
use super::kernels::{Kernel, PipelineCache};
use super::plan::{grid_1d, Plan, PlanLimits};
use crate::config::Preset;
use crate::error::{Error, Result};
use crate::model::{Graph, Node, Op, TensorDef, TensorKind};
use crate::tensors::Array;
use std::collections::HashMap;

pub struct GpuOps {
    pub ctx: GpuContext,
    /// Which GEMM variant ops are planned with (default: the adapter's, see `device`).
    pub direct_gemm: bool,
    pipelines: PipelineCache,
    dummy: wgpu::Buffer,
}

impl GpuOps {
    /// A device on the best adapter (a software one when there is no hardware one).
    pub fn new() -> Result<GpuOps> {
        let choice = choose_adapter(false)?;
        let al = choice.adapter.limits();
        let needs = Needs {
            max_binding: al.max_storage_buffer_binding_size.min(1 << 30),
            binding_tensor: String::new(),
            max_buffer: al.max_buffer_size.min(1 << 31),
            buffer_tensor: String::new(),
            storage_buffers_per_stage: 6,
            workgroup_storage: 16384,
        };
        let ctx = GpuContext::new(choice, &needs)?;
        let dummy = storage_buffer(&ctx.device, "dummy", 16, wgpu::BufferUsages::empty());
        let direct_gemm = super::device::prefer_direct_gemm(&ctx.info);
        Ok(GpuOps { ctx, direct_gemm, pipelines: PipelineCache::new(), dummy })
    }

    pub fn describe(&self) -> String {
        self.ctx.describe()
    }

    fn limits(&self) -> PlanLimits {
        PlanLimits {
            max_binding: self.ctx.limits.max_storage_buffer_binding_size,
            offset_align: self.ctx.limits.min_storage_buffer_offset_alignment as u64,
            direct_gemm: self.direct_gemm,
        }
    }

    /// Evaluate one op exactly as the plan would (inputs in the node's input order).
    pub fn eval_op(&mut self, op: &Op, inputs: &[&Array], out_shape: &[usize]) -> Result<Array> {
        self.eval_op_with_limits(op, inputs, out_shape, self.limits())
    }

    /// Like [`Self::eval_op`] with a smaller binding limit, to exercise split dispatches.
    pub fn eval_op_with_limits(&mut self, op: &Op, inputs: &[&Array], out_shape: &[usize], limits: PlanLimits) -> Result<Array> {
        let out = inputs.len();
        let graph = single_op_graph(op, inputs, out_shape);
        let plan = Plan::from_graph(graph, limits, false)?;
        let weights = DeviceWeights { buffers: HashMap::new() };
        let p = prepare(&self.ctx, &mut self.pipelines, &weights, &self.dummy, plan)?;
        for (i, a) in inputs.iter().enumerate() {
            self.ctx.queue.write_buffer(&p.buffers[p.plan.buffer_of[i]], 0, bytemuck::cast_slice(&a.data));
        }
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for (step, groups) in p.plan.steps.iter().zip(&p.bind_groups) {
                for (d, bg) in step.dispatches.iter().zip(groups) {
                    pass.set_pipeline(self.pipelines.get(d.kernel));
                    pass.set_bind_group(0, bg, &[]);
                    pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
                }
            }
        }
        let bytes = 4 * out_shape.iter().product::<usize>() as u64;
        enc.copy_buffer_to_buffer(&p.buffers[p.plan.buffer_of[out]], 0, &p.readback, 0, bytes);
        self.ctx.scoped("running one op", || self.ctx.queue.submit([enc.finish()]))?;
        Ok(Array::new(out_shape, self.ctx.read_f32(&p.readback, bytes)?))
    }

    /// Number of dispatches the plan makes for one op (to check that splitting happened).
    pub fn dispatches_for(op: &Op, inputs: &[&Array], out_shape: &[usize], limits: PlanLimits) -> Result<usize> {
        let graph = single_op_graph(op, inputs, out_shape);
        Ok(Plan::from_graph(graph, limits, false)?.dispatch_count())
    }

    /// Bilinear flow warp: `warped[l,r,c,:] = bilinear(origin[l], x = c + dx[l,r,c], y = r + dy[l,r,c])`,
    /// zero outside, integer pixel centres; origin `[L,H,W,C]`, flow `[L,H,W,2]`.
    pub fn flow_warp(&mut self, origin: &Array, flow: &Array) -> Result<Array> {
        let s = &origin.shape;
        if s.len() != 4 || flow.shape.len() != 4 || flow.shape[..3] != s[..3] || flow.shape[3] != 2 {
            return Err(Error::tensor("flow", format!("shape {:?} does not fit origin {:?} (want [L,H,W,2])", flow.shape, s)));
        }
        let n = origin.len();
        let device = &self.ctx.device;
        let y = storage_buffer(device, "warped", 4 * n as u64, wgpu::BufferUsages::empty());
        let a = storage_buffer(device, "origin", 4 * n as u64, wgpu::BufferUsages::empty());
        let b = storage_buffer(device, "flow", 4 * flow.len() as u64, wgpu::BufferUsages::empty());
        self.ctx.queue.write_buffer(&a, 0, bytemuck::cast_slice(&origin.data));
        self.ctx.queue.write_buffer(&b, 0, bytemuck::cast_slice(&flow.data));
        let mut params = [0u32; 16];
        params[..4].copy_from_slice(&[n as u32, s[1] as u32, s[2] as u32, s[3] as u32]);
        let pbuf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: 64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.ctx.queue.write_buffer(&pbuf, 0, bytemuck::cast_slice(&params));
        let pipeline = self.pipelines.get_or_create(device, Kernel::FlowWarp);
        let layout = pipeline.get_bind_group_layout(0);
        let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("flow_warp"),
            layout: &layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: pbuf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: y.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 2, resource: a.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 3, resource: b.as_entire_binding() },
            ],
        });
        let read = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("warped readback"),
            size: (4 * n as u64).max(16),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(self.pipelines.get(Kernel::FlowWarp));
            pass.set_bind_group(0, &bg, &[]);
            let [x, yy, z] = grid_1d(n);
            pass.dispatch_workgroups(x, yy, z);
        }
        enc.copy_buffer_to_buffer(&y, 0, &read, 0, 4 * n as u64);
        self.ctx.scoped("flow warp", || self.ctx.queue.submit([enc.finish()]))?;
        Ok(Array::new(s, self.ctx.read_f32(&read, 4 * n as u64)?))
    }
}

/// A graph of one node computing `op` on inputs `in0..` (all graph inputs), output `out`.
fn single_op_graph(op: &Op, inputs: &[&Array], out_shape: &[usize]) -> Graph {
    let mut tensors: Vec<TensorDef> = inputs
        .iter()
        .enumerate()
        .map(|(i, a)| TensorDef { name: format!("in{i}"), shape: a.shape.clone(), kind: TensorKind::Input, inter: None })
        .collect();
    tensors.push(TensorDef { name: "out".into(), shape: out_shape.to_vec(), kind: TensorKind::Activation, inter: None });
    let out = inputs.len();
    Graph {
        preset: Preset::Paper,
        batch: 1,
        inputs: (0..inputs.len()).map(|i| (format!("in{i}"), i)).collect(),
        nodes: vec![Node {
            section: "op",
            label: op.family().to_string(),
            op: op.clone(),
            inputs: (0..out).collect(),
            output: out,
        }],
        tensors,
        output: out,
    }
}
