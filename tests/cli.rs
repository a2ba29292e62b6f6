//! The CLI on the golden files, as a user runs it.

mod common;
use common::golden;
use std::process::Command;

fn strajnet(args: &[&str]) -> (bool, Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_strajnet")).args(args).output().unwrap();
    (
        out.status.success(),
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn tmp(name: &str) -> String {
    let d = std::env::temp_dir().join(format!("strajnet-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name).to_string_lossy().into_owned()
}

/// `strajnet run` with no arguments: deterministic weights, the shipped example scene; its
/// output matches golden case 1 (whose inputs the example scene is).
#[test]
fn run_with_no_arguments_then_compare_with_the_golden_case() {
    let out = tmp("out.safetensors");
    let (ok, _, stdout, stderr) = strajnet(&["run", "--backend", "cpu", "-o", &out]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("wrote") && stdout.contains("output.logits"), "{stdout}");
    assert!(stderr.contains("preset paper"), "{stderr}");
    let case1 = golden("case-1.safetensors.gz");
    let (ok, code, stdout, stderr) = strajnet(&["compare", &out, case1.to_str().unwrap()]);
    assert!(ok, "compare failed ({code:?}): {stdout}{stderr}");
    assert!(stdout.contains("output.logits"), "{stdout}");
    // The same comparison with an impossible tolerance fails with exit status 2.
    let (ok, code, stdout, _) = strajnet(&["compare", &out, case1.to_str().unwrap(), "--tol", "1e-12,1e-12"]);
    assert!(!ok && code == Some(2), "{stdout}");
    assert!(stdout.contains("EXCEEDS"));
    let f = strajnet::tensors::TensorFile::open(&out).unwrap();
    for (name, shape) in [
        ("output.logits", vec![1, 256, 256, 32]),
        ("output.observed_occupancy", vec![1, 8, 256, 256]),
        ("output.occluded_occupancy", vec![1, 8, 256, 256]),
        ("output.flow", vec![1, 8, 256, 256, 2]),
    ] {
        assert_eq!(f.get(name).unwrap().shape, shape, "{name}");
    }
    let p = f.f32("output.observed_occupancy").unwrap();
    assert!(p.data.iter().all(|&v| (0.0..=1.0).contains(&v)));
}

#[test]
fn run_dump_intermediates_matches_the_inter_file() {
    let out = tmp("inter.safetensors");
    let input = golden("case-1.safetensors.gz");
    let (ok, _, _, stderr) =
        strajnet(&["run", "--backend", "cpu", "--input", input.to_str().unwrap(), "--dump-intermediates", "-o", &out]);
    assert!(ok, "{stderr}");
    let inter = golden("inter/case-1-inter.safetensors.gz");
    let (ok, _, stdout, stderr) = strajnet(&["compare", &out, inter.to_str().unwrap()]);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("all 27 tensor(s) within"), "{stdout}");
}

#[test]
fn init_weights_then_info_and_run_with_the_file() {
    let w = tmp("challenge-s3.safetensors");
    let (ok, _, stdout, stderr) = strajnet(&["init-weights", "--preset", "challenge", "--seed", "3", "-o", &w]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("12510452 parameters"), "{stdout}");
    let (ok, _, stdout, _) = strajnet(&["info", &w]);
    assert!(ok);
    assert!(stdout.contains("preset challenge: fits") && stdout.contains("preset paper: does NOT fit"), "{stdout}");
    assert!(stdout.contains("`fgmsa.proj_q.weight`: missing"), "{stdout}");
    // The file's preset (challenge) conflicts with the 256 example scene: a clear error.
    let (ok, _, _, stderr) = strajnet(&["run", "--backend", "cpu", "--weights", &w, "-o", &tmp("x.safetensors")]);
    assert!(!ok && stderr.contains("challenge") && stderr.contains("256"), "{stderr}");
}

#[test]
fn help_for_every_subcommand() {
    for sub in
        ["info", "run", "compare", "init-weights", "graph", "bench", "scene", "metrics", "eval", "render", "import-tf", "submit"]
    {
        let (ok, _, stdout, _) = strajnet(&[sub, "--help"]);
        assert!(ok && stdout.contains("Usage"), "{sub} --help: {stdout}");
    }
}

/// With a Vulkan driver installed but no Wayland session (no XDG_RUNTIME_DIR), the default
/// backend probe prints nothing but strajnet's own lines; an explicit CPU run with f16 is refused.
#[test]
fn plain_run_prints_no_driver_noise_and_cpu_f16_is_an_error() {
    let probe = Command::new(env!("CARGO_BIN_EXE_strajnet"))
        .args(["run", "--repeat", "0", "-o", &tmp("noise.safetensors")])
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("WGPU_BACKEND")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&probe.stderr);
    assert!(probe.status.success(), "{stderr}");
    assert!(!stderr.contains("XDG_RUNTIME_DIR"), "driver noise on stderr: {stderr}");
    let (ok, code, _, err) = strajnet(&["run", "--backend", "cpu", "--precision", "f16", "-o", &tmp("f16.safetensors")]);
    assert!(!ok && code == Some(1), "{err}");
    assert!(err.contains("--precision f16 is a GPU mode"), "{err}");
}
