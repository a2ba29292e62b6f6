//! Shared helpers of the integration tests: golden fixtures, deterministic weights, comparisons.
#![allow(dead_code)]

use strajnet::tensors::{Array, TensorFile, TensorWriter};
use strajnet::testing::{compare_files, Comparison};
use strajnet::weights::Weights;
use strajnet::{Inputs, Outputs, Preset};

pub const REL_TOL: f64 = 1e-5;
pub const ABS_TOL: f64 = 1e-3;

pub fn golden(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(rel)
}

pub struct Case {
    pub name: String,
    pub file: TensorFile,
    pub preset: Preset,
    pub seed: u64,
    pub inputs: Inputs,
}

pub fn case(i: usize) -> Case {
    let file = TensorFile::open(golden(&format!("case-{i}.safetensors.gz"))).expect("golden case");
    let preset: Preset = file.meta("preset").unwrap().parse().unwrap();
    let seed: u64 = file.meta("weights_seed").unwrap().parse().unwrap();
    let inputs = Inputs::from_file(&file).expect("golden inputs");
    Case { name: format!("case-{i}"), file, preset, seed, inputs }
}

/// An output file's tensors (as `strajnet run` writes them), in memory.
pub fn outputs_file(o: &Outputs) -> TensorFile {
    let mut w = TensorWriter::new();
    o.write_into(&mut w);
    TensorFile::from_bytes(&w.to_bytes().unwrap(), "outputs").unwrap()
}

/// The golden logits of `file` and the same cells of `logits`, a run's full logits: both whole
/// where the file stores the whole tensor, else the file's `output.logits.crop` and that window
/// of `logits` (see `strajnet::testing::golden_window`).
pub fn golden_logits(file: &TensorFile, logits: &Array) -> (Vec<f32>, Vec<f32>) {
    let (want, got) = strajnet::testing::golden_window(file, "output.logits", logits).unwrap();
    (want.data, got.data)
}

/// The logits comparison of `o` against the case's golden logits (full or crop).
pub fn logits_error(o: &Outputs, c: &Case) -> Comparison {
    let ours = outputs_file(o);
    let cmp = compare_files(&ours, &c.file).unwrap();
    cmp.into_iter().find(|x| x.name == "output.logits").expect("logits compared")
}

pub fn weights(c: &Case) -> Weights {
    Weights::deterministic(c.preset, c.seed)
}

/// A model of `weights` on `backend` with default options.
pub fn model(weights: Weights, backend: strajnet::Backend) -> strajnet::Model {
    strajnet::Model::load(weights, &strajnet::ModelOptions { backend, ..Default::default() }).expect("model loads")
}

/// A session on a fresh model of `weights` on `backend`.
pub fn session(weights: Weights, backend: strajnet::Backend) -> strajnet::Session {
    model(weights, backend).session().expect("session opens")
}

/// The field `key` (e.g. `"VmRSS:"`) of this process's `/proc/self/status`, in bytes (the
/// kernel gives kB).
pub fn proc_status_bytes(key: &str) -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    let line = status.lines().find(|l| l.starts_with(key)).unwrap_or_else(|| panic!("no {key} in /proc/self/status"));
    line.split_whitespace().nth(1).and_then(|v| v.parse::<u64>().ok()).unwrap_or_else(|| panic!("{line:?}: no kB value")) * 1024
}
