//! Single kernels on host arrays: one graph op, planned and run exactly as in the model's plan
//! (a one-node graph on a [`GpuSession`], the executor whole-model runs use), or the bilinear
//! flow warp. For tests and small jobs, not for the forward pass.

use super::execute::{storage_buffer, GpuModel, GpuOptions, GpuSession};
use super::kernels::{Dtype, Kernel};
use super::lower::elementwise::FlowWarpParams;
use super::lower::grid_1d;
use super::plan::{Plan, PlanOptions};
use crate::error::{Error, Result};
use crate::exec::{Capture, ExecSession};
use crate::model::Graph;
use crate::tensors::Array;
use crate::weights::PreparedWeights;
use std::sync::Arc;

pub struct GpuOps {
    model: GpuModel,
    session: GpuSession,
    /// How ops are planned (default: the adapter's limits and GEMM variant, see `device`);
    /// change it to run another variant.
    pub plan: PlanOptions,
}

impl GpuOps {
    /// A device with `opts` (adapter, precision).
    pub(crate) fn with_options(opts: &GpuOptions) -> Result<GpuOps> {
        let model = GpuModel::new(&PreparedWeights::default(), None, opts)?;
        let session = GpuSession::new(model.shared.clone());
        let plan = session.plan;
        Ok(GpuOps { model, session, plan })
    }

    /// The adapter's own planning options.
    pub fn default_plan(&self) -> PlanOptions {
        self.model.shared.plan
    }

    /// Run a small graph (its inputs fed in order) with [`Self::plan`]'s options.
    pub fn eval_graph(&mut self, graph: &Arc<Graph>, inputs: &[&Array]) -> Result<Array> {
        self.session.plan = self.plan;
        Ok(self.session.run(graph, inputs, Capture::None, false)?.output)
    }

    /// Number of dispatches the plan makes for one graph (to check that splitting happened).
    pub fn dispatches_for(graph: &Arc<Graph>, opts: PlanOptions) -> Result<usize> {
        Ok(Plan::from_graph(graph.clone(), opts, &[], None)?.dispatch_count())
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
        let params = FlowWarpParams { n: n as u32, h: s[1] as u32, w: s[2] as u32, c: s[3] as u32 };
        let pbuf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        ctx.queue.write_buffer(&pbuf, 0, bytemuck::bytes_of(&params));
        let pipeline = self.model.shared.pipeline(Kernel::FlowWarp, Dtype::F32);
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
