//! The CPU path against the golden cases computed by the authors' TensorFlow code.

mod common;
use common::*;
use strajnet::tensors::TensorFile;
use strajnet::testing::compare_files;
use strajnet::{Backend, Inputs, RunOptions};

fn run_case(i: usize) {
    let c = case(i);
    let mut e = session(weights(&c), Backend::Cpu);
    let t = std::time::Instant::now();
    let o = e.run(&c.inputs).unwrap();
    let cmp = logits_error(&o, &c);
    println!(
        "{} ({}): logits rel L2 {:.3e}, max abs {:.3e} at {:?} [{:?}] in {:?}",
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
        "{}: logits rel L2 {:.3e} / max abs {:.3e} exceed {REL_TOL:e} / {ABS_TOL:e}",
        c.name,
        cmp.rel_l2,
        cmp.max_abs
    );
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
    let mut e = session(weights(&c), Backend::Cpu);
    let o = e.run_with(&c.inputs, &RunOptions { intermediates: true, ..Default::default() }).unwrap();
    let ours = outputs_file(&o);
    let cmp = compare_files(&ours, &inter).unwrap();
    assert_eq!(cmp.len(), inter.tensors.len(), "every golden intermediate has a counterpart");
    let mut first_bad = None;
    for x in &cmp {
        println!("{:40} rel L2 {:.3e}  max abs {:.3e}  {:?}", x.name, x.rel_l2, x.max_abs, x.window);
        if x.rel_l2 >= REL_TOL && first_bad.is_none() {
            first_bad = Some(x.name.clone());
        }
    }
    assert!(first_bad.is_none(), "first diverging intermediate: {first_bad:?}");
}

/// Two different cases stacked into a batch of 2 equal the two batch-1 runs.
#[test]
fn batch_of_two_equals_two_single_runs() {
    let (c1, c5) = (case(1), case(5));
    // Case 5 uses weights seed 4; run both scenes with case 1's weights.
    let mut e = session(weights(&c1), Backend::Cpu);
    let both = Inputs::concat(&[c1.inputs.clone(), c5.inputs.clone()]).unwrap();
    let ob = e.run(&both).unwrap();
    for (i, c) in [&c1, &c5].into_iter().enumerate() {
        let single = e.run(&c.inputs).unwrap();
        let item = ob.logits.item(i);
        let cmp = strajnet::testing::errors("logits", &item, &single.logits.item(0)).unwrap();
        println!("batch item {i}: rel L2 {:.3e} max abs {:.3e}", cmp.rel_l2, cmp.max_abs);
        assert!(cmp.rel_l2 < 1e-6 && cmp.max_abs < 1e-4, "batch item {i} differs from its single run");
    }
}
