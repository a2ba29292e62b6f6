//! What the C interface costs over the Rust API for one forward pass: the same inputs, the same
//! deterministic weights, the CPU backend, run N times each through
//! - `Session::run(&inputs)` (Rust, inputs already parsed),
//! - `Inputs::from_file` + `Session::run` (Rust, from the file's raw tensors, as a caller
//!   holding buffers would), and
//! - `strajnet_session_run` (the exported C function, the inputs as caller-owned
//!   `StrajnetTensor` buffers: checked, copied and parsed inside the call), then the logits
//!   read through `strajnet_session_output` (a view, no copy),
//!
//! interleaved (one of each per round, the order rotating), so that drift of the machine hits
//! all three alike. Prints the medians and checks that the logits are equal bit for bit.
//!
//! ```sh
//! cargo run --release --features capi --example c_overhead -- [ROUNDS] [INPUT]
//! ```

use std::ffi::CString;
use std::time::Instant;
use strajnet::capi::*;
use strajnet::tensors::TensorFile;
use strajnet::{Backend, Inputs, Model, ModelOptions, Preset, Weights};

fn check(status: StrajnetStatus, what: &str) {
    if status != STRAJNET_OK {
        let message = unsafe { std::ffi::CStr::from_ptr(strajnet_last_error()) };
        panic!("{what}: {}", message.to_string_lossy());
    }
}

fn median(mut ms: Vec<f64>) -> f64 {
    ms.sort_by(f64::total_cmp);
    let n = ms.len();
    if n % 2 == 1 {
        ms[n / 2]
    } else {
        (ms[n / 2 - 1] + ms[n / 2]) / 2.0
    }
}

fn main() -> Result<(), strajnet::Error> {
    let mut args = std::env::args().skip(1);
    let rounds: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(15);
    let path = args.next().unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/case-2.safetensors.gz").into());
    let file = TensorFile::open(&path)?;
    let inputs = Inputs::from_file(&file)?;

    let model =
        Model::load(Weights::deterministic(Preset::Paper, 1), &ModelOptions { backend: Backend::Cpu, ..Default::default() })?;
    let mut session = model.session()?;

    // The C side: its own model (same weights, same backend) and session, and the inputs as
    // caller buffers pointing into the file's bytes.
    let (mut c_model, mut c_session) = (std::ptr::null_mut(), std::ptr::null_mut());
    let names: Vec<CString> = file.tensors.keys().map(|k| CString::new(k.as_str()).unwrap()).collect();
    let tensors: Vec<StrajnetTensor> = file
        .tensors
        .values()
        .zip(&names)
        .map(|(t, name)| {
            let mut shape = [0usize; STRAJNET_MAX_RANK];
            shape[..t.shape.len()].copy_from_slice(&t.shape);
            let dtype = match t.dtype {
                strajnet::tensors::DType::F32 => STRAJNET_DTYPE_F32,
                strajnet::tensors::DType::F16 => STRAJNET_DTYPE_F16,
                strajnet::tensors::DType::U8 => STRAJNET_DTYPE_U8,
                d => panic!("unexpected dtype {d:?} in {path}"),
            };
            StrajnetTensor {
                name: name.as_ptr(),
                dtype,
                rank: t.shape.len(),
                shape,
                data: t.bytes.as_ptr().cast(),
                byte_len: t.bytes.len(),
            }
        })
        .collect();
    unsafe {
        let mut options = std::mem::zeroed();
        check(strajnet_model_options_default(&mut options), "options");
        options.backend = STRAJNET_BACKEND_CPU;
        check(strajnet_model_load(&options, &mut c_model), "strajnet_model_load");
        check(strajnet_session_new(c_model, &mut c_session), "strajnet_session_new");
    }
    let run_c = || unsafe {
        check(strajnet_session_run(c_session, tensors.as_ptr(), tensors.len()), "strajnet_session_run");
        let mut view = std::mem::zeroed::<StrajnetTensor>();
        check(strajnet_session_output(c_session, c"output.logits".as_ptr(), &mut view), "strajnet_session_output");
        std::slice::from_raw_parts(view.data.cast::<f32>(), view.byte_len / 4)
    };

    // Warm-up: plans, arenas and the thread pool of both sides.
    let want = session.run(&inputs)?.logits.data;
    assert!(run_c() == &want[..], "the C call's logits differ from the Rust call's");

    let mut times: [Vec<f64>; 3] = Default::default();
    for round in 0..rounds {
        for k in 0..3 {
            let which = (round + k) % 3;
            let t = Instant::now();
            let equal = match which {
                0 => session.run(&inputs)?.logits.data == want,
                1 => session.run(&Inputs::from_file(&file)?)?.logits.data == want,
                _ => run_c() == &want[..],
            };
            times[which].push(t.elapsed().as_secs_f64() * 1e3);
            assert!(equal, "round {round}: logits differ from the first run");
        }
    }
    // What the C call does besides the pass: copy the caller's bytes and read them as inputs
    // (`TensorFile` + `Inputs::from_file`), timed alone, many times (it is small and steady).
    let mut conversion = Vec::new();
    for _ in 0..50 {
        let t = Instant::now();
        let copy = TensorFile { tensors: file.tensors.clone(), ..Default::default() };
        std::hint::black_box(Inputs::from_file(&copy)?);
        conversion.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let minimum = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let [min_rust, min_file, min_c] = [minimum(&times[0]), minimum(&times[1]), minimum(&times[2])];
    let [rust, rust_file, c] = times.map(median);
    println!("{rounds} rounds on {} ({path}), logits equal bit for bit in every run", model.describe());
    println!("Rust Session::run(&Inputs):             median {rust:8.1} ms, min {min_rust:8.1} ms");
    println!("Rust Inputs::from_file + Session::run:  median {rust_file:8.1} ms, min {min_file:8.1} ms");
    println!("C    strajnet_session_run(buffers):     median {c:8.1} ms, min {min_c:8.1} ms");
    println!("the C call's input copy and conversion alone: median {:.2} ms (50 runs)", median(conversion));
    println!(
        "C over Rust: {:+.1} ms ({:+.2} %); C over Rust from the same raw tensors: {:+.1} ms ({:+.2} %)",
        c - rust,
        100.0 * (c - rust) / rust,
        c - rust_file,
        100.0 * (c - rust_file) / rust_file
    );
    unsafe {
        strajnet_session_free(c_session);
        strajnet_model_free(c_model);
    }
    Ok(())
}
