//! Every case of the op-case table (`strajnet::testing::ops`) on every CPU kernel set this
//! machine runs, against an independent implementation on the same CPU (the own kernels against
//! the `gemm` crate fallback, the fallback against the best own set). Inputs use a fixed seed;
//! `STRAJNET_TEST_SEED=N` draws fresh ones.

use strajnet::testing::ops::{cases, cpu_check, DEFAULT_SEED};
use strajnet::CpuKernels;

fn seed() -> u64 {
    match std::env::var("STRAJNET_TEST_SEED").ok().and_then(|s| s.parse().ok()) {
        Some(s) => {
            println!("seed {s} (from STRAJNET_TEST_SEED)");
            s
        }
        None => DEFAULT_SEED,
    }
}

#[test]
fn op_cases_on_every_cpu_kernel_set() {
    let seed = seed();
    let mut failed = vec![];
    let mut ran = 0;
    for kernels in CpuKernels::supported() {
        for case in cases() {
            let r = cpu_check(&case, kernels, seed).unwrap_or_else(|e| panic!("{} ({kernels}): {e}", case.name()));
            println!("{kernels:<9} {:<48} {r}", case.name());
            ran += 1;
            if !r.passed {
                failed.push(format!("{} ({kernels}): {r}", case.name()));
            }
        }
    }
    assert!(ran >= cases().len(), "every case ran on at least one kernel set");
    assert!(failed.is_empty(), "seed {seed:#x}: {} case(s) failed:\n{}", failed.len(), failed.join("\n"));
}
