//! GPU faults are typed errors and the process goes on: a batch whose plan exceeds the
//! adapter's buffer limit ([`Error::DeviceLimits`]), device memory running out
//! ([`Error::OutOfMemory`], provoked on lavapipe, whose device memory is the process's, by
//! lowering the address-space limit for the one call), and the device destroyed under a
//! session ([`Error::DeviceLost`], through the test hook) — then a new model on a fresh device
//! gives golden case 1's logits. One test, so that the lowered limit meets no other test.
//! Runs on any wgpu adapter (lavapipe in CI, WGPU_BACKEND=vulkan).

mod common;

use strajnet::tensors::TensorFile;
use strajnet::{Backend, Error, Inputs, Model, ModelOptions, PlanRequest, Preset};

fn golden_case_1() -> TensorFile {
    TensorFile::open(format!("{}/tests/golden/case-1.safetensors.gz", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn gpu_model(preset: Preset, seed: u64) -> Model {
    let opts = ModelOptions { backend: Backend::Gpu, ..Default::default() };
    Model::load(strajnet::weights::Weights::deterministic(preset, seed), &opts)
        .unwrap_or_else(|e| panic!("no usable GPU adapter: {e}\nInstall mesa-vulkan-drivers and run with WGPU_BACKEND=vulkan."))
}

/// The adapter's largest buffer, in bytes (the first adapter, the one `Model::load` takes).
fn max_buffer() -> u64 {
    let adapters = strajnet::gpu_adapters(&strajnet::AdapterOptions::default());
    adapters.first().expect("an adapter").max_buffer
}

/// The largest buffer of the paper plan at `batch`, as planned for a software adapter (`None`
/// where the plan itself does not fit the 128 MiB binding limit).
fn largest_buffer(batch: usize) -> Option<u64> {
    let req = PlanRequest { software: true, ..PlanRequest::new(Preset::Paper, batch) };
    strajnet::plan_summary(&req).ok().map(|p| p.largest_buffer)
}

/// The largest power-of-two batch whose plan fits `max_buffer`, and the next, which does not.
fn batches_around(max_buffer: u64) -> (usize, usize) {
    let mut b = 1;
    while largest_buffer(b * 2).is_some_and(|l| l <= max_buffer) {
        b *= 2;
    }
    (b, b * 2)
}

fn address_space_limit() -> libc::rlimit {
    let mut r = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes one rlimit struct.
    assert_eq!(unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut r) }, 0);
    r
}

fn set_address_space_limit(r: libc::rlimit) {
    // SAFETY: setrlimit reads one rlimit struct; lowering and restoring the soft limit only.
    assert_eq!(unsafe { libc::setrlimit(libc::RLIMIT_AS, &r) }, 0);
}

/// The process's current address-space size in bytes (`VmSize`).
fn vm_size() -> u64 {
    common::proc_status_bytes("VmSize:")
}

#[test]
fn gpu_faults_are_typed_errors_and_a_fresh_model_works() {
    let f = golden_case_1();
    let seed: u64 = f.meta("weights_seed").unwrap().parse().unwrap();
    let inputs = Inputs::from_file(&f).unwrap();
    let model = gpu_model(Preset::Paper, seed);
    println!("adapter: {}", model.describe());
    let mut session = model.session().unwrap();

    // 1. A plan beyond the adapter's limits: a batch whose pool buffer exceeds its largest
    //    buffer (lavapipe: 2047 MiB), refused before anything is allocated.
    let (fits, too_big) = batches_around(max_buffer());
    println!("max buffer {} MiB: batch {fits} fits, batch {too_big} does not", max_buffer() >> 20);
    let big = Inputs::concat(&vec![inputs.clone(); too_big]).unwrap();
    match session.run(&big) {
        Err(Error::DeviceLimits(m)) => println!("batch {too_big}: DeviceLimits: {m}"),
        other => panic!("batch {too_big}: expected DeviceLimits, got {:?}", other.map(|_| ())),
    }
    drop(big);

    // 2. Out of device memory: lavapipe's device memory is host memory, so an address-space
    //    limit 1 GiB above what the process holds makes the plan's buffers (3 GiB at batch 16)
    //    fail to allocate. The limit is restored at once.
    let batch = fits.min(16);
    let many = Inputs::concat(&vec![inputs.clone(); batch]).unwrap();
    let saved = address_space_limit();
    set_address_space_limit(libc::rlimit { rlim_cur: vm_size() + (1 << 30), rlim_max: saved.rlim_max });
    let result = session.run(&many);
    set_address_space_limit(saved);
    match result {
        Err(Error::OutOfMemory(m)) => println!("batch {batch} under a lowered address-space limit: OutOfMemory: {m}"),
        other => panic!("batch {batch}: expected OutOfMemory, got {:?}", other.map(|_| ())),
    }
    drop(many);

    // 3. The device lost under a session: typed, for this session and for a new one.
    session.lose_device_for_testing();
    match session.run(&inputs) {
        Err(Error::DeviceLost(m)) => println!("after the device was destroyed: DeviceLost: {m}"),
        other => panic!("expected DeviceLost, got {:?}", other.map(|_| ())),
    }
    let again = model.session().and_then(|mut s| s.run(&inputs));
    assert!(matches!(again, Err(Error::DeviceLost(_))), "a new session on the lost device: {:?}", again.map(|_| ()));
    drop(session);
    drop(model);

    // 4. A new model on a fresh device works: golden case 1's logits.
    let model = gpu_model(Preset::Paper, seed);
    let out = model.session().unwrap().run(&inputs).unwrap();
    let (want, got) = strajnet::testing::golden_window(&f, "output.logits", &out.logits).unwrap();
    let (rel, max_abs, _) = strajnet::testing::error_stats(&got.data, &want.data);
    println!("fresh model after the faults: relative L2 {rel:.2e}, max abs {max_abs:.2e}");
    assert!(rel < 1e-5 && max_abs < 1e-3, "relative L2 {rel}, max abs {max_abs}");
}
