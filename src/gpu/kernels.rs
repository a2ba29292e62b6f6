//! The WGSL kernels: one shader file per operator family (`shaders/*.wgsl`, embedded), each
//! prefixed with `shaders/common.wgsl`, and the [`Kernel`] table that names every entry point
//! with the number of tensors it reads. Binding layout, shared by every kernel: 0 the uniform
//! parameter block (16 u32), 1 the output (read-write), 2.. the inputs in order.

use std::collections::HashMap;

pub const COMMON: &str = include_str!("../../shaders/common.wgsl");
/// The GEMM kernels' shared output bindings, parameters and epilogue (matmul family).
pub const GEMM_COMMON: &str = include_str!("../../shaders/gemm_common.wgsl");

/// The shader files (operator families).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Family {
    Matmul,
    MatmulVec4,
    LayerNorm,
    Elementwise,
    WindowAttention,
    Attention,
    DeformAttention,
    Conv,
    Sample,
}

impl Family {
    pub const ALL: [Family; 9] = [
        Family::Matmul,
        Family::MatmulVec4,
        Family::LayerNorm,
        Family::Elementwise,
        Family::WindowAttention,
        Family::Attention,
        Family::DeformAttention,
        Family::Conv,
        Family::Sample,
    ];
    pub fn file(self) -> &'static str {
        match self {
            Family::Matmul => "matmul.wgsl",
            Family::MatmulVec4 => "matmul_vec4.wgsl",
            Family::LayerNorm => "layer_norm.wgsl",
            Family::Elementwise => "elementwise.wgsl",
            Family::WindowAttention => "window_attention.wgsl",
            Family::Attention => "attention.wgsl",
            Family::DeformAttention => "deform_attention.wgsl",
            Family::Conv => "conv.wgsl",
            Family::Sample => "sample.wgsl",
        }
    }
    fn body(self) -> &'static str {
        match self {
            Family::Matmul => include_str!("../../shaders/matmul.wgsl"),
            Family::MatmulVec4 => include_str!("../../shaders/matmul_vec4.wgsl"),
            Family::LayerNorm => include_str!("../../shaders/layer_norm.wgsl"),
            Family::Elementwise => include_str!("../../shaders/elementwise.wgsl"),
            Family::WindowAttention => include_str!("../../shaders/window_attention.wgsl"),
            Family::Attention => include_str!("../../shaders/attention.wgsl"),
            Family::DeformAttention => include_str!("../../shaders/deform_attention.wgsl"),
            Family::Conv => include_str!("../../shaders/conv.wgsl"),
            Family::Sample => include_str!("../../shaders/sample.wgsl"),
        }
    }
    /// The complete WGSL source: the common prelude, the GEMM prelude for the matmul family,
    /// then the family file.
    pub fn source(self) -> String {
        match self {
            Family::Matmul | Family::MatmulVec4 => format!("{COMMON}\n{GEMM_COMMON}\n{}", self.body()),
            _ => format!("{COMMON}\n{}", self.body()),
        }
    }
}

/// One compute entry point. The pipeline cache is keyed by this value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kernel {
    /// Implicit GEMM with workgroup-memory tiles (GPUs).
    Gemm,
    /// The tiled GEMM with vec4 loads (channels multiples of 4).
    GemmVec4,
    /// The same product from registers only (software adapters).
    GemmDirect,
    LayerNorm,
    Add,
    Window,
    Slice,
    ConcatPart,
    Repeat,
    StepMask,
    AnyValid,
    MaskRows,
    MaxPool,
    Patchify,
    MergeGather,
    AddRefGrid,
    Logits,
    GroupProject,
    WindowAttention,
    Attention,
    DeformAttention,
    Conv3x3,
    FlowWarp,
}

impl Kernel {
    pub const ALL: [Kernel; 23] = [
        Kernel::Gemm,
        Kernel::GemmVec4,
        Kernel::GemmDirect,
        Kernel::LayerNorm,
        Kernel::Add,
        Kernel::Window,
        Kernel::Slice,
        Kernel::ConcatPart,
        Kernel::Repeat,
        Kernel::StepMask,
        Kernel::AnyValid,
        Kernel::MaskRows,
        Kernel::MaxPool,
        Kernel::Patchify,
        Kernel::MergeGather,
        Kernel::AddRefGrid,
        Kernel::Logits,
        Kernel::GroupProject,
        Kernel::WindowAttention,
        Kernel::Attention,
        Kernel::DeformAttention,
        Kernel::Conv3x3,
        Kernel::FlowWarp,
    ];

    pub fn family(self) -> Family {
        use Kernel::*;
        match self {
            Gemm | GemmDirect => Family::Matmul,
            GemmVec4 => Family::MatmulVec4,
            LayerNorm => Family::LayerNorm,
            WindowAttention => Family::WindowAttention,
            Attention => Family::Attention,
            DeformAttention => Family::DeformAttention,
            Conv3x3 => Family::Conv,
            FlowWarp => Family::Sample,
            _ => Family::Elementwise,
        }
    }

    pub fn entry(self) -> &'static str {
        use Kernel::*;
        match self {
            Gemm => "gemm",
            GemmDirect => "gemm_direct",
            GemmVec4 => "gemm_vec4",
            LayerNorm => "layer_norm",
            Add => "add",
            Window => "window",
            Slice => "slice",
            ConcatPart => "concat_part",
            Repeat => "repeat",
            StepMask => "step_mask",
            AnyValid => "any_valid",
            MaskRows => "mask_rows",
            MaxPool => "max_pool",
            Patchify => "patchify",
            MergeGather => "merge_gather",
            AddRefGrid => "add_ref_grid",
            Logits => "logits",
            GroupProject => "group_project",
            WindowAttention => "window_attention",
            Attention => "attention",
            DeformAttention => "deform_attention",
            Conv3x3 => "conv3x3",
            FlowWarp => "flow_warp",
        }
    }

    /// How many tensors the entry point reads (bindings 2 .. 2+inputs).
    pub fn inputs(self) -> usize {
        use Kernel::*;
        match self {
            Gemm | GemmDirect | GemmVec4 => 4,
            LayerNorm => 3,
            Conv3x3 => 3,
            WindowAttention => 2,
            Attention => 5,
            DeformAttention => 5,
            Add | MaskRows | Logits | GroupProject | FlowWarp => 2,
            Window | Slice | ConcatPart | Repeat | StepMask | AnyValid | MaxPool | Patchify | MergeGather | AddRefGrid => 1,
        }
    }
}

/// Activation codes of `common.wgsl`'s `act()`: (code, scale).
pub fn act_code(a: crate::model::Act) -> (u32, f32) {
    use crate::model::Act;
    match a {
        Act::None => (0, 1.0),
        Act::Gelu => (1, 1.0),
        Act::Elu => (2, 1.0),
        Act::Tanh(s) => (3, s),
    }
}

/// Compiled pipelines, created once per plan (one per kernel the plan uses).
pub struct PipelineCache {
    modules: HashMap<Family, wgpu::ShaderModule>,
    pipelines: HashMap<Kernel, wgpu::ComputePipeline>,
}

impl PipelineCache {
    pub fn new() -> Self {
        PipelineCache { modules: HashMap::new(), pipelines: HashMap::new() }
    }

    pub fn get_or_create(&mut self, device: &wgpu::Device, k: Kernel) -> &wgpu::ComputePipeline {
        if !self.pipelines.contains_key(&k) {
            let family = k.family();
            let module = self.modules.entry(family).or_insert_with(|| {
                device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(family.file()),
                    source: wgpu::ShaderSource::Wgsl(family.source().into()),
                })
            });
            let p = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(k.entry()),
                layout: None,
                module,
                entry_point: Some(k.entry()),
                compilation_options: Default::default(),
                cache: None,
            });
            self.pipelines.insert(k, p);
        }
        &self.pipelines[&k]
    }

    pub fn get(&self, k: Kernel) -> &wgpu::ComputePipeline {
        &self.pipelines[&k]
    }

    pub fn len(&self) -> usize {
        self.pipelines.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pipelines.is_empty()
    }
}

impl Default for PipelineCache {
    fn default() -> Self {
        Self::new()
    }
}
