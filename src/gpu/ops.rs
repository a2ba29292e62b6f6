//! Single kernels on host arrays: one graph op, planned and run exactly as in the model's plan
//! (a one-node graph on a [`GpuSession`], the executor whole-model runs use), or the bilinear
//! flow warp. For tests and small jobs, not for the forward pass.

use super::device::GpuContext;
use super::execute::{storage_buffer, GpuModel, GpuOptions, GpuSession};
use super::kernels::Kernel;
use super::plan::{grid_1d, Plan, PlanLimits};
use crate::cpu::PreparedWeights;
use crate::error::{Error, Result};
use crate::exec::{Capture, ExecSession};
use crate::model::{Graph, Op};
use crate::tensors::Array;
use std::sync::Arc;

pub struct GpuOps {
    model: GpuModel,
    session: GpuSession,
    /// Which GEMM variant ops are planned with (default: the adapter's, see `device`).
    pub direct_gemm: bool,
}

impl GpuOps {
    /// A device on the best adapter (a software one when there is no hardware one).
    pub fn new() -> Result<GpuOps> {
        let model = GpuModel::new(&PreparedWeights::default(), None, &GpuOptions::default())?;
        let session = GpuSession::new(model.shared.clone());
        let direct_gemm = session.limits.direct_gemm;
        Ok(GpuOps { model, session, direct_gemm })
    }

    /// The device context (limits, adapter).
    pub fn ctx(&self) -> &GpuContext {
        &self.model.shared.ctx
    }

    pub fn describe(&self) -> String {
        self.ctx().describe()
    }

    fn limits(&self) -> PlanLimits {
        PlanLimits { direct_gemm: self.direct_gemm, ..self.model.shared.limits }
    }

    /// Evaluate one op exactly as the plan would (inputs in the node's input order).
    pub fn eval_op(&mut self, op: &Op, inputs: &[&Array], out_shape: &[usize]) -> Result<Array> {
        self.eval_op_with_limits(op, inputs, out_shape, self.limits())
    }

    /// Like [`Self::eval_op`] with a smaller binding limit, to exercise split dispatches.
    pub fn eval_op_with_limits(&mut self, op: &Op, inputs: &[&Array], out_shape: &[usize], limits: PlanLimits) -> Result<Array> {
        let graph = Arc::new(single_op_graph(op, inputs, out_shape));
        self.session.limits = limits;
        let out = self.session.run(&graph, inputs, Capture::None, false);
        self.session.limits = self.model.shared.limits;
        Ok(out?.output)
    }

    /// Number of dispatches the plan makes for one op (to check that splitting happened).
    pub fn dispatches_for(op: &Op, inputs: &[&Array], out_shape: &[usize], limits: PlanLimits) -> Result<usize> {
        let graph = Arc::new(single_op_graph(op, inputs, out_shape));
        Ok(Plan::from_graph(graph, limits, false, &[])?.dispatch_count())
    }

    /// Bilinear flow warp: `warped[l,r,c,:] = bilinear(origin[l], x = c + dx[l,r,c], y = r + dy[l,r,c])`,
    /// zero outside, integer pixel centres; origin `[L,H,W,C]`, flow `[L,H,W,2]`.
    pub fn flow_warp(&mut self, origin: &Array, flow: &Array) -> Result<Array> {
        let s = &origin.shape;
        if s.len() != 4 || flow.shape.len() != 4 || flow.shape[..3] != s[..3] || flow.shape[3] != 2 {
            return Err(Error::tensor("flow", format!("shape {:?} does not fit origin {:?} (want [L,H,W,2])", flow.shape, s)));
        }
        let n = origin.len();
        let ctx = &self.model.shared.ctx;
        let device = &ctx.device;
        let y = storage_buffer(device, "warped", 4 * n as u64, wgpu::BufferUsages::empty());
        let a = storage_buffer(device, "origin", 4 * n as u64, wgpu::BufferUsages::empty());
        let b = storage_buffer(device, "flow", 4 * flow.len() as u64, wgpu::BufferUsages::empty());
        ctx.queue.write_buffer(&a, 0, bytemuck::cast_slice(&origin.data));
        ctx.queue.write_buffer(&b, 0, bytemuck::cast_slice(&flow.data));
        let mut params = [0u32; 16];
        params[..4].copy_from_slice(&[n as u32, s[1] as u32, s[2] as u32, s[3] as u32]);
        let pbuf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: 64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        ctx.queue.write_buffer(&pbuf, 0, bytemuck::cast_slice(&params));
        let pipeline = self.model.shared.pipeline(Kernel::FlowWarp);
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
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bg, &[]);
            let [x, yy, z] = grid_1d(n);
            pass.dispatch_workgroups(x, yy, z);
        }
        enc.copy_buffer_to_buffer(&y, 0, &read, 0, 4 * n as u64);
        ctx.scoped("flow warp", || ctx.queue.submit([enc.finish()]))?;
        Ok(Array::new(s, ctx.read_f32(&read, 4 * n as u64)?))
    }
}

fn single_op_graph(op: &Op, inputs: &[&Array], out_shape: &[usize]) -> Graph {
    let shapes: Vec<&[usize]> = inputs.iter().map(|a| &a.shape[..]).collect();
    Graph::single_op(op, &shapes, out_shape)
}
