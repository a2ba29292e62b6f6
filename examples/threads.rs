//! One model shared by several threads, each with its own session.
//!
//! ```sh
//! cargo run --release --example threads -- [THREADS] [RUNS_PER_THREAD]
//! ```
//! A `Model` is immutable and `Send + Sync`; cloning it only bumps a reference count. A
//! `Session` holds one stream's activation memory and plans, so each thread opens its own. The
//! example checks that every thread's outputs equal a single-threaded run bit for bit.

use strajnet::{Backend, Inputs, Model, ModelOptions, Preset, Weights};

fn main() -> Result<(), strajnet::Error> {
    let mut args = std::env::args().skip(1);
    let threads: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(4);
    let runs: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(2);
    let inputs = Inputs::open(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/case-1.safetensors.gz"))?;
    // On the CPU each session runs its kernels on the model's thread pool (here one thread per
    // session, so that the sessions themselves run in parallel).
    let opts = ModelOptions { backend: Backend::Cpu, threads: Some(threads), ..Default::default() };
    let model = Model::load(Weights::deterministic(Preset::Paper, 1), &opts)?;
    let reference = model.session()?.run(&inputs)?.logits.data;

    let t = std::time::Instant::now();
    let handles: Vec<_> = (0..threads)
        .map(|i| {
            let (model, inputs) = (model.clone(), inputs.clone());
            std::thread::spawn(move || -> Result<Vec<Vec<f32>>, strajnet::Error> {
                let mut session = model.session()?;
                let out = (0..runs).map(|_| session.run(&inputs).map(|o| o.logits.data)).collect::<Result<_, _>>()?;
                eprintln!("thread {i}: {runs} run(s) done");
                Ok(out)
            })
        })
        .collect();
    for (i, h) in handles.into_iter().enumerate() {
        for logits in h.join().expect("a worker thread panicked")? {
            assert!(logits == reference, "thread {i}: outputs differ from the single-threaded run");
        }
    }
    let secs = t.elapsed().as_secs_f64();
    println!(
        "{threads} threads x {runs} runs on {}: {:.2} s, {:.2} scenes/s, all outputs bitwise equal to a single-threaded run",
        model.describe(),
        secs,
        (threads * runs) as f64 / secs
    );
    Ok(())
}
