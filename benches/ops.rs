//! Criterion benchmarks over the op-case table (`strajnet::testing::ops`): every case on the
//! first GPU adapter in its default variant (upload, dispatch and read-back of one small graph)
//! and on the CPU path. `cargo bench --bench ops`; `cargo bench --bench ops -- dense` for one
//! family. On a software adapter these are correctness-scale timings, not GPU figures.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use strajnet::testing::ops::{cases, cpu_reference, OpDevice, DEFAULT_SEED};

fn ops(c: &mut Criterion) {
    let device = OpDevice::all().ok().and_then(|d| d.into_iter().next());
    match &device {
        Some(d) => eprintln!("GPU: {}", d.describe()),
        None => eprintln!("no GPU adapter: CPU only"),
    }
    for case in cases() {
        if case.name().contains("too big") {
            continue;
        }
        let inputs = case.inputs(DEFAULT_SEED);
        let mut group = c.benchmark_group(format!("ops/{}", case.family()));
        group.throughput(Throughput::Elements(case.flops().max(1)));
        group.bench_function(format!("{} cpu", case.name()), |b| b.iter(|| cpu_reference(&case, &inputs).unwrap()));
        if let Some(d) = &device {
            let v = d.variants()[0];
            group.bench_function(format!("{} gpu", case.name()), |b| b.iter(|| d.run(&case, v, &inputs).unwrap()));
        }
        group.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).warm_up_time(std::time::Duration::from_millis(200)).measurement_time(std::time::Duration::from_secs(1));
    targets = ops
}
criterion_main!(benches);
