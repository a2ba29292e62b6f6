//! CPU forward-pass latency: the whole model for both presets at batch 1, and each stage of the
//! model (`encoder.stage1`, `decoder.up2`, ...) on its own, on the golden scenes.
//!
//! `cargo bench --bench forward` (criterion, 10 samples each).

use criterion::{criterion_group, criterion_main, Criterion};
use std::path::Path;
use strajnet::tensors::TensorFile;
use strajnet::testing::StageRunner;
use strajnet::weights::Weights;
use strajnet::{Backend, Inputs, Model, ModelOptions, Preset};

fn inputs(case: &str) -> Inputs {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(case);
    Inputs::from_file(&TensorFile::open(p).unwrap()).unwrap()
}

fn scene(preset: Preset) -> Inputs {
    inputs(if preset == Preset::Paper { "case-1.safetensors.gz" } else { "case-3.safetensors.gz" })
}

fn cpu_model(preset: Preset) -> Model {
    Model::load(Weights::deterministic(preset, 1), &ModelOptions { backend: Backend::Cpu, ..Default::default() }).unwrap()
}

fn whole_model(c: &mut Criterion) {
    let mut g = c.benchmark_group("cpu_forward");
    g.sample_size(10);
    for preset in Preset::ALL {
        let x = scene(preset);
        let mut s = cpu_model(preset).session().unwrap();
        g.bench_function(preset.name(), |b| b.iter(|| s.run(&x).unwrap()));
    }
    g.finish();
}

/// Each stage alone, on the tensors it reads in a full run of the scene.
fn per_stage(c: &mut Criterion) {
    for preset in Preset::ALL {
        let mut stages = StageRunner::all(&cpu_model(preset), &scene(preset)).unwrap();
        let mut g = c.benchmark_group(format!("cpu_stage_{}", preset.name()));
        g.sample_size(10);
        for st in &mut stages {
            let name = st.name().to_string();
            g.bench_function(&name, |b| b.iter(|| std::hint::black_box(st.run().unwrap())));
        }
        g.finish();
    }
}

criterion_group!(benches, whole_model, per_stage);
criterion_main!(benches);
