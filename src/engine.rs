//! The engine: a [`Model`] loaded once and shared, and the [`Session`]s that run it.
//!
//! ```no_run
//! use strajnet::{Inputs, Model, ModelOptions, Weights, Preset};
//! # fn main() -> strajnet::Result<()> {
//! let model = Model::load(Weights::deterministic(Preset::Paper, 1), &ModelOptions::default())?;
//! let mut session = model.session()?;
//! let outputs = session.run(&Inputs::open("scene.safetensors")?)?;
//! println!("{:?}", outputs.logits.shape);
//! # Ok(()) }
//! ```

use crate::config::Preset;
use crate::cpu::kernels::KernelSet;
use crate::cpu::CpuModel;
use crate::error::{Error, Result};
use crate::exec::{Capture, ExecModel, ExecSession, StageTime, StepError};
use crate::io::{Inputs, Outputs};
use crate::model::{Flops, Graph};
use crate::options::{Backend, CpuBatch, CpuKernels, ModelOptions, Precision, RunOptions};
use crate::tensors::Array;
use crate::weights::{PreparedWeights, Weights};
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

/// A loaded model: validated, prepared weights for one preset on one backend (on the GPU also
/// the device, the compiled pipelines and the uploaded weights). Immutable, `Send + Sync` and
/// cheap to clone (a reference count): share one model between threads and give each thread
/// its own [`Session`].
#[derive(Clone)]
pub struct Model {
    inner: Arc<ModelInner>,
}

struct ModelInner {
    preset: Preset,
    origin: String,
    parameters: usize,
    options: ModelOptions,
    prepared: Arc<PreparedWeights>,
    exec: Box<dyn ExecModel>,
    /// The model graph per batch size (built on first use; nodes are cheap, weights are not in it).
    graphs: Mutex<HashMap<usize, Arc<Graph>>>,
    #[cfg(feature = "gpu")]
    load_times: Option<crate::gpu::LoadTimes>,
    /// What loading decided that the caller may want to report (the library never prints).
    notes: Vec<String>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model").field("preset", &self.inner.preset).field("backend", &self.describe()).finish()
    }
}

/// Bytes of activation storage a CPU session allocates for `preset` at batch size `batch` (with
/// `intermediates`: when they are returned too), from the graph alone: no weights needed. What
/// [`Model::activation_bytes`] reports for a CPU model; `strajnet graph` prints it beside the
/// GPU plan's memory.
pub fn cpu_activation_bytes(preset: Preset, batch: usize, intermediates: bool) -> Result<u64> {
    check_batch(batch)?;
    let capture = if intermediates { Capture::Intermediates } else { Capture::None };
    Ok(crate::cpu::activation_bytes(&crate::model::build(preset, batch), capture, KernelSet::best()))
}

impl Model {
    /// Prepare `weights` (already validated for their preset) on the backend `options` choose.
    /// With [`Backend::Auto`], a hardware GPU is used when there is one, the CPU otherwise.
    pub fn load(weights: Weights, options: &ModelOptions) -> Result<Model> {
        let preset = weights.preset;
        let graph1 = Arc::new(crate::model::build(preset, 1));
        let prepared = Arc::new(PreparedWeights::new(&graph1, &weights));
        let cpu = |prepared: &Arc<PreparedWeights>| -> Result<Box<dyn ExecModel>> {
            Ok(Box::new(CpuModel::new(prepared.clone(), options.threads, KernelSet::resolve(options.cpu_kernels)?)?))
        };
        if options.precision != Precision::F32 && options.backend == Backend::Cpu {
            return Err(Error::Config("precision f16 is a GPU mode (the CPU path is f32)".into()));
        }
        #[cfg_attr(not(feature = "gpu"), allow(unused_mut))]
        let mut notes: Vec<String> = vec![];
        #[cfg(feature = "gpu")]
        let (exec, load_times): (Box<dyn ExecModel>, _) = {
            let mut gpu = |hardware_only: bool| -> Result<(Box<dyn ExecModel>, Option<crate::gpu::LoadTimes>)> {
                let opts = crate::gpu::execute::GpuOptions {
                    adapter: options.adapter.clone(),
                    gemm: options.gemm,
                    buffer_reuse: options.buffer_reuse,
                    subgroups: options.subgroups,
                    shader_checks: options.shader_checks,
                    hardware_only,
                    dtype: options.precision.into(),
                    ..Default::default()
                };
                let m = crate::gpu::execute::GpuModel::new(&prepared, Some(graph1.clone()), &opts)?;
                let t = m.shared.load;
                notes.extend(m.notes().iter().cloned());
                Ok((Box::new(m), Some(t)))
            };
            match options.backend {
                Backend::Cpu => (cpu(&prepared)?, None),
                Backend::Gpu => gpu(false)?,
                Backend::Auto if crate::gpu::device::auto_adapter_available(&options.adapter) => gpu(true)?,
                Backend::Auto => {
                    if options.precision != Precision::F32 {
                        notes.push("no hardware GPU: the CPU path runs in f32 (the precision option is a GPU mode)".into());
                    }
                    (cpu(&prepared)?, None)
                }
            }
        };
        #[cfg(not(feature = "gpu"))]
        let exec = match options.backend {
            Backend::Gpu => return Err(Error::Config("this build of strajnet has no GPU backend (cargo feature `gpu`)".into())),
            Backend::Cpu | Backend::Auto => cpu(&prepared)?,
        };
        let mut graphs = HashMap::new();
        graphs.insert(1, graph1);
        Ok(Model {
            inner: Arc::new(ModelInner {
                preset,
                origin: weights.origin.clone(),
                parameters: weights.parameter_count(),
                options: options.clone(),
                prepared,
                exec,
                graphs: Mutex::new(graphs),
                #[cfg(feature = "gpu")]
                load_times,
                notes,
            }),
        })
    }

    /// The preset the weights are for.
    pub fn preset(&self) -> Preset {
        self.inner.preset
    }

    /// Where the weights came from (a path, `deterministic weights, seed 1`, ...).
    pub fn weights_origin(&self) -> &str {
        &self.inner.origin
    }

    /// The number of trainable parameters.
    pub fn parameter_count(&self) -> usize {
        self.inner.parameters
    }

    /// The options the model was loaded with.
    pub fn options(&self) -> &ModelOptions {
        &self.inner.options
    }

    /// `cpu (N threads)` or the GPU adapter (name, API, type, driver).
    pub fn describe(&self) -> String {
        self.inner.exec.describe()
    }

    /// Whether the model runs on a GPU.
    pub fn is_gpu(&self) -> bool {
        self.inner.exec.is_gpu()
    }

    /// The CPU kernel set the model runs (`auto` resolved: never [`CpuKernels::Auto`]); `None`
    /// on a GPU.
    pub fn cpu_kernels(&self) -> Option<CpuKernels> {
        self.inner.exec.cpu_kernels().map(KernelSet::option)
    }

    /// Messages about what loading decided (whether tensor cores are used and why not, a
    /// precision that does not apply, ...): for the caller to show or log.
    pub fn load_notes(&self) -> &[String] {
        &self.inner.notes
    }

    /// The one-time costs of loading on a GPU (`None` on the CPU).
    #[cfg(feature = "gpu")]
    pub fn load_times(&self) -> Option<crate::gpu::LoadTimes> {
        self.inner.load_times
    }

    /// A new session: the activation storage and plans of one stream of runs. Dropping it frees
    /// them.
    pub fn session(&self) -> Result<Session> {
        Ok(Session { model: self.clone(), exec: self.inner.exec.session()?, stage_times: vec![], scene_feeds: vec![] })
    }

    /// Whether a batch of several scenes runs as one pass per scene (the CPU path with
    /// [`CpuBatch::PerScene`]).
    fn runs_scene_by_scene(&self) -> bool {
        !self.is_gpu() && self.inner.options.cpu_batch == CpuBatch::PerScene
    }

    /// The model graph at batch size `batch`.
    pub(crate) fn graph(&self, batch: usize) -> Arc<Graph> {
        let mut graphs = self.inner.graphs.lock().unwrap_or_else(|e| e.into_inner());
        graphs.entry(batch).or_insert_with(|| Arc::new(crate::model::build(self.inner.preset, batch))).clone()
    }

    /// A bare backend session (for the testing helpers that run parts of the graph).
    pub(crate) fn exec_session(&self) -> Result<Box<dyn ExecSession>> {
        self.inner.exec.session()
    }

    /// The inputs of `graph` (the model graph at the inputs' batch size) in graph order, checked.
    pub(crate) fn feeds<'a>(&self, inputs: &'a Inputs) -> Result<(Arc<Graph>, Vec<&'a Array>)> {
        let graph = self.graph(checked_batch(inputs)?);
        let feeds = validate_inputs(&graph, self.inner.preset, inputs)?;
        Ok((graph, feeds))
    }

    /// FLOPs of one forward pass at batch size `batch`, both as the model defines them (MODEL.md
    /// section 16) and as executed ([`Flops`]: the Up2 convs run as 2x2 phase convs, the TimeConvs
    /// with pre-summed taps). Rates are executed FLOPs per second.
    pub fn flops(&self, batch: usize) -> Result<Flops> {
        check_batch(batch)?;
        Ok(self.graph(batch).pass_flops())
    }

    /// [`Model::flops`] per stage, in execution order (the stages [`Session::stage_times`] reports,
    /// before any fusion joins two of them).
    pub fn stage_flops(&self, batch: usize) -> Result<Vec<(String, Flops)>> {
        check_batch(batch)?;
        let g = self.graph(batch);
        Ok(g.stages().into_iter().map(|s| (s.name.clone(), g.nodes_flops(s.nodes))).collect())
    }

    /// Bytes of activation storage a session allocates for batch size `batch` on this model's
    /// backend (with `intermediates`: when they are returned too). Known before any run.
    pub fn activation_bytes(&self, batch: usize, intermediates: bool) -> Result<u64> {
        check_batch(batch)?;
        let capture = if intermediates { Capture::Intermediates } else { Capture::None };
        let planned = if self.runs_scene_by_scene() { 1 } else { batch };
        self.inner.exec.session()?.activation_bytes(&self.graph(planned), capture)
    }

    /// Compare every step of this model's backend with the CPU reference path on `inputs`
    /// (each backend on its own values, from the same weights) and return all steps in order.
    /// On the CPU backend this compares the CPU path with itself.
    pub fn compare_with_cpu(&self, inputs: &Inputs) -> Result<Vec<StepError>> {
        let (graph, feeds) = self.feeds(inputs)?;
        let kernels = KernelSet::resolve(self.inner.options.cpu_kernels)?;
        let reference = CpuModel::new(self.inner.prepared.clone(), self.inner.options.threads, kernels)?;
        let mut test = self.inner.exec.session()?;
        let mut cpu = reference.session()?;
        crate::exec::compare_steps(test.as_mut(), cpu.as_mut(), &graph, &feeds)
    }
}

/// One stream of runs on a [`Model`]: owns the activation storage, a small cache of plans keyed
/// by batch size and by what is captured, and the last run's stage times. A session is `Send`
/// (move it to another thread) but runs one pass at a time (`&mut self`).
pub struct Session {
    model: Model,
    exec: Box<dyn ExecSession>,
    stage_times: Vec<StageTime>,
    /// One scene's inputs, in graph input order, for batches run scene by scene.
    scene_feeds: Vec<Array>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session").field("model", &self.model).finish()
    }
}

impl Session {
    /// The model this session runs.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// One forward pass; the batch size is the inputs' leading dimension.
    pub fn run(&mut self, inputs: &Inputs) -> Result<Outputs> {
        self.run_with(inputs, &RunOptions::default())
    }

    /// One forward pass with options (intermediates, stage timing).
    pub fn run_with(&mut self, inputs: &Inputs, opts: &RunOptions) -> Result<Outputs> {
        let (graph, feeds) = self.model.feeds(inputs)?;
        if graph.batch > 1 && self.model.runs_scene_by_scene() {
            return self.run_scene_by_scene(&graph, &feeds, opts);
        }
        let capture = if opts.intermediates { Capture::Intermediates } else { Capture::None };
        let out = self.exec.run(&graph, &feeds, capture, opts.profile)?;
        if opts.profile {
            self.stage_times = out.stages;
        }
        let intermediates = out
            .captured
            .into_iter()
            .map(|(t, a)| (graph.tensor(t).inter.clone().expect("captured tensors are intermediates"), a))
            .collect();
        Ok(Outputs { logits: out.output, intermediates })
    }

    /// A batch of validated `feeds` (in the input order of `batch_graph`, the graph at their
    /// batch size) as one pass of the batch-1 graph per scene ([`CpuBatch::PerScene`]): each
    /// scene's inputs are copied into buffers the session keeps, the outputs are joined along
    /// their leading axis (scene-major, as a whole-batch pass lays them out) and the stage times
    /// are summed over the scenes.
    fn run_scene_by_scene(&mut self, batch_graph: &Graph, feeds: &[&Array], opts: &RunOptions) -> Result<Outputs> {
        let graph = self.model.graph(1);
        assert!(
            graph.inputs.iter().map(|(n, _)| n).eq(batch_graph.inputs.iter().map(|(n, _)| n)),
            "the graphs of every batch size list their inputs alike"
        );
        if self.scene_feeds.len() != graph.inputs.len() {
            self.scene_feeds = graph.inputs.iter().map(|&(_, t)| Array::zeros(&graph.tensor(t).shape)).collect();
        }
        let capture = if opts.intermediates { Capture::Intermediates } else { Capture::None };
        let batch = batch_graph.batch;
        let mut logits = None;
        let mut intermediates: BTreeMap<String, Option<Array>> = BTreeMap::new();
        let mut stages: Vec<StageTime> = Vec::new();
        for b in 0..batch {
            for (dst, src) in self.scene_feeds.iter_mut().zip(feeds) {
                let n = dst.data.len();
                dst.data.copy_from_slice(&src.data[b * n..(b + 1) * n]);
            }
            let scene: Vec<&Array> = self.scene_feeds.iter().collect();
            let out = self.exec.run(&graph, &scene, capture, opts.profile)?;
            join_scene(&mut logits, out.output, batch);
            for (t, a) in out.captured {
                let name = graph.tensor(t).inter.clone().expect("captured tensors are intermediates");
                join_scene(intermediates.entry(name).or_default(), a, batch);
            }
            if b == 0 {
                stages = out.stages;
            } else {
                for (sum, st) in stages.iter_mut().zip(out.stages) {
                    sum.seconds += st.seconds;
                    sum.flops += st.flops;
                    sum.model_flops += st.model_flops;
                }
            }
        }
        if opts.profile {
            self.stage_times = stages;
        }
        let intermediates = intermediates.into_iter().map(|(k, a)| (k, a.expect("every scene captures it"))).collect();
        Ok(Outputs { logits: logits.expect("a batch has scenes"), intermediates })
    }

    /// Per-stage times of the last profiled run ([`RunOptions::profile`]); empty before one, or
    /// where the GPU adapter has no timestamp queries.
    pub fn stage_times(&self) -> &[StageTime] {
        &self.stage_times
    }

    /// Test hook (for the GPU fault tests): destroy the GPU device under this session and its
    /// model, as a driver reset or a removed GPU would; later runs fail with
    /// [`crate::Error::DeviceLost`]. Does nothing on the CPU backend.
    #[doc(hidden)]
    pub fn lose_device_for_testing(&self) {
        self.exec.lose_device();
    }
}

/// Append one scene's output `scene` (leading axis: one scene's rows) to `joined`, which grows
/// to `batch` scenes.
fn join_scene(joined: &mut Option<Array>, scene: Array, batch: usize) {
    match joined {
        None => {
            let mut shape = scene.shape.clone();
            shape[0] *= batch;
            let mut data = Vec::with_capacity(shape.iter().product());
            data.extend_from_slice(&scene.data);
            *joined = Some(Array { shape, data });
        }
        Some(j) => j.data.extend_from_slice(&scene.data),
    }
}

fn check_batch(batch: usize) -> Result<()> {
    if batch == 0 {
        return Err(Error::input(crate::io::OGM, "batch size 0"));
    }
    Ok(())
}

/// The batch size of `inputs`, after checking that `input.ogm` has the rank to say it.
fn checked_batch(inputs: &Inputs) -> Result<usize> {
    let s = &inputs.ogm.shape;
    if s.len() != 4 {
        return Err(Error::input(crate::io::OGM, format!("shape {s:?}, expected [B,G,G,{}]", crate::config::dims::STEPS)));
    }
    check_batch(s[0])?;
    Ok(s[0])
}

/// Check `inputs` against the graph's declared inputs (shape, finiteness) and return them in
/// the graph's input order. Every error names the tensor.
fn validate_inputs<'a>(graph: &Graph, preset: Preset, inputs: &'a Inputs) -> Result<Vec<&'a Array>> {
    let grid = inputs.ogm.shape[1];
    if grid != preset.grid() || inputs.ogm.shape[2] != grid {
        return Err(Error::input(
            crate::io::OGM,
            format!(
                "grid {}x{} does not fit preset `{preset}`, which needs {2}x{2}",
                inputs.ogm.shape[1],
                inputs.ogm.shape[2],
                preset.grid()
            ),
        ));
    }
    let mut feeds = Vec::with_capacity(graph.inputs.len());
    for (name, t) in &graph.inputs {
        let arr = inputs.by_name(name).ok_or_else(|| Error::input(name, "missing"))?;
        let want = &graph.tensor(*t).shape;
        if &arr.shape != want {
            let problem = if arr.shape.len() == want.len() && arr.shape.first() != want.first() {
                format!("batch size {} differs from `{}`'s {}", arr.shape[0], crate::io::OGM, want[0])
            } else {
                format!("shape {:?}, expected {want:?}", arr.shape)
            };
            return Err(Error::input(name, problem));
        }
        if arr.data.len() != arr.shape.iter().product::<usize>() {
            return Err(Error::input(name, format!("{} values for shape {:?}", arr.data.len(), arr.shape)));
        }
        crate::tensors::check_finite(name, arr).map_err(Error::into_input)?;
        feeds.push(arr);
    }
    Ok(feeds)
}
