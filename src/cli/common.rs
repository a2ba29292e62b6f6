//! Helpers shared by the subcommands: loading weights and inputs with the preset rules.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use strajnet::io::Inputs;
use strajnet::tensors::TensorFile;
use strajnet::weights::Weights;
use strajnet::{AdapterOptions, Backend, CpuBatch, CpuKernels, GemmVariant, Model, ModelOptions, Precision, Preset};

/// How the model is loaded: adapter, kernels, threads (shared by `run`, `bench`, `eval`).
/// The environment variables `WGPU_BACKEND`, `WGPU_ADAPTER_NAME` and `STRAJNET_GPU_GEMM` are
/// read here (and only here) as defaults of the matching flags.
#[derive(clap::Args, Clone, Debug)]
pub struct EngineArgs {
    /// GPU: the graphics APIs to look for adapters on, comma-separated (vulkan, metal, dx12, gl)
    /// [default: $WGPU_BACKEND, else vulkan,metal,dx12]
    #[arg(long, value_name = "LIST")]
    pub gpu_api: Option<String>,
    /// GPU: use only adapters whose name contains this (case-insensitive) [default:
    /// $WGPU_ADAPTER_NAME]. Naming an API or an adapter also lets `--backend auto` use a
    /// software adapter.
    #[arg(long, value_name = "NAME")]
    pub adapter: Option<String>,
    /// GPU matrix-product kernel: auto (tiled on GPUs, register-only on software adapters),
    /// tiled or direct [default: $STRAJNET_GPU_GEMM, else auto]
    #[arg(long)]
    pub gemm: Option<GemmVariant>,
    /// GPU: give every intermediate tensor its own buffer (debugging; much more memory)
    #[arg(long)]
    pub no_buffer_reuse: bool,
    /// GPU: no subgroup kernels (layer norm and attention reduce through workgroup memory or
    /// one invocation per query, as on adapters without subgroups)
    #[arg(long)]
    pub no_subgroups: bool,
    /// GPU: compile the kernels with wgpu's runtime checks (array-index clamping, loop bounding),
    /// for debugging a kernel; slower, and the same results unless a kernel indexes out of range
    #[arg(long)]
    pub shader_checks: bool,
    /// CPU threads [default: one per core]
    #[arg(long)]
    pub threads: Option<usize>,
    /// CPU kernel set: auto (the best this CPU runs), avx512, avx2 (the own kernels on that
    /// instruction set; an error where the CPU lacks it) or fallback (the gemm crate)
    #[arg(long, default_value = "auto", value_name = "SET")]
    pub cpu_kernels: CpuKernels,
    /// CPU: how inputs holding several scenes run (a batched `run` input, `bench --batch`;
    /// `eval` runs one scene per pass): per-scene (one pass per scene: as fast per scene as
    /// batch 1, one scene's activation memory) or whole (one pass over the batch, as on a GPU)
    #[arg(long, default_value = "per-scene", value_name = "MODE")]
    pub cpu_batch: CpuBatch,
    /// GPU storage precision: f32 (exact) or f16 (weights and activations stored as f16,
    /// accumulation, norms and softmax in f32)
    #[arg(long, default_value = "f32")]
    pub precision: Precision,
}

impl EngineArgs {
    /// Load `weights` with these flags on `backend` (an explicit `--backend cpu` with
    /// `--precision f16` is an error, not a silent f32 run) and print the model's load notes.
    pub fn load_model(&self, weights: Weights, backend: Backend) -> Result<Model> {
        if backend == Backend::Cpu && self.precision != Precision::F32 {
            anyhow::bail!("--precision f16 is a GPU mode: the CPU path (--backend cpu) is always f32");
        }
        let model = Model::load(weights, &self.options(backend)?)?;
        for note in model.load_notes() {
            eprintln!("note: {note}");
        }
        Ok(model)
    }

    /// The model options these flags (and the environment) ask for, on `backend`. The CPU
    /// backend always gets f32 (so that `bench --backend both --precision f16` can run both).
    pub fn options(&self, backend: Backend) -> Result<ModelOptions> {
        let env = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        let gemm = match (&self.gemm, env("STRAJNET_GPU_GEMM")) {
            (Some(g), _) => *g,
            (None, Some(v)) => v.parse().context("STRAJNET_GPU_GEMM")?,
            (None, None) => GemmVariant::Auto,
        };
        Ok(ModelOptions {
            backend,
            adapter: AdapterOptions {
                backends: self.gpu_api.clone().or_else(|| env("WGPU_BACKEND")),
                name: self.adapter.clone().or_else(|| env("WGPU_ADAPTER_NAME")),
            },
            gemm,
            buffer_reuse: !self.no_buffer_reuse,
            subgroups: !self.no_subgroups,
            shader_checks: self.shader_checks,
            threads: self.threads,
            cpu_kernels: self.cpu_kernels,
            cpu_batch: self.cpu_batch,
            precision: if backend == Backend::Cpu { Precision::F32 } else { self.precision },
        })
    }
}

/// The example scene shipped in the repository (the inputs of golden case 1), embedded so that
/// `strajnet run` works from any directory.
pub const EXAMPLE_SCENE: &[u8] = include_bytes!("../../data/example-scene.safetensors.gz");

/// Read the inputs from `path`, or the shipped example scene.
pub fn load_inputs(path: Option<&Path>) -> Result<(Inputs, TensorFile, String)> {
    let file = match path {
        Some(p) => TensorFile::open(p)?,
        None => {
            let mut raw = Vec::new();
            std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(EXAMPLE_SCENE), &mut raw)
                .context("decompressing the shipped example scene")?;
            TensorFile::from_bytes(&raw, "example scene")?
        }
    };
    let inputs = Inputs::from_file(&file).with_context(|| format!("reading the inputs of {}", file.origin))?;
    let origin = file.origin.clone();
    Ok((inputs, file, origin))
}

/// Weights from a file (safetensors or TF checkpoint) or the deterministic ones, with the
/// preset resolved from `--preset`, the file's metadata and the input grid
/// ([`Weights::resolve`]); tensors the preset does not use are a warning on stderr.
pub fn load_weights(path: Option<&PathBuf>, preset: Option<Preset>, seed: u64, input_grid: Option<usize>) -> Result<Weights> {
    let w = Weights::resolve(path.map(PathBuf::as_path), preset, seed, input_grid)?;
    if let Some(warning) = w.unused_warning() {
        eprintln!("warning: {warning}");
    }
    Ok(w)
}

/// median, min, max of durations in milliseconds.
pub fn stats_ms(times: &[std::time::Duration]) -> (f64, f64, f64) {
    let mut ms: Vec<f64> = times.iter().map(|d| d.as_secs_f64() * 1e3).collect();
    ms.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let med = if ms.len() % 2 == 1 { ms[ms.len() / 2] } else { (ms[ms.len() / 2 - 1] + ms[ms.len() / 2]) / 2.0 };
    (med, ms[0], ms[ms.len() - 1])
}
