//! The CPU path against the golden cases computed by the authors' TensorFlow code, with every
//! CPU kernel set this machine runs (AVX-512, AVX2 + FMA, the `gemm` crate fallback).

mod common;
use common::*;
use strajnet::tensors::TensorFile;
use strajnet::testing::compare_files;
use strajnet::{CpuBatch, CpuKernels, Inputs, RunOptions, Session};

/// A CPU session with the kernel set `kernels`.
fn cpu_session(c: &Case, kernels: CpuKernels) -> Session {
    cpu_session_batching(c, kernels, CpuBatch::PerScene)
}

/// A CPU session with the kernel set `kernels` that runs batches as `batching` says.
fn cpu_session_batching(c: &Case, kernels: CpuKernels, batching: CpuBatch) -> Session {
    let opts = strajnet::ModelOptions {
        backend: strajnet::Backend::Cpu,
        cpu_kernels: kernels,
        cpu_batch: batching,
        ..Default::default()
    };
    let model = strajnet::Model::load(weights(c), &opts).expect("model loads");
    assert_eq!(model.cpu_kernels(), Some(kernels), "the model runs the kernel set asked for");
    model.session().expect("session opens")
}

fn run_case(i: usize) {
    let c = case(i);
    for kernels in CpuKernels::supported() {
        let mut e = cpu_session(&c, kernels);
        let t = std::time::Instant::now();
        let o = e.run(&c.inputs).unwrap();
        let cmp = logits_error(&o, &c);
        println!(
            "{} ({}, {kernels} kernels): logits rel L2 {:.3e}, max abs {:.3e} at {:?} [{:?}] in {:?}",
            c.name,
            c.preset,
            cmp.rel_l2,
            cmp.max_abs,
            cmp.worst,
            cmp.window,
            t.elapsed()
        );
        assert!(
            cmp.within(REL_TOL, ABS_TOL),
            "{} ({kernels} kernels): logits rel L2 {:.3e} / max abs {:.3e} exceed {REL_TOL:e} / {ABS_TOL:e}",
            c.name,
            cmp.rel_l2,
            cmp.max_abs
        );
    }
}

/// Every kernel set the CPU runs is tested: the fallback everywhere, AVX2 + FMA and AVX-512
/// where the CPU has them (the CI machine has at least AVX2).
#[test]
fn kernel_sets_of_this_cpu() {
    let sets = CpuKernels::supported();
    println!("CPU kernel sets on this machine: {sets:?}");
    assert_eq!(sets.last(), Some(&CpuKernels::Fallback));
    assert!(!sets.contains(&CpuKernels::Auto));
    for k in [CpuKernels::Avx512, CpuKernels::Avx2] {
        let opts = strajnet::ModelOptions { backend: strajnet::Backend::Cpu, cpu_kernels: k, ..Default::default() };
        let loaded = strajnet::Model::load(strajnet::Weights::deterministic(strajnet::Preset::Paper, 1), &opts);
        match loaded {
            Ok(m) => assert!(sets.contains(&k) && m.describe().contains(if k == CpuKernels::Avx2 { "AVX2" } else { "AVX-512" })),
            Err(e) => assert!(!sets.contains(&k) && e.to_string().contains(k.name()), "{e}"),
        }
    }
}

#[test]
fn case_1_paper_busy_full_logits() {
    run_case(1);
}
#[test]
fn case_2_paper_empty_scene() {
    run_case(2);
}
#[test]
fn case_3_challenge_busy() {
    run_case(3);
}
#[test]
fn case_4_challenge_busy() {
    run_case(4);
}
#[test]
fn case_5_paper_busy() {
    run_case(5);
}

/// Every intermediate of case 1 (MODEL.md section 14), in data-flow order, so that a mismatch
/// names the first section that diverges.
#[test]
fn case_1_intermediates() {
    let c = case(1);
    let inter = TensorFile::open(golden("inter/case-1-inter.safetensors.gz")).unwrap();
    for kernels in CpuKernels::supported() {
        let mut e = cpu_session(&c, kernels);
        let o = e.run_with(&c.inputs, &RunOptions { intermediates: true, ..Default::default() }).unwrap();
        let ours = outputs_file(&o);
        let cmp = compare_files(&ours, &inter).unwrap();
        assert_eq!(cmp.len(), inter.tensors.len(), "every golden intermediate has a counterpart");
        let mut first_bad = None;
        for x in &cmp {
            println!("{kernels}: {:40} rel L2 {:.3e}  max abs {:.3e}  {:?}", x.name, x.rel_l2, x.max_abs, x.window);
            if x.rel_l2 >= REL_TOL && first_bad.is_none() {
                first_bad = Some(x.name.clone());
            }
        }
        assert!(first_bad.is_none(), "{kernels} kernels: first diverging intermediate: {first_bad:?}");
    }
}

/// Two different cases stacked into a batch of 2 equal the two batch-1 runs, both as one pass
/// over the batch and scene by scene (the default); scene by scene, the logits are bitwise those
/// of the single runs and the intermediates are joined in the whole pass's layout.
#[test]
fn batch_of_two_equals_two_single_runs() {
    let (c1, c5) = (case(1), case(5));
    let both = Inputs::concat(&[c1.inputs.clone(), c5.inputs.clone()]).unwrap();
    let with_inter = RunOptions { intermediates: true, ..Default::default() };
    for kernels in CpuKernels::supported() {
        // Case 5 uses weights seed 4; run both scenes with case 1's weights.
        let mut whole = cpu_session_batching(&c1, kernels, CpuBatch::Whole);
        let mut per_scene = cpu_session_batching(&c1, kernels, CpuBatch::PerScene);
        let ow = whole.run_with(&both, &with_inter).unwrap();
        let op = per_scene.run_with(&both, &with_inter).unwrap();
        for (i, c) in [&c1, &c5].into_iter().enumerate() {
            let single = whole.run(&c.inputs).unwrap();
            let item = ow.logits.item(i);
            let cmp = strajnet::testing::errors("logits", &item, &single.logits.item(0)).unwrap();
            println!("{kernels}: batch item {i}: rel L2 {:.3e} max abs {:.3e}", cmp.rel_l2, cmp.max_abs);
            assert!(cmp.rel_l2 < 1e-6 && cmp.max_abs < 1e-4, "{kernels} kernels: batch item {i} differs from its single run");
            assert!(op.logits.item(i).data == single.logits.item(0).data, "{kernels}: scene {i} run in a batch differs");
        }
        assert_eq!(op.logits.shape, ow.logits.shape);
        assert_eq!(op.intermediates.len(), ow.intermediates.len());
        assert!(!ow.intermediates.is_empty());
        for (name, w) in &ow.intermediates {
            let p = &op.intermediates[name];
            assert_eq!(p.shape, w.shape, "{kernels}: {name}");
            let cmp = strajnet::testing::errors(name, p, w).unwrap();
            assert!(cmp.rel_l2 < 1e-6, "{kernels}: {name} scene by scene vs whole batch: rel L2 {:.3e}", cmp.rel_l2);
        }
    }
}
