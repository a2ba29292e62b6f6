//! The model and its sessions: [`StrajnetModel`] (a [`Model`], loaded once, shared by threads)
//! and [`StrajnetSession`] (a [`Session`] with its last outputs, one thread at a time).

use super::error::{borrow, c_str, c_string, guard, guard_free, optional_c_str, write_out, Failure, StrajnetStatus};
use super::tensor::{file_of_tensors, give_tensors, view_of_bytes, Role, StrajnetTensor, StrajnetTensors, STRAJNET_DTYPE_F32};
use crate::metrics::files::{OUTPUT_FLOW, OUTPUT_OBSERVED, OUTPUT_OCCLUDED};
use crate::tensors::{Array, TensorWriter};
use crate::{AdapterOptions, Backend, Inputs, Model, ModelOptions, Outputs, Precision, Preset, Session, Weights};
use std::ffi::{c_char, CString};
use std::path::Path;
use std::sync::{LazyLock, Mutex, MutexGuard, TryLockError};

/// A model preset.
pub type StrajnetPreset = u32;
/// Loading: the weights file's `strajnet.preset` metadata, else the input grid
/// (`StrajnetModelOptions.input_grid`), else paper. Elsewhere: not accepted.
pub const STRAJNET_PRESET_AUTO: StrajnetPreset = 0;
/// The paper's model: a 256 x 256 input grid, FG-MSA.
pub const STRAJNET_PRESET_PAPER: StrajnetPreset = 1;
/// The challenge model: a 512 x 512 input grid, no FG-MSA.
pub const STRAJNET_PRESET_CHALLENGE: StrajnetPreset = 2;

/// Which executor runs the model.
pub type StrajnetBackend = u32;
/// A hardware GPU when there is one (or the adapter the options name), else the CPU.
pub const STRAJNET_BACKEND_AUTO: StrajnetBackend = 0;
/// The CPU reference path (f32).
pub const STRAJNET_BACKEND_CPU: StrajnetBackend = 1;
/// The WGSL path on a wgpu adapter (a software adapter only when no hardware one exists).
pub const STRAJNET_BACKEND_GPU: StrajnetBackend = 2;

/// Storage precision of the GPU path.
pub type StrajnetPrecision = u32;
/// f32 everywhere (exact).
pub const STRAJNET_PRECISION_F32: StrajnetPrecision = 0;
/// f16 storage of weights and activations, f32 accumulation (GPU only: an error on the CPU backend).
pub const STRAJNET_PRECISION_F16: StrajnetPrecision = 1;

/// The preset of a code; `auto` is `None` where `allow_auto`, an error elsewhere.
pub(crate) fn preset_of_code(code: StrajnetPreset, allow_auto: bool) -> Result<Option<Preset>, Failure> {
    match code {
        STRAJNET_PRESET_AUTO if allow_auto => Ok(None),
        STRAJNET_PRESET_PAPER => Ok(Some(Preset::Paper)),
        STRAJNET_PRESET_CHALLENGE => Ok(Some(Preset::Challenge)),
        _ => Err(Failure::Argument(format!(
            "preset code {code} is not {}STRAJNET_PRESET_PAPER (1) or STRAJNET_PRESET_CHALLENGE (2)",
            if allow_auto { "STRAJNET_PRESET_AUTO (0), " } else { "" }
        ))),
    }
}

/// The code of a preset.
pub(crate) fn code_of_preset(p: Preset) -> StrajnetPreset {
    match p {
        Preset::Paper => STRAJNET_PRESET_PAPER,
        Preset::Challenge => STRAJNET_PRESET_CHALLENGE,
    }
}

fn backend_of_code(code: StrajnetBackend) -> Result<Backend, Failure> {
    match code {
        STRAJNET_BACKEND_AUTO => Ok(Backend::Auto),
        STRAJNET_BACKEND_CPU => Ok(Backend::Cpu),
        STRAJNET_BACKEND_GPU => Ok(Backend::Gpu),
        _ => Err(Failure::Argument(format!("backend code {code} is not STRAJNET_BACKEND_AUTO (0), _CPU (1) or _GPU (2)"))),
    }
}

fn precision_of_code(code: StrajnetPrecision) -> Result<Precision, Failure> {
    match code {
        STRAJNET_PRECISION_F32 => Ok(Precision::F32),
        STRAJNET_PRECISION_F16 => Ok(Precision::F16),
        _ => Err(Failure::Argument(format!("precision code {code} is not STRAJNET_PRECISION_F32 (0) or _F16 (1)"))),
    }
}

/// How a model is loaded. Fill it with `strajnet_model_options_default` first, then set what
/// differs (so that fields added later keep their defaults).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrajnetModelOptions {
    /// A weights file: safetensors (`.safetensors` / `.safetensors.gz`, F32, F16 or BF16) or a
    /// TensorFlow checkpoint (`PREFIX.index` or `PREFIX`). NULL: the deterministic weights of
    /// `seed` (those of the golden cases).
    pub weights: *const c_char,
    /// Seed of the deterministic weights (used when `weights` is NULL). Default 1.
    pub seed: u64,
    /// `STRAJNET_PRESET_*`; `AUTO` (the default) takes the file's metadata, else `input_grid`,
    /// else paper. A preset that contradicts the file or `input_grid` is an error.
    pub preset: StrajnetPreset,
    /// The input grid side the caller will feed (256 or 512), to choose or check the preset as
    /// `strajnet run` does; 0 (the default): unknown.
    pub input_grid: usize,
    /// `STRAJNET_BACKEND_*`. Default `AUTO`.
    pub backend: StrajnetBackend,
    /// `STRAJNET_PRECISION_*`. Default `F32`.
    pub precision: StrajnetPrecision,
    /// CPU threads of the model's own pool; 0 (the default): the process-wide pool, one thread per core.
    pub threads: usize,
    /// GPU: the graphics APIs to look for adapters on, comma-separated (`"vulkan"`, ...); NULL:
    /// Vulkan, Metal and DX12. Naming one lets `AUTO` use a software adapter. The library reads
    /// no environment variable: pass `getenv("WGPU_BACKEND")` here to honour it.
    pub gpu_api: *const c_char,
    /// GPU: only adapters whose name contains this (case-insensitive); NULL: any.
    pub adapter: *const c_char,
}

impl Default for StrajnetModelOptions {
    fn default() -> Self {
        StrajnetModelOptions {
            weights: std::ptr::null(),
            seed: 1,
            preset: STRAJNET_PRESET_AUTO,
            input_grid: 0,
            backend: STRAJNET_BACKEND_AUTO,
            precision: STRAJNET_PRECISION_F32,
            threads: 0,
            gpu_api: std::ptr::null(),
            adapter: std::ptr::null(),
        }
    }
}

/// A loaded model: validated, prepared weights on one backend. Opaque; thread-safe: share one
/// model between threads, each with its own session. Freeing it while sessions are open is
/// allowed: each session keeps what it needs until it is freed itself.
pub struct StrajnetModel {
    model: Model,
    device: CString,
    weights: CString,
    /// The unused-tensor warning of the weights (if any), then `Model::load_notes`.
    notes: Vec<CString>,
}

/// What `strajnet_model_info` reports.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrajnetModelInfo {
    /// `STRAJNET_PRESET_PAPER` or `_CHALLENGE`.
    pub preset: StrajnetPreset,
    /// The input grid side the model takes (256 or 512).
    pub input_grid: usize,
    /// Trainable parameters of the weights.
    pub parameters: usize,
    /// Whether the model runs on a GPU.
    pub is_gpu: bool,
    /// `"cpu (N threads)"` or the GPU adapter (name, API, type, driver).
    pub device: *const c_char,
    /// Where the weights came from (a path, `"deterministic weights, seed 1"`).
    pub weights: *const c_char,
    /// Number of load notes (`strajnet_model_note`).
    pub note_count: usize,
}

/// Device memory of a GPU plan by role, in bytes (`strajnet_gpu_plan_memory`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct StrajnetPlanMemory {
    /// The weight arenas.
    pub weights: u64,
    /// The input buffers.
    pub inputs: u64,
    /// The output (logits) buffer.
    pub output: u64,
    /// The activation pools (with buffer reuse).
    pub pool: u64,
    /// What the activation pools would take without buffer reuse.
    pub pool_no_reuse: u64,
    /// `weights + inputs + output + pool`.
    pub total: u64,
}

/// Fill `*out` with the defaults: the deterministic weights of seed 1, preset and backend `AUTO`, f32,
/// the process-wide thread pool, any GPU adapter.
#[no_mangle]
pub unsafe extern "C" fn strajnet_model_options_default(out: *mut StrajnetModelOptions) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe { write_out(out, "out", StrajnetModelOptions::default()) })
}

/// The library's model options and weights of the C options, resolved as `strajnet run` does.
///
/// # Safety
/// The strings of `o` are NULL or NUL-terminated.
unsafe fn load(o: &StrajnetModelOptions) -> Result<StrajnetModel, Failure> {
    // SAFETY: the caller's contract for the strings of `o`.
    let (path, gpu_api, adapter) = unsafe {
        (
            optional_c_str(o.weights, "options->weights")?,
            optional_c_str(o.gpu_api, "options->gpu_api")?,
            optional_c_str(o.adapter, "options->adapter")?,
        )
    };
    let preset = preset_of_code(o.preset, true)?;
    let options = ModelOptions {
        backend: backend_of_code(o.backend)?,
        precision: precision_of_code(o.precision)?,
        threads: (o.threads != 0).then_some(o.threads),
        adapter: AdapterOptions { backends: gpu_api.map(str::to_string), name: adapter.map(str::to_string) },
        ..Default::default()
    };
    let grid = (o.input_grid != 0).then_some(o.input_grid);
    let weights = Weights::resolve(path.map(Path::new), preset, o.seed, grid)?;
    let unused = weights.unused_warning();
    let model = Model::load(weights, &options)?;
    let notes = unused.iter().chain(model.load_notes()).map(|n| c_string(n)).collect();
    Ok(StrajnetModel { device: c_string(&model.describe()), weights: c_string(model.weights_origin()), notes, model })
}

/// Load a model: resolve the weights (file or deterministic) and the preset, and prepare them on
/// the backend the options choose (on a GPU: device, pipelines, weight upload).
///
/// Ownership: `*out` is the caller's; free it with `strajnet_model_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_model_load(
    options: *const StrajnetModelOptions,
    out: *mut *mut StrajnetModel,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let options = borrow(options, "options")?;
        if out.is_null() {
            // Checked before the work: loading takes seconds.
            return Err(Failure::null("out"));
        }
        let model = load(options)?;
        write_out(out, "out", Box::into_raw(Box::new(model)))
    })
}

/// Free a model (NULL is a no-op). Its open sessions stay usable until they are freed.
#[no_mangle]
pub unsafe extern "C" fn strajnet_model_free(model: *mut StrajnetModel) {
    if model.is_null() {
        return;
    }
    // SAFETY: a pointer this library returned, freed once (the caller's contract).
    guard_free(|| drop(unsafe { Box::from_raw(model) }));
}

/// The model's preset, device, weights and number of load notes.
///
/// Ownership: the strings in `*out` belong to the model: valid until `strajnet_model_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_model_info(model: *const StrajnetModel, out: *mut StrajnetModelInfo) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let m = borrow(model, "model")?;
        let info = StrajnetModelInfo {
            preset: code_of_preset(m.model.preset()),
            input_grid: m.model.preset().grid(),
            parameters: m.model.parameter_count(),
            is_gpu: m.model.is_gpu(),
            device: m.device.as_ptr(),
            weights: m.weights.as_ptr(),
            note_count: m.notes.len(),
        };
        write_out(out, "out", info)
    })
}

/// Load note `index` (0 .. note_count-1): what loading decided that the caller may want to log
/// (tensors of the file the preset does not use, whether GPU tensor cores are used and why not, ...).
///
/// Ownership: `*out` belongs to the model: valid until `strajnet_model_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_model_note(
    model: *const StrajnetModel,
    index: usize,
    out: *mut *const c_char,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let m = borrow(model, "model")?;
        let n = m.notes.len();
        let note =
            m.notes.get(index).ok_or_else(|| Failure::Argument(format!("note {index} out of range: the model has {n}")))?;
        write_out(out, "out", note.as_ptr())
    })
}

/// Bytes of activation storage a session of this model allocates for batch size `batch` (with
/// `intermediates`: when the MODEL.md section 14 tensors are kept too), on its backend (on a GPU:
/// the plan's activation pools and output buffer). Known before any run.
#[no_mangle]
pub unsafe extern "C" fn strajnet_model_activation_bytes(
    model: *const StrajnetModel,
    batch: usize,
    intermediates: bool,
    out: *mut u64,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe { write_out(out, "out", borrow(model, "model")?.model.activation_bytes(batch, intermediates)?) })
}

/// Device memory of the GPU plan for `preset` at batch size `batch` and `precision`, by role
/// (planning needs no device; a 128 MiB binding limit, buffer reuse and fusion on, as
/// `strajnet graph --summary` plans).
#[no_mangle]
pub unsafe extern "C" fn strajnet_gpu_plan_memory(
    preset: StrajnetPreset,
    batch: usize,
    precision: StrajnetPrecision,
    out: *mut StrajnetPlanMemory,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let preset = preset_of_code(preset, false)?.expect("auto is refused");
        let mut request = crate::PlanRequest::new(preset, batch);
        request.precision = precision_of_code(precision)?;
        let m = crate::plan_summary(&request)?.memory;
        let memory = StrajnetPlanMemory {
            weights: m.weights,
            inputs: m.inputs,
            output: m.output,
            pool: m.pool,
            pool_no_reuse: m.pool_no_reuse,
            total: m.total,
        };
        write_out(out, "out", memory)
    })
}

/// One stream of runs on a model: activation storage, plans and the last run's outputs. Opaque.
/// A session serves one thread at a time (a call while another thread is in it fails with
/// `STRAJNET_ERROR_BUSY`); open one per thread.
pub struct StrajnetSession {
    state: Mutex<SessionState>,
}

pub(crate) struct SessionState {
    session: Session,
    /// The last successful run's outputs (none before one, or after a failed run).
    outputs: Option<Outputs>,
    /// The probabilities and flow derived from `outputs`, computed when first asked for.
    derived: Vec<(usize, Array)>,
}

/// The tensors a session's outputs hold, in this order: the logits, then what is derived from them.
const LOGITS: &str = "output.logits";
const OUTPUT_NAMES: [&str; 4] = [LOGITS, OUTPUT_OBSERVED, OUTPUT_OCCLUDED, OUTPUT_FLOW];
static OUTPUT_C_NAMES: LazyLock<[CString; 4]> = LazyLock::new(|| OUTPUT_NAMES.map(c_string));

impl StrajnetSession {
    /// The session's state, if no other thread is in it. A lock poisoned by a caught panic is
    /// taken back with the outputs dropped (they may be half-written).
    pub(crate) fn lock(&self) -> Result<MutexGuard<'_, SessionState>, Failure> {
        match self.state.try_lock() {
            Ok(state) => Ok(state),
            Err(TryLockError::WouldBlock) => Err(Failure::Busy),
            Err(TryLockError::Poisoned(p)) => {
                let mut state = p.into_inner();
                state.outputs = None;
                state.derived.clear();
                self.state.clear_poison();
                Ok(state)
            }
        }
    }
}

impl SessionState {
    /// Drop the last outputs: a run call that fails (on its inputs or in the pass) leaves none,
    /// so that stale outputs are never mistaken for the failed run's.
    pub(crate) fn clear(&mut self) {
        self.outputs = None;
        self.derived.clear();
    }

    /// Run `inputs`; the outputs replace the last ones (and a failure leaves none).
    pub(crate) fn run(&mut self, inputs: &Inputs) -> Result<(), Failure> {
        self.clear();
        self.outputs = Some(self.session.run(inputs)?);
        Ok(())
    }

    pub(crate) fn preset(&self) -> Preset {
        self.session.model().preset()
    }

    pub(crate) fn outputs(&self) -> Result<&Outputs, Failure> {
        self.outputs
            .as_ref()
            .ok_or_else(|| Failure::State("the session has no outputs: no run has succeeded since the last one started".into()))
    }

    /// The output called `name`, as a view into the session.
    fn output_view(&mut self, name: &str) -> Result<StrajnetTensor, Failure> {
        let index = OUTPUT_NAMES.iter().position(|n| *n == name).ok_or_else(|| {
            Failure::Lib(crate::Error::tensor(name, format!("not an output (the outputs are {})", OUTPUT_NAMES.join(", "))))
        })?;
        if index > 0 && !self.derived.iter().any(|(i, _)| *i == index) {
            let outputs = self.outputs()?;
            let derived = match index {
                1 => outputs.observed_occupancy(),
                2 => outputs.occluded_occupancy(),
                _ => outputs.flow(),
            };
            self.derived.push((index, derived));
        }
        let outputs = self.outputs()?;
        let array = match index {
            0 => &outputs.logits,
            _ => &self.derived.iter().find(|(i, _)| *i == index).expect("derived above").1,
        };
        let bytes: &[u8] = bytemuck::cast_slice(&array.data);
        Ok(view_of_bytes(&OUTPUT_C_NAMES[index], STRAJNET_DTYPE_F32, &array.shape, bytes))
    }
}

/// A new session on `model` (its activation storage is allocated on the first run).
///
/// Ownership: `*out` is the caller's; free it with `strajnet_session_free`. The session holds
/// its own reference to the model: it may outlive `strajnet_model_free(model)`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_session_new(model: *const StrajnetModel, out: *mut *mut StrajnetSession) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let session = borrow(model, "model")?.model.session()?;
        let state = SessionState { session, outputs: None, derived: Vec::new() };
        write_out(out, "out", Box::into_raw(Box::new(StrajnetSession { state: Mutex::new(state) })))
    })
}

/// Free a session (NULL is a no-op); views of its outputs become invalid. Not while another
/// thread is in it.
#[no_mangle]
pub unsafe extern "C" fn strajnet_session_free(session: *mut StrajnetSession) {
    if session.is_null() {
        return;
    }
    // SAFETY: a pointer this library returned, freed once (the caller's contract).
    guard_free(|| drop(unsafe { Box::from_raw(session) }));
}

/// One forward pass on `count` caller tensors: the five `input.*` tensors of the model's preset
/// (`input.ogm` `[B,G,G,11,2]` U8, BOOL or F32; `input.map_image` `[B,256,256,3]`,
/// `input.vec_flow` `[B,G,G,2]`, `input.actors` `[B,48,11,8]`, `input.occl_actors`
/// `[B,16,11,8]`, F32 or F16); tensors of other names are ignored. Checked as `strajnet run`
/// checks an input file: a problem is `STRAJNET_ERROR_INPUT` naming the tensor.
///
/// Ownership: the caller keeps the tensors and their buffers (copied during the call). The
/// outputs stay in the session until the next run (`strajnet_session_output`); a run that fails
/// leaves none (except `STRAJNET_ERROR_BUSY`, which leaves the other thread's run alone).
#[no_mangle]
pub unsafe extern "C" fn strajnet_session_run(
    session: *mut StrajnetSession,
    inputs: *const StrajnetTensor,
    count: usize,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let mut state = borrow(session, "session")?.lock()?;
        state.clear();
        let file = file_of_tensors(inputs, count, "inputs", Role::Input)?;
        let inputs = Inputs::from_file(&file)?;
        drop(file);
        state.run(&inputs)
    })
}

/// One forward pass on the `input.*` tensors of a set (a file read with `strajnet_tensors_open`,
/// the inputs of `strajnet_frame_inputs`); checked as `strajnet_session_run` checks.
#[no_mangle]
pub unsafe extern "C" fn strajnet_session_run_tensors(
    session: *mut StrajnetSession,
    inputs: *const StrajnetTensors,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let mut state = borrow(session, "session")?.lock()?;
        state.clear();
        let inputs = Inputs::from_file(borrow(inputs, "inputs")?.file())?;
        state.run(&inputs)
    })
}

/// One output of the last run, without a copy: `"output.logits"` `[B,256,256,32]` (channel
/// `4k + c` of waypoint k: c = 0 observed-vehicle logit, 1 occluded, 2 / 3 backward flow dx / dy
/// in cells), or the derived `"output.observed_occupancy"` / `"output.occluded_occupancy"`
/// (sigmoid, `[B,8,256,256]`) and `"output.flow"` (`[B,8,256,256,2]`), computed on first request.
/// All F32. No run yet (or a failed last run) is `STRAJNET_ERROR_STATE`.
///
/// Ownership: `out->name` and `out->data` point into the session: valid until the next run on
/// it or `strajnet_session_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_session_output(
    session: *const StrajnetSession,
    name: *const c_char,
    out: *mut StrajnetTensor,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let s = borrow(session, "session")?;
        let name = c_str(name, "name")?;
        let view = s.lock()?.output_view(name)?;
        write_out(out, "out", view)
    })
}

/// A copy of the last run's outputs as a set (`output.logits` and the three derived tensors, as
/// `strajnet run` writes them), e.g. to write with `strajnet_tensors_write`.
///
/// Ownership: `*out` is the caller's; free it with `strajnet_tensors_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_session_outputs(
    session: *const StrajnetSession,
    out: *mut *mut StrajnetTensors,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let s = borrow(session, "session")?;
        let state = s.lock()?;
        let mut w = TensorWriter::new();
        state.outputs()?.write_into(&mut w);
        w.meta(crate::weights::PRESET_KEY, state.preset().name());
        give_tensors(out, "out", StrajnetTensors::from_writer(&w, "the session's outputs")?)
    })
}
