//! Bad weights and inputs give named errors (and from the CLI a non-zero exit), never a panic.

mod common;
use common::*;
use std::process::Command;
use strajnet::tensors::{TensorFile, TensorWriter};
use strajnet::weights::Weights;
use strajnet::{Error, Inputs, Preset};

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("strajnet-bad-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn paper_weights_bytes() -> Vec<u8> {
    let w = Weights::deterministic(Preset::Paper, 1);
    let p = tmp("w.safetensors");
    w.write(&p, &[]).unwrap();
    std::fs::read(p).unwrap()
}

/// A weights file with one tensor replaced (or removed when `replace` is None).
fn weights_with(name: &str, replace: Option<(safetensors::Dtype, Vec<usize>, Vec<u8>)>) -> TensorFile {
    let w = Weights::deterministic(Preset::Paper, 1);
    let mut out = TensorWriter::new();
    out.meta("strajnet.preset", "paper");
    for (n, a) in &w.tensors {
        if n == name {
            if let Some((d, s, b)) = &replace {
                out.raw(n, *d, s, b.clone());
            }
        } else {
            out.array(n, a);
        }
    }
    TensorFile::from_bytes(&out.to_bytes().unwrap(), "test weights").unwrap()
}

#[test]
fn truncated_weights_file() {
    let bytes = paper_weights_bytes();
    for cut in [0, 7, 8, 100, bytes.len() / 2, bytes.len() - 1] {
        let e = TensorFile::from_bytes(&bytes[..cut], "truncated.safetensors").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("truncated.safetensors"), "cut {cut}: {msg}");
    }
}

#[test]
fn not_a_safetensors_file() {
    let p = tmp("junk.safetensors");
    std::fs::write(&p, b"\x89PNG\r\n\x1a\n this is not a tensor file").unwrap();
    let e = TensorFile::open(&p).unwrap_err();
    assert!(matches!(e, Error::Format { .. }), "{e}");
    let gz = tmp("junk.safetensors.gz");
    std::fs::write(&gz, [0x1f, 0x8b, 8, 0, 1, 2, 3]).unwrap();
    assert!(TensorFile::open(&gz).unwrap_err().to_string().contains("gzip"));
}

#[test]
fn missing_tensor_wrong_shape_wrong_dtype_all_reported_at_once() {
    let f = weights_with("decoder.up3.bias", None);
    let e = Weights::from_file(&f, None).unwrap_err().to_string();
    assert!(e.contains("`decoder.up3.bias`: missing"), "{e}");

    let f = weights_with("traj.seg_embed.weight", Some((safetensors::Dtype::F32, vec![3, 384], vec![0; 3 * 384 * 4])));
    let e = Weights::from_file(&f, None).unwrap_err().to_string();
    assert!(e.contains("`traj.seg_embed.weight`: shape [3, 384], expected [2, 384]"), "{e}");

    let f = weights_with("fgmsa.rpe_table", Some((safetensors::Dtype::I32, vec![31, 31, 8], vec![0; 31 * 31 * 8 * 4])));
    let e = Weights::from_file(&f, None).unwrap_err().to_string();
    assert!(e.contains("`fgmsa.rpe_table`: dtype I32 is not supported"), "{e}");

    // Two problems in one file: both named.
    let w = Weights::deterministic(Preset::Paper, 1);
    let mut out = TensorWriter::new();
    for (n, a) in &w.tensors {
        if n != "decoder.up0.weight" && n != "cross.wp3.norm1.gamma" {
            out.array(n, a);
        }
    }
    let f = TensorFile::from_bytes(&out.to_bytes().unwrap(), "two-missing").unwrap();
    let e = Weights::from_file(&f, Some(Preset::Paper)).unwrap_err().to_string();
    assert!(e.contains("2 problem(s)") && e.contains("decoder.up0.weight") && e.contains("cross.wp3.norm1.gamma"), "{e}");
}

#[test]
fn f16_and_bf16_weights_are_upcast() {
    let w = Weights::deterministic(Preset::Challenge, 2);
    for dtype in [safetensors::Dtype::F16, safetensors::Dtype::BF16] {
        let mut out = TensorWriter::new();
        for (n, a) in &w.tensors {
            let bytes: Vec<u8> = match dtype {
                safetensors::Dtype::F16 => a.data.iter().flat_map(|&v| half::f16::from_f32(v).to_le_bytes()).collect(),
                _ => a.data.iter().flat_map(|&v| half::bf16::from_f32(v).to_le_bytes()).collect(),
            };
            out.raw(n, dtype, &a.shape, bytes);
        }
        let f = TensorFile::from_bytes(&out.to_bytes().unwrap(), "half").unwrap();
        let back = Weights::from_file(&f, Some(Preset::Challenge)).unwrap();
        let a = &back.tensors["decoder.up0.weight"].data;
        let b = &w.tensors["decoder.up0.weight"].data;
        let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
        assert!(worst < 2e-3 && worst > 0.0, "{dtype:?}: worst {worst}");
    }
}

fn case_inputs_with(edit: impl Fn(&mut TensorWriter, &TensorFile)) -> TensorFile {
    let c = case(2);
    let mut w = TensorWriter::new();
    for (n, t) in &c.file.tensors {
        if n.starts_with("input.") {
            w.raw(n, t.dtype, &t.shape, t.bytes.clone());
        }
    }
    edit(&mut w, &c.file);
    TensorFile::from_bytes(&w.to_bytes().unwrap(), "edited inputs").unwrap()
}

#[test]
fn input_errors_name_the_tensor() {
    // NaN in an input.
    let f = case_inputs_with(|w, file| {
        let mut a = file.f32("input.actors").unwrap();
        a.data[17] = f32::NAN;
        w.array("input.actors", &a);
    });
    let e = Inputs::from_file(&f).unwrap_err().to_string();
    assert!(e.contains("input.actors") && e.contains("non-finite"), "{e}");

    // Missing tensor.
    let c = case(2);
    let mut w = TensorWriter::new();
    for (n, t) in &c.file.tensors {
        if n != "input.vec_flow" {
            w.raw(n, t.dtype, &t.shape, t.bytes.clone());
        }
    }
    let f = TensorFile::from_bytes(&w.to_bytes().unwrap(), "no flow").unwrap();
    assert!(Inputs::from_file(&f).unwrap_err().to_string().contains("input.vec_flow"));

    // Wrong shape / batch mismatch / wrong dtype.
    let f = case_inputs_with(|w, _| {
        w.f32("input.occl_actors", &[1, 15, 11, 8], &vec![0.0; 15 * 88]);
    });
    let e = Inputs::from_file(&f).unwrap_err().to_string();
    assert!(e.contains("input.occl_actors") && e.contains("[1, 15, 11, 8]"), "{e}");
    let f = case_inputs_with(|w, _| {
        w.f32("input.actors", &[2, 48, 11, 8], &vec![0.0; 2 * 48 * 88]);
    });
    let e = Inputs::from_file(&f).unwrap_err().to_string();
    assert!(e.contains("input.actors") && e.contains("batch size 2"), "{e}");
    let f = case_inputs_with(|w, _| {
        w.i32("input.map_image", &[1, 256, 256, 3], &vec![0; 256 * 256 * 3]);
    });
    assert!(Inputs::from_file(&f).unwrap_err().to_string().contains("input.map_image"));
}

#[test]
fn wrong_grid_size_for_the_preset() {
    let c = case(2); // a 256 grid
    let model = strajnet::Model::load(
        Weights::deterministic(Preset::Challenge, 1),
        &strajnet::ModelOptions { backend: strajnet::Backend::Cpu, ..Default::default() },
    )
    .unwrap();
    let mut e = model.session().unwrap();
    let err = e.run(&c.inputs).unwrap_err().to_string();
    assert!(err.contains("input.ogm") && err.contains("challenge"), "{err}");
    // A grid that fits no preset at all.
    let f = case_inputs_with(|w, _| {
        w.u8("input.ogm", &[1, 128, 128, 11, 2], &vec![0; 128 * 128 * 22]);
    });
    assert!(Inputs::from_file(&f).unwrap_err().to_string().contains("input.ogm"));
}

fn strajnet() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strajnet"))
}

#[test]
fn cli_exits_non_zero_with_a_message() {
    let junk = tmp("cli-junk.safetensors");
    std::fs::write(&junk, b"nonsense").unwrap();
    let checks: Vec<(Vec<&str>, &str)> = vec![
        (vec!["run", "--backend", "cpu", "--weights", junk.to_str().unwrap()], "cli-junk.safetensors"),
        (vec!["run", "--backend", "cpu", "--input", junk.to_str().unwrap()], "cli-junk.safetensors"),
        (vec!["info", junk.to_str().unwrap()], "cli-junk.safetensors"),
        (vec!["run", "--backend", "cpu", "--preset", "challenge"], "grid"),
        (vec!["run", "--backend", "warp-drive"], "backend"),
        (vec!["init-weights", "--preset", "huge", "-o", "/tmp/x"], "preset"),
    ];
    for (args, needle) in checks {
        let out = strajnet().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(out.status.code() != Some(101), "{args:?} panicked: {err}");
        assert!(err.contains(needle), "{args:?}: stderr lacks `{needle}`: {err}");
    }
}
