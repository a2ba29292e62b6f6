//! The WGSL kernels: the [`ShaderFile`]s (`shaders/*.wgsl`, embedded, one per operator family
//! and variant), the [`Kernel`] table that names every entry point with its file and inputs,
//! the parameter block of every kernel as one Rust definition ([`kernel_params!`]: a
//! `bytemuck::Pod` struct and the WGSL struct it is mirrored by, generated from the same field
//! list), the activation codes (Rust and WGSL from one list) and the pipeline cache.
//!
//! A module is assembled per (shader file, [`Dtype`]): `enable f16;` where needed, the storage
//! aliases `st` / `st4` (`f32` or `f16`: kernels load `f32(X[i])` and store `st(v)`, so every
//! computation is in f32 and only storage changes), the parameter structs of the file's
//! kernels, the activation codes ([`ACT_WGSL`]), `shaders/common.wgsl`, the GEMM prelude for
//! the matmul files, then the file itself. Binding layout, shared by every kernel: 0 the
//! kernel's uniform parameter block, 1 the output (read-write), 2.. the inputs in order. Tile
//! sizes are WGSL `override` constants fed from [`GEMM_TILE`] when a pipeline is created.

use std::collections::HashMap;

pub const COMMON: &str = include_str!("../../shaders/common.wgsl");
/// The GEMM kernels' shared bindings, parameters view helpers and epilogue (matmul families).
pub const GEMM_COMMON: &str = include_str!("../../shaders/gemm_common.wgsl");

/// Storage precision of a plan's tensors (computation is always f32).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Dtype {
    #[default]
    F32,
    F16,
}

impl Dtype {
    /// Bytes per stored element.
    pub fn bytes(self) -> u64 {
        match self {
            Dtype::F32 => 4,
            Dtype::F16 => 2,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Dtype::F32 => "f32",
            Dtype::F16 => "f16",
        }
    }
}

impl From<crate::options::Precision> for Dtype {
    /// The storage precision an option asks for.
    fn from(p: crate::options::Precision) -> Dtype {
        match p {
            crate::options::Precision::F32 => Dtype::F32,
            crate::options::Precision::F16 => Dtype::F16,
        }
    }
}

/// A kernel's parameter block: a `Pod` struct of 4-byte scalars whose WGSL mirror is generated
/// from the same definition (see [`kernel_params!`]).
pub trait KernelParams: bytemuck::Pod {
    /// The WGSL `struct` declaration with the same fields in the same order.
    const WGSL: &'static str;
}

/// Define a kernel parameter struct once: the Rust `#[repr(C)]` `Pod` struct and its WGSL
/// declaration (`KernelParams::WGSL`) come from the same field list, so they cannot drift.
/// Fields are `u32`, `i32` or `f32`. The second form defines several structs and a constant
/// listing their WGSL declarations (a shader file whose kernels each have their own struct).
macro_rules! kernel_params {
    ($(#[$lm:meta])* pub const $list:ident; $($(#[$m:meta])* pub struct $name:ident { $($(#[$fm:meta])* pub $f:ident : $t:ident),* $(,)? })+) => {
        $($crate::gpu::kernels::kernel_params! { $(#[$m])* pub struct $name { $($(#[$fm])* pub $f: $t),* } })+
        $(#[$lm])*
        pub const $list: &[&str] = &[$(<$name as $crate::gpu::kernels::KernelParams>::WGSL),+];
    };
    ($(#[$m:meta])* pub struct $name:ident { $($(#[$fm:meta])* pub $f:ident : $t:ident),* $(,)? }) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name { $($(#[$fm])* pub $f: $t),* }
        impl $crate::gpu::kernels::KernelParams for $name {
            const WGSL: &'static str =
                concat!("struct ", stringify!($name), " {\n", $("    ", stringify!($f), ": ", stringify!($t), ",\n",)* "}\n");
        }
    };
}
pub(crate) use kernel_params;

/// The workgroup tile of the tiled and register-only GEMM kernels (output rows x columns per
/// workgroup, K depth per step): the one place these numbers live. Each pipeline gets them as
/// the WGSL overrides `BM`, `BN`, `BK`; the planner sizes its workgroup grids with them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct GemmTile {
    pub bm: u32,
    pub bn: u32,
    pub bk: u32,
}

pub const GEMM_TILE: GemmTile = GemmTile { bm: 64, bn: 64, bk: 16 };

/// A scalar type of a cooperative-matrix configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CoopScalar {
    F16,
    F32,
    Other,
}

/// One cooperative-matrix configuration an adapter reports (`M x N x K`, operand and
/// accumulator types), as a plain value so that the selection can be tested without one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CoopCaps {
    pub m: u32,
    pub n: u32,
    pub k: u32,
    pub ab: CoopScalar,
    pub acc: CoopScalar,
}

impl From<&wgpu::CooperativeMatrixProperties> for CoopCaps {
    fn from(p: &wgpu::CooperativeMatrixProperties) -> Self {
        let s = |t: wgpu::CooperativeScalarType| match t {
            wgpu::CooperativeScalarType::F16 => CoopScalar::F16,
            wgpu::CooperativeScalarType::F32 => CoopScalar::F32,
            _ => CoopScalar::Other,
        };
        CoopCaps { m: p.m_size, n: p.n_size, k: p.k_size, ab: s(p.ab_type), acc: s(p.cr_type) }
    }
}

/// The cooperative-matrix GEMM's configuration: square fragments of side `size`, operands in
/// `ab`, f32 accumulators, one subgroup of `subgroup` invocations per workgroup computing a
/// `2 size x 2 size` output tile.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CoopConfig {
    pub size: u32,
    pub ab: Dtype,
    pub subgroup: u32,
}

impl CoopConfig {
    /// The configuration assumed where no adapter reports one (a plan summary without a device,
    /// shader validation): 16x16 f16 fragments on subgroups of 32.
    pub const DEFAULT: CoopConfig = CoopConfig { size: 16, ab: Dtype::F16, subgroup: 32 };

    /// Output rows and columns per workgroup.
    pub fn tile(self) -> u32 {
        2 * self.size
    }
    fn header(self) -> String {
        let (s, ab) = (self.size, self.ab.name());
        format!(
            "const FM: u32 = {s}u;\nalias ab = {ab};\nalias frag_a = coop_mat{s}x{s}<{ab}, A>;\n\
             alias frag_b = coop_mat{s}x{s}<{ab}, B>;\nalias frag_c = coop_mat{s}x{s}<f32, C>;\n"
        )
    }
}

/// The configuration the cooperative-matrix GEMM uses on an adapter reporting `caps`, for
/// storage precision `dtype` and a fixed subgroup size `subgroup` (0: unknown or varying):
/// square 16 or 8 fragments with f32 accumulation; f32 operands for f32 storage (the exact
/// mode never rounds to f16), f16 operands for f16 storage; the largest fragment first.
pub fn choose_coop(caps: &[CoopCaps], dtype: Dtype, subgroup: u32) -> Option<CoopConfig> {
    if subgroup == 0 {
        return None;
    }
    let want = match dtype {
        Dtype::F32 => CoopScalar::F32,
        Dtype::F16 => CoopScalar::F16,
    };
    [16, 8]
        .into_iter()
        .find(|&s| caps.iter().any(|c| c.m == s && c.n == s && c.k == s && c.ab == want && c.acc == CoopScalar::F32))
        .map(|size| CoopConfig { size, ab: dtype, subgroup })
}

/// Define the shader files once: the enum, its `ALL` list and each file's name and source, from
/// one row per file, so a file added here is in every list (the naga test validates `ALL`).
macro_rules! shader_files {
    ($($(#[$m:meta])* $v:ident => $file:literal, $body:expr;)+) => {
        /// The shader files: one WGSL module per file (some files appended to another's source).
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum ShaderFile {
            $($(#[$m])* $v,)+
        }
        impl ShaderFile {
            #[cfg(test)]
            pub const ALL: &'static [ShaderFile] = &[$(ShaderFile::$v),+];
            pub fn file(self) -> &'static str {
                match self {
                    $(ShaderFile::$v => $file,)+
                }
            }
            pub fn body(self) -> &'static str {
                match self {
                    $(ShaderFile::$v => $body,)+
                }
            }
        }
    };
}

shader_files! {
    Matmul => "matmul.wgsl", include_str!("../../shaders/matmul.wgsl");
    MatmulVec4 => "matmul_vec4.wgsl", include_str!("../../shaders/matmul_vec4.wgsl");
    /// The GEMM on cooperative matrices (`matmul_coop.wgsl`).
    MatmulCoop => "matmul_coop.wgsl", include_str!("../../shaders/matmul_coop.wgsl");
    LayerNorm => "layer_norm.wgsl", include_str!("../../shaders/layer_norm.wgsl");
    /// `layer_norm.wgsl` with the subgroup reduction of `layer_norm_subgroup.wgsl`.
    LayerNormSubgroup => "layer_norm_subgroup.wgsl", concat!(
        include_str!("../../shaders/layer_norm.wgsl"),
        "\n",
        include_str!("../../shaders/layer_norm_subgroup.wgsl")
    );
    Elementwise => "elementwise.wgsl", include_str!("../../shaders/elementwise.wgsl");
    WindowAttention => "window_attention.wgsl", include_str!("../../shaders/window_attention.wgsl");
    Attention => "attention.wgsl", include_str!("../../shaders/attention.wgsl");
    DeformAttention => "deform_attention.wgsl", include_str!("../../shaders/deform_attention.wgsl");
    /// An attention file with its subgroup entry point (`softmax_subgroup.wgsl` and the
    /// family's `*_subgroup.wgsl` appended).
    WindowAttentionSubgroup => "window_attention_subgroup.wgsl", concat!(
        include_str!("../../shaders/window_attention.wgsl"),
        "\n",
        include_str!("../../shaders/softmax_subgroup.wgsl"),
        "\n",
        include_str!("../../shaders/window_attention_subgroup.wgsl")
    );
    AttentionSubgroup => "attention_subgroup.wgsl", concat!(
        include_str!("../../shaders/attention.wgsl"),
        "\n",
        include_str!("../../shaders/softmax_subgroup.wgsl"),
        "\n",
        include_str!("../../shaders/attention_subgroup.wgsl")
    );
    DeformAttentionSubgroup => "deform_attention_subgroup.wgsl", concat!(
        include_str!("../../shaders/deform_attention.wgsl"),
        "\n",
        include_str!("../../shaders/softmax_subgroup.wgsl"),
        "\n",
        include_str!("../../shaders/deform_attention_subgroup.wgsl")
    );
    Conv => "conv.wgsl", include_str!("../../shaders/conv.wgsl");
    Sample => "sample.wgsl", include_str!("../../shaders/sample.wgsl");
}

impl ShaderFile {
    /// The parameter structs the file's kernels use (WGSL declarations).
    fn params(self) -> Vec<&'static str> {
        use super::lower::*;
        match self {
            ShaderFile::Matmul | ShaderFile::MatmulVec4 | ShaderFile::MatmulCoop => vec![gemm::GemmParams::WGSL],
            ShaderFile::LayerNorm | ShaderFile::LayerNormSubgroup => vec![norm::LayerNormParams::WGSL],
            ShaderFile::Elementwise => elementwise::PARAMS.to_vec(),
            ShaderFile::WindowAttention | ShaderFile::WindowAttentionSubgroup => {
                vec![window_attention::WindowAttentionParams::WGSL]
            }
            ShaderFile::Attention | ShaderFile::AttentionSubgroup => vec![attention::AttentionParams::WGSL],
            ShaderFile::DeformAttention | ShaderFile::DeformAttentionSubgroup => vec![deform::DeformAttentionParams::WGSL],
            ShaderFile::Conv => vec![conv::Conv3x3Params::WGSL],
            ShaderFile::Sample => vec![elementwise::FlowWarpParams::WGSL],
        }
    }
    /// The complete WGSL source for storage precision `dtype` (the cooperative-matrix file
    /// also needs its configuration: see [`Self::source_with`]).
    #[cfg(test)]
    pub fn source(self, dtype: Dtype) -> String {
        self.source_with(dtype, None)
    }

    /// The complete WGSL source for storage precision `dtype` and, for
    /// [`ShaderFile::MatmulCoop`], the cooperative-matrix configuration (default: [`CoopConfig::DEFAULT`]).
    pub fn source_with(self, dtype: Dtype, coop: Option<CoopConfig>) -> String {
        let coop = (self == ShaderFile::MatmulCoop).then(|| coop.unwrap_or(CoopConfig::DEFAULT));
        let mut enables = String::new();
        if dtype == Dtype::F16 || coop.is_some_and(|c| c.ab == Dtype::F16) {
            enables.push_str("enable f16;\n");
        }
        if coop.is_some() {
            enables.push_str("enable wgpu_cooperative_matrix;\n");
        }
        let aliases = match dtype {
            Dtype::F32 => "alias st = f32;\nalias st4 = vec4<f32>;\n",
            Dtype::F16 => "alias st = f16;\nalias st4 = vec4<f16>;\n",
        };
        let params = self.params().concat();
        let gemm = match self {
            ShaderFile::Matmul | ShaderFile::MatmulVec4 | ShaderFile::MatmulCoop => GEMM_COMMON,
            _ => "",
        };
        let coop = coop.map(|c| c.header()).unwrap_or_default();
        format!("{enables}{aliases}{coop}\n{params}\n{ACT_WGSL}{COMMON}\n{gemm}\n{}", self.body())
    }
    /// The values of the `override` constants of this file's pipelines.
    pub fn constants(self, coop: Option<CoopConfig>) -> Vec<(&'static str, f64)> {
        match self {
            ShaderFile::MatmulCoop => vec![("CSG", coop.map_or(32, |c| c.subgroup) as f64)],
            ShaderFile::Matmul | ShaderFile::MatmulVec4 => {
                vec![("BM", GEMM_TILE.bm as f64), ("BN", GEMM_TILE.bn as f64), ("BK", GEMM_TILE.bk as f64)]
            }
            _ => vec![],
        }
    }
}

/// Define the compute entry points once: the enum, its `ALL` list and each kernel's shader
/// file, WGSL entry point and input count, from one row per kernel.
macro_rules! kernels {
    ($($(#[$m:meta])* $v:ident => $file:ident, $entry:literal, $inputs:literal;)+) => {
        /// One compute entry point.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Kernel {
            $($(#[$m])* $v,)+
        }
        impl Kernel {
            #[cfg(test)]
            pub const ALL: &'static [Kernel] = &[$(Kernel::$v),+];
            /// The shader file whose module holds the entry point.
            pub fn shader_file(self) -> ShaderFile {
                match self {
                    $(Kernel::$v => ShaderFile::$file,)+
                }
            }
            /// The WGSL entry point.
            pub fn entry(self) -> &'static str {
                match self {
                    $(Kernel::$v => $entry,)+
                }
            }
            /// How many tensors the entry point reads (bindings 2 .. 2+inputs).
            pub fn inputs(self) -> usize {
                match self {
                    $(Kernel::$v => $inputs,)+
                }
            }
        }
    };
}

kernels! {
    /// Implicit GEMM with workgroup-memory tiles (GPUs).
    Gemm => Matmul, "gemm", 4;
    /// The tiled GEMM with vec4 loads (channels multiples of 4).
    GemmVec4 => MatmulVec4, "gemm_vec4", 4;
    /// The same product from registers only (software adapters).
    GemmDirect => Matmul, "gemm_direct", 4;
    /// The same product on cooperative matrices (tensor cores).
    GemmCoop => MatmulCoop, "gemm_coop", 4;
    LayerNorm => LayerNorm, "layer_norm", 4;
    /// LayerNorm with subgroup reductions (adapters with subgroups).
    LayerNormSubgroup => LayerNormSubgroup, "layer_norm_sg", 4;
    Add => Elementwise, "add", 2;
    Window => Elementwise, "window", 1;
    Slice => Elementwise, "slice", 1;
    ConcatPart => Elementwise, "concat_part", 1;
    Repeat => Elementwise, "repeat", 1;
    StepMask => Elementwise, "step_mask", 1;
    AnyValid => Elementwise, "any_valid", 1;
    MaskRows => Elementwise, "mask_rows", 2;
    MaxPool => Elementwise, "max_pool", 1;
    Patchify => Elementwise, "patchify", 1;
    MergeGather => Elementwise, "merge_gather", 1;
    AddRefGrid => Elementwise, "add_ref_grid", 1;
    Logits => Elementwise, "logits", 2;
    GroupProject => Elementwise, "group_project", 2;
    WindowAttention => WindowAttention, "window_attention", 2;
    Attention => Attention, "attention", 5;
    DeformAttention => DeformAttention, "deform_attention", 5;
    /// The attention kernels with one subgroup per query (adapters with subgroups).
    WindowAttentionSubgroup => WindowAttentionSubgroup, "window_attention_sg", 2;
    AttentionSubgroup => AttentionSubgroup, "attention_sg", 5;
    DeformAttentionSubgroup => DeformAttentionSubgroup, "deform_attention_sg", 5;
    Conv3x3 => Conv, "conv3x3", 3;
    FlowWarp => Sample, "flow_warp", 2;
}

/// Define the fused activations' codes once: the Rust constants the lowerings put in parameter
/// blocks and the WGSL constants of the same names ([`ACT_WGSL`], put before `common.wgsl` in
/// every module) that `act()` switches on.
macro_rules! act_codes {
    ($($name:ident = $code:literal),+ $(,)?) => {
        $(pub const $name: u32 = $code;)+
        /// The WGSL declarations of the activation codes.
        pub const ACT_WGSL: &str = concat!($("const ", stringify!($name), ": u32 = ", stringify!($code), "u;\n",)+);
    };
}

act_codes! { ACT_NONE = 0, ACT_GELU = 1, ACT_ELU = 2, ACT_TANH = 3 }

/// The activation code and scale of `a` for `common.wgsl`'s `act()`.
pub fn act_code(a: crate::model::Act) -> (u32, f32) {
    use crate::model::Act;
    match a {
        Act::None => (ACT_NONE, 1.0),
        Act::Gelu => (ACT_GELU, 1.0),
        Act::Elu => (ACT_ELU, 1.0),
        Act::Tanh(s) => (ACT_TANH, s),
    }
}

/// A compiled pipeline's identity: the entry point and the storage precision.
pub type PipelineKey = (Kernel, Dtype);

/// Compiled pipelines, created once per model (one per kernel and precision used).
pub struct PipelineCache {
    modules: HashMap<(ShaderFile, Dtype), wgpu::ShaderModule>,
    pipelines: HashMap<PipelineKey, wgpu::ComputePipeline>,
    /// The device's cooperative-matrix configuration (for `gemm_coop`).
    pub coop: Option<CoopConfig>,
    /// Compile with wgpu's injected runtime checks (see [`shader_runtime_checks`]).
    pub shader_checks: bool,
}

/// The runtime checks wgpu adds to our shaders: all of them with `checked`, none without.
///
/// Checked, naga clamps every dynamic index into a private or workgroup array (the GEMM's
/// accumulator blocks and tiles, indexed in every step of the inner loops) and gives every loop a
/// hidden 64-bit iteration counter; on lavapipe that costs a paper pass about half its time,
/// and on GPUs it sits in the same inner loops. Unchecked is sound for these kernels because
/// they are this crate's own: every loop runs to a bound taken from its parameter block, the
/// private and workgroup arrays are indexed by loop counters below their constant sizes, and
/// each storage binding is its tensor's own byte range (validated by wgpu against its buffer).
/// On Vulkan the driver's robust buffer access, which wgpu enables, still keeps every storage
/// access inside its binding. `tests/gpu_kernels.rs` runs the op cases both ways.
pub fn shader_runtime_checks(checked: bool) -> wgpu::ShaderRuntimeChecks {
    if checked {
        wgpu::ShaderRuntimeChecks::checked()
    } else {
        wgpu::ShaderRuntimeChecks::unchecked()
    }
}

impl PipelineCache {
    pub fn new(shader_checks: bool) -> Self {
        PipelineCache { modules: HashMap::new(), pipelines: HashMap::new(), coop: None, shader_checks }
    }

    pub fn get_or_create(&mut self, device: &wgpu::Device, key: PipelineKey) -> &wgpu::ComputePipeline {
        let (k, dtype) = key;
        if !self.pipelines.contains_key(&key) {
            let file = k.shader_file();
            let (coop, checks) = (self.coop, shader_runtime_checks(self.shader_checks));
            let module = self.modules.entry((file, dtype)).or_insert_with(|| {
                let desc = wgpu::ShaderModuleDescriptor {
                    label: Some(file.file()),
                    source: wgpu::ShaderSource::Wgsl(file.source_with(dtype, coop).into()),
                };
                // SAFETY: wgpu still validates the module; what `checks` may leave out is sound
                // for this crate's kernels (see `shader_runtime_checks`).
                unsafe { device.create_shader_module_trusted(desc, checks) }
            });
            let constants = file.constants(coop);
            let p = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(k.entry()),
                layout: None,
                module,
                entry_point: Some(k.entry()),
                compilation_options: wgpu::PipelineCompilationOptions { constants: &constants, ..Default::default() },
                cache: None,
            });
            self.pipelines.insert(key, p);
        }
        &self.pipelines[&key]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn validate(src: &str, what: &str) -> naga::Module {
        let module = naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{what}: {}", e.emit_to_string(src)));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{what}: {}", e.emit_to_string(src)));
        module
    }

    /// Every shader file validates with naga in both precisions, and every kernel's entry point
    /// exists in its file's module.
    #[test]
    fn shaders_validate_with_naga() {
        for dtype in [Dtype::F32, Dtype::F16] {
            for &f in ShaderFile::ALL {
                validate(&f.source(dtype), &format!("{} ({})", f.file(), dtype.name()));
            }
        }
        for &k in Kernel::ALL {
            let module = naga::front::wgsl::parse_str(&k.shader_file().source(Dtype::F32)).unwrap();
            assert!(module.entry_points.iter().any(|e| e.name == k.entry()), "{:?}: no entry point `{}`", k, k.entry());
        }
    }

    /// The cooperative-matrix GEMM validates and compiles to SPIR-V in every configuration the
    /// selection can choose (no adapter here has cooperative matrices: naga checks it).
    #[test]
    fn cooperative_matrix_gemm_validates_and_compiles_to_spirv() {
        for (dtype, size) in [(Dtype::F16, 16), (Dtype::F16, 8), (Dtype::F32, 16), (Dtype::F32, 8)] {
            let cfg = CoopConfig { size, ab: dtype, subgroup: 32 };
            let src = ShaderFile::MatmulCoop.source_with(dtype, Some(cfg));
            let what = format!("matmul_coop.wgsl ({} {size}x{size})", dtype.name());
            let module = validate(&src, &what);
            let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
                .validate(&module)
                .unwrap();
            let constants: naga::back::PipelineConstants = [("CSG".to_string(), 32.0)].into_iter().collect();
            let (module, info) = naga::back::pipeline_constants::process_overrides(&module, &info, None, &constants)
                .unwrap_or_else(|e| panic!("{what}: overrides: {e}"));
            let opts = naga::back::spv::Options::default();
            naga::back::spv::write_vec(&module, &info, &opts, None).unwrap_or_else(|e| panic!("{what}: SPIR-V: {e}"));
        }
    }

    /// The selection on faked capability lists.
    #[test]
    fn cooperative_matrix_selection() {
        let c = |m, ab, acc| CoopCaps { m, n: m, k: m, ab, acc };
        use CoopScalar::*;
        let nvidia = [c(16, F16, F16), c(16, F16, F32)];
        assert_eq!(choose_coop(&nvidia, Dtype::F16, 32), Some(CoopConfig { size: 16, ab: Dtype::F16, subgroup: 32 }));
        assert_eq!(choose_coop(&nvidia, Dtype::F32, 32), None, "f32 storage never rounds operands to f16");
        let apple = [c(8, F32, F32), c(8, F16, F32)];
        assert_eq!(choose_coop(&apple, Dtype::F32, 32), Some(CoopConfig { size: 8, ab: Dtype::F32, subgroup: 32 }));
        assert_eq!(choose_coop(&apple, Dtype::F16, 32).map(|c| c.size), Some(8));
        assert_eq!(choose_coop(&[c(16, F16, F16)], Dtype::F16, 32), None, "f16 accumulation is refused");
        assert_eq!(choose_coop(&[CoopCaps { m: 16, n: 8, k: 16, ab: F16, acc: F32 }], Dtype::F16, 32), None, "non-square");
        assert_eq!(choose_coop(&nvidia, Dtype::F16, 0), None, "a varying subgroup size");
        assert_eq!(choose_coop(&[], Dtype::F16, 32), None, "lavapipe: none");
    }

    /// The generated WGSL struct has the Rust struct's fields in order, 4 bytes each.
    #[test]
    fn params_structs_mirror_the_rust_ones() {
        let src = format!("{}\n@compute @workgroup_size(1) fn main() {{}}", super::super::lower::gemm::GemmParams::WGSL);
        let module = validate(&src, "GemmParams");
        let (_, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("GemmParams")).unwrap();
        match &ty.inner {
            naga::TypeInner::Struct { members, span } => {
                assert_eq!(*span as usize, std::mem::size_of::<super::super::lower::gemm::GemmParams>());
                assert_eq!(members[0].name.as_deref(), Some("m"));
            }
            other => panic!("not a struct: {other:?}"),
        }
    }
}
