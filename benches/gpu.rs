//! The GPU path beside the CPU path in one criterion run (paper preset, batch 1, synthetic
//! inputs). `cargo bench --bench gpu`; on a software adapter one GPU sample takes minutes.
//! `STRAJNET_BENCH_PRESET=challenge` benches the other preset.

use criterion::{criterion_group, criterion_main, Criterion};
use strajnet::config::Preset;
use strajnet::weights::Weights;
use strajnet::{Backend, Model, ModelOptions};

fn model(preset: Preset, backend: Backend) -> strajnet::Result<Model> {
    Model::load(Weights::deterministic(preset, 1), &ModelOptions { backend, ..Default::default() })
}

fn forward(c: &mut Criterion) {
    let preset = match std::env::var("STRAJNET_BENCH_PRESET").as_deref() {
        Ok("challenge") => Preset::Challenge,
        _ => Preset::Paper,
    };
    let x = strajnet::Inputs::synthetic(preset, 1);
    let mut group = c.benchmark_group(format!("forward/{preset}"));
    let mut cpu = model(preset, Backend::Cpu).and_then(|m| m.session()).unwrap();
    group.bench_function("cpu", |b| b.iter(|| cpu.run(&x).unwrap()));
    match model(preset, Backend::Gpu) {
        Ok(gpu) => {
            eprintln!("{}", gpu.describe());
            let mut gpu = gpu.session().unwrap();
            group.bench_function("gpu", |b| b.iter(|| gpu.run(&x).unwrap()));
        }
        Err(e) => eprintln!("GPU path skipped: {e}"),
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = forward
}
criterion_main!(benches);
