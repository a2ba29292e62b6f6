//! The `--check` debug mode: every step of the GPU plan against the CPU path on golden case 1,
//! and a planted divergence (CPU reference with other weights) found at the first step that
//! uses a weight, with its label.

use strajnet::gpu::check::{compare_steps, first_divergence};
use strajnet::gpu::GpuExecutor;
use strajnet::tensors::TensorFile;
use strajnet::weights::Weights;
use strajnet::{Inputs, Preset};

fn inputs() -> Inputs {
    let p = format!("{}/tests/golden/case-1.safetensors.gz", env!("CARGO_MANIFEST_DIR"));
    Inputs::from_file(&TensorFile::open(&p).unwrap()).unwrap()
}

fn executor(w: Weights) -> GpuExecutor {
    GpuExecutor::new(w, false).unwrap_or_else(|e| {
        panic!(
            "no usable GPU adapter for the GPU tests: {e}\n\
             Install Mesa's Vulkan driver (apt-get install mesa-vulkan-drivers) and run with WGPU_BACKEND=vulkan."
        )
    })
}

#[test]
fn every_step_matches_the_cpu_path() {
    let w = Weights::deterministic(Preset::Paper, 1);
    let mut gpu = executor(w.clone());
    let x = inputs();
    let steps = compare_steps(&mut gpu, &w, &x, 1e-4, false).unwrap();
    assert_eq!(steps.len(), gpu.plan().steps.len(), "every step was compared");
    let worst = steps.iter().max_by(|a, b| a.rel_l2.partial_cmp(&b.rel_l2).unwrap()).unwrap();
    println!("{} steps compared; worst: {worst}", steps.len());
    for s in steps.iter().filter(|s| s.tensor.starts_with("inter.")) {
        println!("  {s}");
    }
    let bad: Vec<_> = steps.iter().filter(|s| s.rel_l2 > 1e-4).collect();
    assert!(bad.is_empty(), "steps above 1e-4: {}", bad.iter().map(|s| s.to_string()).collect::<Vec<_>>().join("\n"));
}

#[test]
fn a_planted_divergence_is_found_with_its_label() {
    let mut gpu = executor(Weights::deterministic(Preset::Paper, 1));
    let other = Weights::deterministic(Preset::Paper, 2);
    let d = first_divergence(&mut gpu, &other, &inputs(), 1e-4).unwrap().expect("a divergence");
    println!("found: {d}");
    assert_eq!(d.label, "encoder.patch_embed.ogm", "the first step with a weight");
    assert_eq!(d.section, "4");
    assert!(d.rel_l2 > 1e-2);
}
