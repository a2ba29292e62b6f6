//! The GPU path with f16 storage (`Precision::F16`: weights and activations stored as f16,
//! accumulation, norms and softmax in f32) against the golden TensorFlow logits: every case
//! within relative L2 1e-2, with the errors of the logits and of the sigmoid occupancies
//! printed per case; and the seven occupancy-flow metrics of f16 and f32 predictions on the
//! golden scene records (printed; `--ignored`, it runs six forward passes).

mod common;

use strajnet::io::sigmoid;
use strajnet::metrics::{self, Metric};
use strajnet::{Backend, Model, ModelOptions, Precision, Preset};

fn model(preset: Preset, seed: u64, precision: Precision) -> Model {
    let w = strajnet::weights::Weights::deterministic(preset, seed);
    Model::load(w, &ModelOptions { backend: Backend::Gpu, precision, ..Default::default() }).unwrap_or_else(|e| {
        panic!(
            "no usable GPU adapter with f16 shaders for the GPU tests: {e}\n\
             Install Mesa's Vulkan driver (apt-get install mesa-vulkan-drivers) and run with WGPU_BACKEND=vulkan."
        )
    })
}

/// The sigmoid of the occupancy channels (4k + 0, 4k + 1) of logits laid out `[.., 32]`.
fn occupancies(logits: &[f32]) -> Vec<f32> {
    logits.iter().enumerate().filter(|(i, _)| i % 4 < 2).map(|(_, &v)| sigmoid(v)).collect()
}

/// Golden case 2 (paper preset) in f16: the check CI runs (one forward pass on lavapipe).
#[test]
fn f16_logits_within_1e_2_of_golden_case_2() {
    f16_table(&[2]);
}

/// Every golden case in f16, with the table of docs/gpu.md.
#[test]
#[ignore = "five forward passes on the GPU (about 3 minutes on lavapipe); run with --ignored"]
fn f16_logits_within_1e_2_of_every_golden_case() {
    f16_table(&[1, 2, 3, 4, 5]);
}

fn f16_table(cases: &[usize]) {
    let mut models: Vec<((Preset, u64), Model)> = vec![];
    println!("| case | preset | logits rel L2 | logits max abs | occupancies rel L2 | occupancies max abs |");
    println!("|---|---|---|---|---|---|");
    let mut bad = vec![];
    for &case in cases {
        let common::Case { file, preset, seed, inputs, .. } = common::case(case);
        if !models.iter().any(|(k, _)| *k == (preset, seed)) {
            models.push(((preset, seed), model(preset, seed, Precision::F16)));
        }
        let m = &models.iter().find(|(k, _)| *k == (preset, seed)).unwrap().1;
        let out = m.session().unwrap().run(&inputs).unwrap();
        let (want, got) = common::golden_logits(&file, &out.logits);
        assert!(got.iter().all(|v| v.is_finite()), "case-{case}: non-finite logits");
        let (rel, mx, _) = strajnet::testing::error_stats(&got, &want);
        let (orel, omx, _) = strajnet::testing::error_stats(&occupancies(&got), &occupancies(&want));
        println!("| {case} | {preset} | {rel:.2e} | {mx:.2e} | {orel:.2e} | {omx:.2e} |");
        if rel.is_nan() || rel >= 1e-2 {
            bad.push(format!("case-{case}: relative L2 {rel:.3e}"));
        }
    }
    assert!(bad.is_empty(), "f16 logits beyond relative L2 1e-2: {bad:?}");
}

/// The seven metrics of f32 and f16 predictions (paper preset, deterministic weights, seed 1)
/// on the golden scene records (`tests/golden/scenes/womd-synth.tfrecord.gz` through the scene
/// pipeline, whose truth equals Waymo's grids), against the records' truth.
#[test]
#[ignore = "six forward passes on the GPU; run with --ignored"]
fn f16_metrics_beside_f32_on_the_golden_scenes() {
    let path = common::golden("scenes/womd-synth.tfrecord.gz");
    let models = [model(Preset::Paper, 1, Precision::F32), model(Preset::Paper, 1, Precision::F16)];
    println!("| record | metric | f32 | f16 | f16 - f32 |");
    println!("|---|---|---|---|---|");
    for (i, sample) in strajnet::scene::samples(&path, Preset::Paper).unwrap().enumerate() {
        let sample = sample.unwrap();
        let t = &sample.truth;
        let truth = metrics::Truth {
            observed_occupancy: &t.observed_occupancy.data,
            occluded_occupancy: &t.occluded_occupancy.data,
            flow_origin_occupancy: &t.flow_origin_occupancy.data,
            flow: &t.flow.data,
        };
        let mut vals = vec![];
        for m in &models {
            let out = m.session().unwrap().run(&sample.inputs).unwrap();
            let (obs, occ, flow) = (out.observed_occupancy(), out.occluded_occupancy(), out.flow());
            let pred = metrics::Prediction { observed_occupancy: &obs.data, occluded_occupancy: &occ.data, flow: &flow.data };
            vals.push(metrics::scene_metrics(&pred, &truth, 8, 256, 256).unwrap());
        }
        for m in Metric::ALL {
            let (a, b) = (vals[0].get(m), vals[1].get(m));
            println!("| {i} | {} | {a:.6} | {b:.6} | {:+.2e} |", m.name(), b - a);
        }
    }
}
