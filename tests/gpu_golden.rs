//! The whole model on the GPU against every golden case (relative L2 < 1e-5 and max abs < 1e-3
//! on the logits; case 1 also every intermediate), batch 2 = two batch-1 runs, and one loaded plan run twice on two different
//! inputs. Runs on any wgpu adapter; in CI that is Mesa's lavapipe (WGPU_BACKEND=vulkan).
//! Without an adapter these tests fail with a message saying how to get one.

mod common;

use strajnet::tensors::{Array, TensorFile};
use strajnet::{Backend, Inputs, Model, ModelOptions, Preset, RunOptions, Session};

const REL_L2: f64 = 1e-5;
const MAX_ABS: f64 = 1e-3;

fn executor(preset: Preset, seed: u64) -> Session {
    gpu_model(preset, seed).session().unwrap()
}

fn gpu_model(preset: Preset, seed: u64) -> Model {
    let w = strajnet::weights::Weights::deterministic(preset, seed);
    let opts = ModelOptions { backend: Backend::Gpu, ..Default::default() };
    Model::load(w, &opts).unwrap_or_else(|e| {
        panic!(
            "no usable GPU adapter for the GPU tests: {e}\n\
             Install Mesa's Vulkan driver (apt-get install mesa-vulkan-drivers) and run with WGPU_BACKEND=vulkan."
        )
    })
}

/// (relative L2, max abs) of `got` against `want`, as `strajnet compare` and `--check` compute them.
fn errors(got: &[f32], want: &[f32]) -> (f64, f64) {
    let (rel, max_abs, _) = strajnet::testing::error_stats(got, want);
    (rel, max_abs)
}

/// Run `case` on `exec`, check it against the golden logits and return the full logits.
fn check_case(exec: &mut Session, case: usize) -> Array {
    let c = common::case(case);
    let t = std::time::Instant::now();
    let out = exec.run(&c.inputs).unwrap();
    assert_golden(&c.file, case, &out.logits, t.elapsed().as_secs_f64(), &exec.model().describe());
    out.logits
}

fn assert_golden(f: &TensorFile, case: usize, logits: &Array, secs: f64, device: &str) {
    let (want, got) = common::golden_logits(f, logits);
    let (rel, mx) = errors(&got, &want);
    println!("case-{case} ({}): relative L2 {rel:.3e}, max abs {mx:.3e}, {secs:.1} s on {device}", f.meta("preset").unwrap());
    assert!(got.iter().all(|v| v.is_finite()), "case-{case}: non-finite logits");
    assert!(
        rel < REL_L2 && mx < MAX_ABS,
        "case-{case}: relative L2 {rel:.3e} (limit {REL_L2:e}), max abs {mx:.3e} (limit {MAX_ABS:e})"
    );
}

/// Case 1 with `RunOptions { intermediates: true }`: the logits and all 27 MODEL.md section 14
/// intermediates against the golden ones (full or cropped, compared by `strajnet::compare`).
fn check_case_1_with_intermediates(exec: &mut Session) -> Array {
    let c = common::case(1);
    let t = std::time::Instant::now();
    let out = exec.run_with(&c.inputs, &RunOptions { intermediates: true, ..Default::default() }).unwrap();
    assert_golden(&c.file, 1, &out.logits, t.elapsed().as_secs_f64(), &exec.model().describe());
    let inter = TensorFile::open(common::golden("inter/case-1-inter.safetensors.gz")).unwrap();
    let ours = common::outputs_file(&out);
    let cmp = strajnet::testing::compare_files(&ours, &inter).unwrap();
    assert_eq!(cmp.len(), inter.tensors.len(), "every golden intermediate has a GPU counterpart");
    for x in &cmp {
        println!("  {:40} rel L2 {:.3e}  max abs {:.3e}", x.name, x.rel_l2, x.max_abs);
    }
    let bad: Vec<_> = cmp
        .iter()
        .filter(|x| x.rel_l2.is_nan() || x.rel_l2 >= REL_L2)
        .map(|x| format!("{} ({:.3e})", x.name, x.rel_l2))
        .collect();
    assert!(bad.is_empty(), "intermediates above {REL_L2:e}: {bad:?}");
    out.logits
}

/// Cases 1 and 2 share preset and weights: one loaded plan runs both (the replay test: each
/// run gets its own correct output, nothing stale or aliased); two threads with their own
/// sessions on the same model then run case 2 at once and must give bitwise the logits of the
/// single-threaded run (two, not more: each pass takes minutes on lavapipe, and two sessions at
/// once already share the model's device, queue and weights); then the first session's plan
/// at batch 2 on both inputs must give the two batch-1 results.
#[test]
fn paper_cases_replay_threads_and_batch2() {
    let model = gpu_model(Preset::Paper, 1);
    let mut exec = model.session().unwrap();
    let one = check_case_1_with_intermediates(&mut exec);
    let two = check_case(&mut exec, 2);
    assert_ne!(one.data, two.data, "two different scenes gave identical logits");

    let inputs = std::sync::Arc::new(common::case(2).inputs);
    let threads: Vec<_> = (0..2)
        .map(|_| {
            let (model, inputs) = (model.clone(), inputs.clone());
            std::thread::spawn(move || model.session().and_then(|mut s| s.run(&inputs)).map(|o| o.logits.data))
        })
        .collect();
    for (t, h) in threads.into_iter().enumerate() {
        let got = h.join().expect("thread panicked").unwrap();
        assert!(got == two.data, "thread {t}: not bitwise equal to the single-threaded run");
    }

    let both = Inputs::concat(&[common::case(1).inputs, common::case(2).inputs]).unwrap();
    let t = std::time::Instant::now();
    let out = exec.run(&both).unwrap();
    let secs = t.elapsed().as_secs_f64();
    assert_eq!(out.logits.shape[0], 2);
    println!("batch 2: {secs:.1} s");
    for (i, single) in [one, two].iter().enumerate() {
        let item = out.logits.item(i);
        let (rel, mx) = errors(&item.data, &single.data);
        println!("batch 2 item {i} vs batch 1: relative L2 {rel:.3e}, max abs {mx:.3e}");
        assert!(rel < 1e-6 && mx < 1e-5, "batch item {i} differs from its batch-1 run: rel {rel:.3e}, max {mx:.3e}");
    }
}

#[test]
fn other_golden_cases() {
    for case in [3, 4, 5] {
        let c = common::case(case);
        let mut exec = executor(c.preset, c.seed);
        check_case(&mut exec, case);
    }
}
