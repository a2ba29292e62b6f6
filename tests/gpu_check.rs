//! The `--check` debug mode: every step of the GPU plan against the CPU path on golden case 1.
//! (That a planted divergence is found at its first step is a unit test of `exec`, on two CPU
//! models with different weights.)

use strajnet::tensors::TensorFile;
use strajnet::weights::Weights;
use strajnet::{Backend, Inputs, Model, ModelOptions, Preset};

fn inputs() -> Inputs {
    let p = format!("{}/tests/golden/case-1.safetensors.gz", env!("CARGO_MANIFEST_DIR"));
    Inputs::from_file(&TensorFile::open(&p).unwrap()).unwrap()
}

#[test]
fn every_step_matches_the_cpu_path() {
    let w = Weights::deterministic(Preset::Paper, 1);
    let gpu = Model::load(w, &ModelOptions { backend: Backend::Gpu, ..Default::default() }).unwrap_or_else(|e| {
        panic!(
            "no usable GPU adapter for the GPU tests: {e}\n\
             Install Mesa's Vulkan driver (apt-get install mesa-vulkan-drivers) and run with WGPU_BACKEND=vulkan."
        )
    });
    let steps = gpu.compare_with_cpu(&inputs()).unwrap();
    let nodes = strajnet::plan_summary(&strajnet::PlanRequest::new(Preset::Paper, 1)).unwrap().nodes;
    assert_eq!(steps.len(), nodes, "every step was compared");
    let worst = steps.iter().max_by(|a, b| a.rel_l2.total_cmp(&b.rel_l2)).unwrap();
    println!("{} steps compared; worst: {worst}", steps.len());
    for s in steps.iter().filter(|s| s.tensor.starts_with("inter.")) {
        println!("  {s}");
    }
    let bad: Vec<_> = steps.iter().filter(|s| s.rel_l2.is_nan() || s.rel_l2 > 1e-4).collect();
    assert!(bad.is_empty(), "steps above 1e-4: {}", bad.iter().map(|s| s.to_string()).collect::<Vec<_>>().join("\n"));
}
