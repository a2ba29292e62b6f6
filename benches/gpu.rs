//! The GPU path beside the CPU path in one criterion run (paper preset, batch 1, synthetic
//! inputs). `cargo bench --bench gpu`; on a software adapter one GPU sample takes minutes.
//! `STRAJNET_BENCH_PRESET=challenge` benches the other preset.

use criterion::{criterion_group, criterion_main, Criterion};
use strajnet::config::{dims, Preset};
use strajnet::engine::{Backend, Engine};
use strajnet::gpu::GpuExecutor;
use strajnet::tensors::Array;
use strajnet::weights::Weights;
use strajnet::Inputs;

fn inputs(preset: Preset) -> Inputs {
    let mut s = 0x2545_F491_4F6C_DD1Du64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f32 / (1u64 << 53) as f32
    };
    let g = preset.grid();
    let mut arr = |shape: &[usize], f: &dyn Fn(f32) -> f32| {
        let n = shape.iter().product();
        Array::new(shape, (0..n).map(|_| f(next())).collect())
    };
    Inputs {
        ogm: arr(&[1, g, g, dims::STEPS], &|u| (u < 0.05) as u8 as f32),
        map_image: arr(&[1, dims::MAP, dims::MAP, 3], &|u| u - 0.5),
        vec_flow: arr(&[1, g, g, 2], &|u| (u - 0.5) * 4.0),
        actors: arr(&[1, dims::ACTORS, dims::STEPS, dims::FEATURES], &|u| {
            if u < 0.3 {
                0.0
            } else {
                u * 4.0 - 2.0
            }
        }),
        occl_actors: arr(&[1, dims::OCCL_ACTORS, dims::STEPS, dims::FEATURES], &|u| {
            if u < 0.5 {
                0.0
            } else {
                u * 4.0 - 2.0
            }
        }),
    }
}

fn forward(c: &mut Criterion) {
    let preset = match std::env::var("STRAJNET_BENCH_PRESET").as_deref() {
        Ok("challenge") => Preset::Challenge,
        _ => Preset::Paper,
    };
    let x = inputs(preset);
    let mut group = c.benchmark_group(format!("forward/{preset}"));
    let mut cpu = Engine::new(Weights::deterministic(preset, 1), Backend::Cpu).unwrap();
    group.bench_function("cpu", |b| b.iter(|| cpu.run(&x).unwrap()));
    match GpuExecutor::new(Weights::deterministic(preset, 1), false) {
        Ok(mut gpu) => {
            eprintln!("{}", gpu.describe());
            group.bench_function("gpu", |b| b.iter(|| gpu.run(&x, Default::default()).unwrap()));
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
