//! The embedding API: one shared `Model`, sessions on several threads, every backend choice,
//! typed errors a caller can match, and activation memory known before the first run.

mod common;
use common::*;
use std::sync::Arc;
use strajnet::{Backend, CpuBatch, Error, Inputs, Model, ModelOptions, Preset, RunOptions, Weights};

fn load(backend: Backend) -> strajnet::Result<Model> {
    Model::load(Weights::deterministic(Preset::Paper, 1), &ModelOptions { backend, ..Default::default() })
}

fn gpu_model() -> Model {
    load(Backend::Gpu).unwrap_or_else(|e| {
        panic!(
            "no usable GPU adapter for the GPU tests: {e}\n\
             Install Mesa's Vulkan driver (apt-get install mesa-vulkan-drivers) and run with WGPU_BACKEND=vulkan."
        )
    })
}

#[test]
fn model_and_session_are_send_and_sync_where_they_should_be() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>() {}
    send_sync::<Model>();
    send::<strajnet::Session>();
}

/// Four threads, each with its own session on one shared model, give outputs bitwise equal to
/// a single-threaded run. Thread `t` runs `scenes[t % n]`, `runs` times; the sessions run at the
/// same time. Returns the single-threaded logits.
fn threads_match_single_thread(model: &Model, scenes: &[Inputs], runs: usize) -> Vec<Vec<f32>> {
    let mut single = model.session().unwrap();
    let want: Vec<Vec<f32>> = scenes.iter().map(|x| single.run(x).unwrap().logits.data).collect();
    drop(single);
    let scenes = Arc::new(scenes.to_vec());
    let handles: Vec<_> = (0..4)
        .map(|t| {
            let (model, scenes) = (model.clone(), scenes.clone());
            std::thread::spawn(move || {
                let mut s = model.session().unwrap();
                let i = t % scenes.len();
                (0..runs).map(|_| (i, s.run(&scenes[i]).unwrap().logits.data)).collect::<Vec<_>>()
            })
        })
        .collect();
    for (t, h) in handles.into_iter().enumerate() {
        for (i, got) in h.join().expect("thread panicked") {
            assert!(got == want[i], "thread {t}, scene {i}: not bitwise equal to the single-threaded run");
        }
    }
    want
}

#[test]
fn four_cpu_threads_share_one_model() {
    let model = Model::load(
        Weights::deterministic(Preset::Paper, 1),
        &ModelOptions { backend: Backend::Cpu, threads: Some(2), ..Default::default() },
    )
    .unwrap();
    threads_match_single_thread(&model, &[case(1).inputs, case(2).inputs], 2);
}

/// `Backend::Gpu` through the public API: the model loads on an adapter with its one-time costs
/// and describes it. (Its outputs against the golden cases, and four threads with their own
/// sessions on one GPU model bitwise equal to a single-threaded run, are in
/// `tests/gpu_golden.rs`, where the single-threaded run is one the golden checks make anyway: on
/// lavapipe every pass takes half a minute.)
#[test]
fn backend_gpu_loads_a_gpu_model() {
    let model = gpu_model();
    assert!(model.is_gpu() && model.load_times().is_some());
    assert!(model.describe().starts_with("gpu"), "{}", model.describe());
    println!("{}", model.describe());
    drop(model.session().unwrap());
}

/// `Auto` takes a hardware GPU when there is one, else the CPU; a software adapter only when
/// the adapter options name it. On a machine with only lavapipe the default goes to the CPU.
#[test]
fn backend_auto_prefers_hardware_and_falls_back_to_the_cpu() {
    let model = load(Backend::Auto).unwrap();
    let d = model.describe();
    println!("auto: {d}");
    if model.is_gpu() {
        assert!(!d.contains("software"), "auto chose a software adapter without being asked: {d}");
    } else {
        assert!(d.starts_with("cpu"));
    }
    // Naming the adapter's API makes a software adapter eligible (as WGPU_BACKEND does).
    let named = Model::load(
        Weights::deterministic(Preset::Paper, 1),
        &ModelOptions {
            backend: Backend::Auto,
            adapter: strajnet::AdapterOptions { backends: Some("vulkan".into()), name: None },
            ..Default::default()
        },
    );
    if let Ok(m) = named {
        println!("auto with vulkan named: {}", m.describe());
        assert!(m.is_gpu());
    }
}

#[test]
fn errors_are_typed() {
    let no_such = Model::load(
        Weights::deterministic(Preset::Paper, 1),
        &ModelOptions {
            backend: Backend::Gpu,
            adapter: strajnet::AdapterOptions { backends: None, name: Some("no adapter has this name".into()) },
            ..Default::default()
        },
    );
    assert!(matches!(no_such, Err(Error::NoAdapter(_))), "{no_such:?}");

    let model = load(Backend::Cpu).unwrap();
    let mut s = model.session().unwrap();
    // A wrongly shaped input built through the library: an error naming it, not a panic.
    let mut x = case(1).inputs;
    x.actors = strajnet::tensors::Array::zeros(&[1, 48, 11, 7]);
    match s.run(&x) {
        Err(Error::Input { tensor, problem }) => {
            assert_eq!(tensor, "input.actors");
            assert!(problem.contains("[1, 48, 11, 7]"), "{problem}");
        }
        other => panic!("expected an input error, got {other:?}"),
    }
    let mut x = case(1).inputs;
    x.vec_flow.data[17] = f32::NAN;
    assert!(matches!(s.run(&x), Err(Error::Input { tensor, .. }) if tensor == "input.vec_flow"));
    let mut x = case(1).inputs;
    x.occl_actors.shape[0] = 2;
    assert!(matches!(s.run(&x), Err(Error::Input { tensor, .. }) if tensor == "input.occl_actors"));
    let mut x = case(1).inputs;
    x.ogm.shape = vec![1, 256, 256];
    assert!(matches!(s.run(&x), Err(Error::Input { tensor, .. }) if tensor == "input.ogm"));
    // The session still works after refusing bad inputs.
    assert!(s.run(&case(2).inputs).is_ok());

    match Inputs::open("/nonexistent/scene.safetensors") {
        Err(Error::Io { path, .. }) => assert_eq!(path, "/nonexistent/scene.safetensors"),
        other => panic!("expected an I/O error, got {other:?}"),
    }
}

/// The CPU session's activation memory is fixed by its plan: known before the first run and the
/// same after many runs; intermediates keep more tensors alive; a batch run scene by scene (the
/// default) needs one scene's, a whole-batch pass more.
#[test]
fn cpu_activation_memory_is_known_before_the_first_run() {
    let model = load(Backend::Cpu).unwrap();
    let plain = model.activation_bytes(1, false).unwrap();
    let inter = model.activation_bytes(1, true).unwrap();
    let batch2 = model.activation_bytes(2, false).unwrap();
    let whole = Model::load(
        Weights::deterministic(Preset::Paper, 1),
        &ModelOptions { backend: Backend::Cpu, cpu_batch: CpuBatch::Whole, ..Default::default() },
    )
    .unwrap();
    let whole2 = whole.activation_bytes(2, false).unwrap();
    println!("paper activation bytes: batch 1 {plain}, with intermediates {inter}, batch 2 {batch2} (whole pass {whole2})");
    assert!(plain > 0 && inter > plain && batch2 == plain && whole2 > plain);
    assert_eq!(whole.activation_bytes(1, false).unwrap(), plain);
    let mut s = model.session().unwrap();
    let c = case(1);
    let a = s.run(&c.inputs).unwrap();
    let b = s.run_with(&c.inputs, &RunOptions { intermediates: true, profile: true }).unwrap();
    assert_eq!(a.logits.data, b.logits.data, "capturing intermediates does not change the output");
    assert_eq!(b.intermediates.len(), 27);
    let stages = s.stage_times();
    assert!(stages.iter().any(|st| st.stage == "decoder.up3"), "{stages:?}");
    let flops: u64 = stages.iter().map(|s| s.flops).sum();
    assert_eq!(flops, strajnet::model::build(Preset::Paper, 1).total_flops());
    let model_flops: u64 = stages.iter().map(|s| s.model_flops).sum();
    assert_eq!(strajnet::model::Flops { model: model_flops, executed: flops }, model.flops(1).unwrap());
    let per_stage: u64 = model.stage_flops(1).unwrap().iter().map(|(_, f)| f.model).sum();
    assert_eq!(per_stage, model_flops);
    // A batch of two run scene by scene reports the batch's stages: the FLOPs of the batch-2
    // graph, summed over the two passes.
    let two = Inputs::concat(&[c.inputs.clone(), case(2).inputs]).unwrap();
    s.run_with(&two, &RunOptions { intermediates: false, profile: true }).unwrap();
    let flops2: u64 = s.stage_times().iter().map(|s| s.flops).sum();
    assert_eq!(flops2, model.flops(2).unwrap().executed);
}
