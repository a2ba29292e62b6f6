//! Options as values: how a [`crate::Model`] is loaded and how a run is done. The library reads
//! no environment variable; the command-line tool maps its flags and `WGPU_BACKEND`,
//! `WGPU_ADAPTER_NAME` and `STRAJNET_GPU_GEMM` onto these.

use crate::error::{Error, Result};
use std::str::FromStr;

/// The value of `all` whose `name` is `s`, else an error naming `what` and listing every name
/// (`unknown CPU batch mode `x` (expected per-scene or whole)`): parsing from the one list of
/// names the values print with, so that the two cannot disagree.
fn parse_named<T: Copy>(s: &str, what: &str, all: &[T], name: impl Fn(T) -> &'static str) -> Result<T> {
    if let Some(&v) = all.iter().find(|&&v| name(v) == s) {
        return Ok(v);
    }
    let names: Vec<&str> = all.iter().map(|&v| name(v)).collect();
    let expected = match names.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        _ => names.join(""),
    };
    Err(Error::Config(format!("unknown {what} `{s}` (expected {expected})")))
}

/// Which executor runs the model graph.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Backend {
    /// The CPU reference path.
    Cpu,
    /// The WGSL path on a wgpu adapter (a software adapter only when no hardware one exists).
    Gpu,
    /// A hardware GPU when there is one (or the adapter the [`AdapterOptions`] name), else the CPU;
    /// never a software adapter unless asked for.
    #[default]
    Auto,
}

impl FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            "auto" => Ok(Backend::Auto),
            o => Err(Error::Config(format!("unknown backend `{o}` (expected cpu, gpu or auto)"))),
        }
    }
}

/// Which GPU adapters may be used.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AdapterOptions {
    /// A comma-separated list of graphics APIs (`vulkan`, `metal`, `dx12`, `gl`), as wgpu's
    /// `WGPU_BACKEND` takes them; `None`: Vulkan, Metal and DX12. Naming the APIs also allows a
    /// software adapter under [`Backend::Auto`].
    pub backends: Option<String>,
    /// Keep only adapters whose name contains this (case-insensitive); naming one also allows a
    /// software adapter under [`Backend::Auto`].
    pub name: Option<String>,
}

/// The GPU matrix-product kernel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GemmVariant {
    /// Workgroup-tiled on hardware adapters, register-only on software ones.
    #[default]
    Auto,
    /// The workgroup-memory tiled kernel (with vec4 loads where the channels allow).
    Tiled,
    /// The register-only kernel (fastest on CPU-emulated adapters such as lavapipe).
    Direct,
}

impl FromStr for GemmVariant {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(GemmVariant::Auto),
            "tiled" => Ok(GemmVariant::Tiled),
            "direct" => Ok(GemmVariant::Direct),
            o => Err(Error::Config(format!("unknown GEMM variant `{o}` (expected auto, tiled or direct)"))),
        }
    }
}

/// Which kernels the CPU path multiplies with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum CpuKernels {
    /// The best set this CPU runs: AVX-512, else AVX2 + FMA, else the fallback.
    #[default]
    Auto,
    /// The crate's own kernels on AVX-512 F (an error where the CPU lacks it).
    Avx512,
    /// The crate's own kernels on AVX2 + FMA (an error where the CPU lacks them); on an AVX-512
    /// machine, a way to test and time them.
    Avx2,
    /// The `gemm` crate (its own run-time choice of SIMD) with padded copies for the
    /// convolutions: what CPUs without AVX2 run.
    Fallback,
}

impl CpuKernels {
    /// Every value, in the order the error of [`FromStr`] lists them.
    pub const ALL: [CpuKernels; 4] = [CpuKernels::Auto, CpuKernels::Avx512, CpuKernels::Avx2, CpuKernels::Fallback];

    /// The name the command line and [`FromStr`] use (`auto`, `avx512`, `avx2`, `fallback`).
    pub fn name(self) -> &'static str {
        match self {
            CpuKernels::Auto => "auto",
            CpuKernels::Avx512 => "avx512",
            CpuKernels::Avx2 => "avx2",
            CpuKernels::Fallback => "fallback",
        }
    }

    /// The sets this CPU runs, best first (never [`CpuKernels::Auto`]; the fallback always, last).
    pub fn supported() -> Vec<CpuKernels> {
        crate::cpu::kernels::KernelSet::supported().into_iter().map(|k| k.option()).collect()
    }

    /// The set `auto` stands for on this CPU (the others stand for themselves); an error naming
    /// what is missing where the CPU cannot run the set.
    pub fn resolve(self) -> Result<CpuKernels> {
        Ok(crate::cpu::kernels::KernelSet::resolve(self)?.option())
    }
}

impl std::fmt::Display for CpuKernels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for CpuKernels {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        parse_named(s, "CPU kernel set", &CpuKernels::ALL, CpuKernels::name)
    }
}

/// How the CPU path runs a batch of more than one scene.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum CpuBatch {
    /// One pass per scene, on the batch-1 plan (the same results; the activation memory of one
    /// scene). On the CPUs measured (docs/cpu.md) this is as fast per scene as a batch of one;
    /// whole-batch passes were no faster (every op of a scene already uses all cores) and, on
    /// the Zen 3 at batch 4 of the challenge preset, up to 20 % slower (a batch's working set
    /// misses the caches more).
    #[default]
    PerScene,
    /// One pass over the whole batch (the GPU's way; kept to measure the difference).
    Whole,
}

impl CpuBatch {
    /// Every value, in the order the error of [`FromStr`] lists them.
    pub const ALL: [CpuBatch; 2] = [CpuBatch::PerScene, CpuBatch::Whole];

    /// The name the command line and [`FromStr`] use (`per-scene`, `whole`).
    pub fn name(self) -> &'static str {
        match self {
            CpuBatch::PerScene => "per-scene",
            CpuBatch::Whole => "whole",
        }
    }
}

impl std::fmt::Display for CpuBatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for CpuBatch {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        parse_named(s, "CPU batch mode", &CpuBatch::ALL, CpuBatch::name)
    }
}

/// Numeric precision of the GPU path.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Precision {
    /// f32 everywhere (exact: the golden tolerance holds).
    #[default]
    F32,
    /// f16 storage of weights and activations, f32 accumulation (GPU only).
    F16,
}

impl FromStr for Precision {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "f32" => Ok(Precision::F32),
            "f16" => Ok(Precision::F16),
            o => Err(Error::Config(format!("unknown precision `{o}` (expected f32 or f16)"))),
        }
    }
}

/// How a [`crate::Model`] is loaded.
///
/// ```
/// use strajnet::{Backend, ModelOptions};
/// let opts = ModelOptions { backend: Backend::Cpu, threads: Some(2), ..Default::default() };
/// assert!(opts.buffer_reuse);
/// ```
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelOptions {
    /// Which executor runs the model.
    pub backend: Backend,
    /// Which GPU adapters may be used.
    pub adapter: AdapterOptions,
    /// The GPU matrix-product kernel.
    pub gemm: GemmVariant,
    /// GPU: share intermediate buffers between tensors with disjoint lifetimes (off: one buffer
    /// per tensor, for debugging; much more memory).
    pub buffer_reuse: bool,
    /// CPU: the number of threads of the model's own thread pool (`None`: rayon's global pool,
    /// one thread per core).
    pub threads: Option<usize>,
    /// CPU: the kernel set (loading fails where the CPU cannot run the one asked for).
    pub cpu_kernels: CpuKernels,
    /// CPU: how a batch of several scenes runs (one pass per scene, or one over the batch).
    pub cpu_batch: CpuBatch,
    /// GPU numeric precision.
    pub precision: Precision,
    /// GPU: subgroup kernels (layer norm, attention) where the adapter has subgroups of at most
    /// 64 lanes (off: the workgroup-memory and one-invocation-per-query kernels everywhere).
    pub subgroups: bool,
    /// GPU: compile the kernels with wgpu's runtime checks (index clamping of private and
    /// workgroup arrays, loop bounding). Off by default: these kernels are the crate's own and
    /// tested both ways, and on Vulkan the driver's robust buffer access still keeps every
    /// storage access inside its binding; on for debugging a kernel. Results are the same either
    /// way unless a kernel indexes out of range.
    pub shader_checks: bool,
}

impl Default for ModelOptions {
    fn default() -> Self {
        ModelOptions {
            backend: Backend::Auto,
            adapter: AdapterOptions::default(),
            gemm: GemmVariant::Auto,
            buffer_reuse: true,
            threads: None,
            cpu_kernels: CpuKernels::Auto,
            cpu_batch: CpuBatch::PerScene,
            precision: Precision::F32,
            subgroups: true,
            shader_checks: false,
        }
    }
}

/// How one run is done.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunOptions {
    /// Also return the `inter.*` tensors of MODEL.md section 14 (full size).
    pub intermediates: bool,
    /// Time every stage (wall time on the CPU, timestamp queries on the GPU where the adapter
    /// has them); read them with [`crate::Session::stage_times`].
    pub profile: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every name parses back to its value, and an unknown one is an error listing them all.
    #[test]
    fn named_options_parse_from_their_names() {
        for k in CpuKernels::ALL {
            assert_eq!(k.name().parse::<CpuKernels>().unwrap(), k);
        }
        for b in CpuBatch::ALL {
            assert_eq!(b.to_string().parse::<CpuBatch>().unwrap(), b);
        }
        let e = "avx9".parse::<CpuKernels>().unwrap_err().to_string();
        assert!(e.contains("unknown CPU kernel set `avx9` (expected auto, avx512, avx2 or fallback)"), "{e}");
        let e = "all".parse::<CpuBatch>().unwrap_err().to_string();
        assert!(e.contains("unknown CPU batch mode `all` (expected per-scene or whole)"), "{e}");
    }
}
