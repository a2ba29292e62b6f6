//! TensorFlow checkpoint import: both golden checkpoints import exactly (the README's value
//! pattern), multi-shard bundles work, and every kind of damage is a named error.
//!
//! The fixtures' data shards are gzip-compressed in the repository; each test gunzips them into
//! its own temporary directory next to a copy of the index, then mutates copies there.

use prost::Message;
use std::path::{Path, PathBuf};
use strajnet::weights::manifest;
use strajnet::weights::tf_import::bundle::{self, Bundle, NewTensor};
use strajnet::weights::tf_import::proto::{BundleEntryProto, DataType};
use strajnet::weights::tf_import::{self as tfi, table};
use strajnet::weights::Weights;
use strajnet::Preset;

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/tf-checkpoint").join(name)
}

/// The gunzipped data shard of `preset`, kept in cargo's per-target scratch directory (named
/// after the compressed size, written under a temporary name and renamed, so a stale or
/// half-written copy is never used) and copied by each test.
fn gunzipped(preset: &str) -> PathBuf {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let gz = golden(&format!("{preset}.tf.data-00000-of-00001.gz"));
    let gz_len = std::fs::metadata(&gz).unwrap().len();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let data = dir.join(format!("tf-{preset}-{gz_len}.data"));
    if !data.exists() {
        std::fs::create_dir_all(dir).unwrap();
        let tmp = dir.join(format!("tf-{preset}-{}.partial", std::process::id()));
        let mut out = std::fs::File::create(&tmp).unwrap();
        std::io::copy(&mut flate2::read::GzDecoder::new(std::fs::File::open(&gz).unwrap()), &mut out).unwrap();
        std::fs::rename(&tmp, &data).unwrap();
    }
    data
}

/// A fresh directory holding `<preset>.tf.index` and its gunzipped data shard; returns the prefix.
fn checkout(test: &str, preset: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("strajnet-tfi-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let index = format!("{preset}.tf.index");
    std::fs::copy(golden(&index), dir.join(&index)).unwrap();
    std::fs::copy(gunzipped(preset), dir.join(format!("{preset}.tf.data-00000-of-00001"))).unwrap();
    dir.join(format!("{preset}.tf"))
}

fn index_of(prefix: &Path) -> PathBuf {
    bundle::index_path(prefix)
}
fn shard_of(prefix: &Path) -> PathBuf {
    bundle::shard_path(prefix, 0, 1)
}

/// The README's pattern: element i of the tensor on weights.tsv data row r.
fn pattern(r: usize, i: usize) -> f32 {
    (((i % 251) as f64 - 125.0) / 1024.0 + r as f64 / 8192.0) as f32
}

fn assert_pattern(w: &Weights) {
    let mut checked = 0;
    for spec in manifest::for_preset(w.preset) {
        let a = w.get(&spec.name);
        assert_eq!(a.shape, spec.shape, "{}", spec.name);
        for (i, &v) in a.data.iter().enumerate() {
            assert_eq!(v, pattern(spec.row, i), "{} (row {}) element {i}", spec.name, spec.row);
        }
        checked += 1;
    }
    assert_eq!(checked, w.tensors.len());
}

fn err_text<T>(r: strajnet::Result<T>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn both_fixtures_import_exactly() {
    for (preset, count) in [(Preset::Paper, 299), (Preset::Challenge, 283)] {
        let prefix = checkout(&format!("exact-{preset}"), preset.name());
        // Through the lead's loader, by `.index` path, by prefix and by data shard, preset detected.
        for path in [index_of(&prefix), prefix.clone(), shard_of(&prefix)] {
            let w = Weights::load(&path, None).unwrap();
            assert_eq!(w.preset, preset);
            assert_eq!(w.tensors.len(), count);
            assert_pattern(&w);
        }
        // Through `import` to safetensors and back.
        let out = prefix.with_extension("safetensors");
        let s = tfi::import(&prefix, None, &out, &mut |_, _| {}).unwrap();
        assert_eq!((s.preset, s.tensors, s.constants_checked), (preset, count, 12));
        assert_eq!(s.ignored, vec!["_CHECKPOINTABLE_OBJECT_GRAPH".to_string()]);
        assert!(s.unknown.is_empty(), "{:?}", s.unknown);
        let file = strajnet::tensors::TensorFile::open(&out).unwrap();
        assert_eq!(file.meta(strajnet::weights::PRESET_KEY), Some(preset.name()));
        let w = Weights::from_file(&file, None).unwrap();
        assert_pattern(&w);
        let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
    }
}

#[test]
fn cli_import_writes_weights_with_preset() {
    let prefix = checkout("cli", "challenge");
    let out = prefix.parent().unwrap().join("w.safetensors");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_strajnet"))
        .args(["import-tf"])
        .arg(index_of(&prefix))
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let w = Weights::load(&out, None).unwrap();
    assert_eq!(w.preset, Preset::Challenge);
    assert_pattern(&w);
    // A damaged checkpoint: non-zero exit, the message on stderr, no output file.
    std::fs::remove_file(&out).unwrap();
    std::fs::write(shard_of(&prefix), b"short").unwrap();
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_strajnet"))
        .args(["import-tf"])
        .arg(&prefix)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("too short"));
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
}

/// Read all entries of an index, apply `edit` to the (key, value) list, write it back.
fn edit_index(prefix: &Path, edit: impl FnOnce(&mut Vec<(Vec<u8>, Vec<u8>)>)) {
    let path = index_of(prefix);
    let mut entries = table::read_table(&std::fs::read(&path).unwrap(), "test").unwrap();
    edit(&mut entries);
    std::fs::write(&path, table::write_table(&entries)).unwrap();
}

fn edit_entry(entries: &mut [(Vec<u8>, Vec<u8>)], key: &str, f: impl FnOnce(&mut BundleEntryProto)) {
    let (_, v) = entries.iter_mut().find(|(k, _)| k == key.as_bytes()).unwrap_or_else(|| panic!("{key}"));
    let mut e = BundleEntryProto::decode(&v[..]).unwrap();
    f(&mut e);
    *v = e.encode_to_vec();
}

const KERNEL: &str = "decoder/output_layer/kernel/.ATTRIBUTES/VARIABLE_VALUE";
const RPI: &str = "encoder/basic_layers/1/blocks/0/attn/relative_position_index/.ATTRIBUTES/VARIABLE_VALUE";
const MASK: &str = "encoder/basic_layers/0/blocks/1/attn_mask/.ATTRIBUTES/VARIABLE_VALUE";

#[test]
fn rewritten_index_still_imports() {
    // Our table writer re-blocks the index differently from TF's: the reader must not care.
    let prefix = checkout("rewrite", "paper");
    edit_index(&prefix, |_| {});
    assert_pattern(&Weights::load(&prefix, None).unwrap());
    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
}

#[test]
fn damaged_index_files_are_named_errors() {
    let prefix = checkout("index", "challenge");
    let index = index_of(&prefix);
    let good = std::fs::read(&index).unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated to 20 bytes", good[..20].to_vec(), "truncated"),
        ("truncated by 100 bytes", good[..good.len() - 100].to_vec(), "magic"),
        ("empty", vec![], "truncated"),
        (
            "wrong magic",
            {
                let mut b = good.clone();
                let n = b.len();
                b[n - 1] ^= 0xff;
                b
            },
            "magic",
        ),
        (
            "flipped byte in a block",
            {
                let mut b = good.clone();
                b[200] ^= 0x01;
                b
            },
            "checksum",
        ),
    ];
    for (what, bytes, expect) in cases {
        std::fs::write(&index, &bytes).unwrap();
        let msg = err_text(Weights::load(&index, None));
        assert!(msg.contains(expect), "{what}: {msg}");
        assert!(msg.contains("challenge.tf.index"), "{what}: {msg}");
    }
    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
}

#[test]
fn damaged_data_shards_are_named_errors() {
    let prefix = checkout("shard", "paper");
    let shard = shard_of(&prefix);
    let good = std::fs::read(&shard).unwrap();

    // Too short: cut inside the decoder's output kernel (the object graph, stored last, is
    // not needed, so cutting only into it would be no error).
    let e = Bundle::open(&prefix).unwrap().entries[KERNEL].clone();
    std::fs::write(&shard, &good[..(e.offset + e.size / 2) as usize]).unwrap();
    let msg = err_text(Weights::load(&prefix, None));
    assert!(msg.contains("too short") && msg.contains("paper.tf.data-00000-of-00001"), "{msg}");

    // Missing.
    std::fs::remove_file(&shard).unwrap();
    let msg = err_text(Weights::load(&prefix, None));
    assert!(msg.contains("missing") && msg.contains("paper.tf.data-00000-of-00001"), "{msg}");

    // One flipped bit inside the decoder's output kernel: its CRC fails, by name.
    let mut bad = good.clone();
    bad[e.offset as usize + 17] ^= 0x04;
    std::fs::write(&shard, &bad).unwrap();
    let msg = err_text(Weights::load(&prefix, None));
    assert!(msg.contains("CRC32C") && msg.contains(KERNEL), "{msg}");
    assert_eq!(msg.matches("CRC32C").count(), 1, "only the damaged tensor: {msg}");
    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
}

#[test]
fn missing_keys_and_wrong_shapes_are_all_reported() {
    let prefix = checkout("keys", "challenge");
    let gamma = "encoder/all_patch_norm/gamma/.ATTRIBUTES/VARIABLE_VALUE";
    edit_index(&prefix, |entries| {
        entries.retain(|(k, _)| k != gamma.as_bytes());
        // Same element count, another shape: a transposed kernel.
        edit_entry(entries, KERNEL, |e| {
            let dims = &mut e.shape.as_mut().unwrap().dim;
            let n = dims.len();
            dims.swap(n - 1, n - 2);
        });
    });
    let msg = err_text(Weights::load(&prefix, None));
    assert!(msg.contains(gamma) && msg.contains("missing"), "{msg}");
    assert!(msg.contains(KERNEL) && msg.contains("shape"), "{msg}");
    assert!(msg.contains("2 problem"), "both at once: {msg}");
    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
}

#[test]
fn wrong_dtype_is_named() {
    let prefix = checkout("dtype", "challenge");
    // DT_INT32 has the same size as DT_FLOAT, so only the dtype check can object.
    edit_index(&prefix, |entries| edit_entry(entries, KERNEL, |e| e.dtype = DataType::Int32.to_proto()));
    let msg = err_text(Weights::load(&prefix, None));
    assert!(msg.contains(KERNEL) && msg.contains("DT_INT32"), "{msg}");
    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
}

/// Overwrite one element of a stored tensor and fix its CRC, as another configuration would.
fn rewrite_element(prefix: &Path, key: &str, element: usize, bytes: &[u8]) {
    let shard = shard_of(prefix);
    let mut data = std::fs::read(&shard).unwrap();
    let e = Bundle::open(prefix).unwrap().entries[key].clone();
    let at = e.offset as usize + element * bytes.len();
    data[at..at + bytes.len()].copy_from_slice(bytes);
    let crc = crc32c::crc32c(&data[e.offset as usize..(e.offset + e.size) as usize]);
    std::fs::write(&shard, &data).unwrap();
    edit_index(prefix, |entries| edit_entry(entries, key, |p| p.crc32c = table::mask_crc(crc)));
}

#[test]
fn constants_of_another_configuration_are_refused() {
    let prefix = checkout("constants", "paper");
    rewrite_element(&prefix, RPI, 5, &99i64.to_le_bytes());
    let msg = err_text(Weights::load(&prefix, None));
    assert!(msg.contains(RPI) && msg.contains("relative position index") && msg.contains("another configuration"), "{msg}");

    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
    let prefix = checkout("constants-mask", "paper");
    rewrite_element(&prefix, MASK, 0, &(-100f64).to_le_bytes());
    let msg = err_text(Weights::load(&prefix, None));
    assert!(msg.contains(MASK) && msg.contains("shift mask") && msg.contains("window 0"), "{msg}");
    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
}

#[test]
fn explicit_preset_must_match_the_keys() {
    let prefix = checkout("preset", "paper");
    let msg = err_text(Weights::load(&prefix, Some(Preset::Challenge)));
    assert!(msg.contains("fg_msa_layer/") && msg.contains("another preset"), "{msg}");
    // The paper masks are for a 64x64 stage-1 map; challenge needs 128x128.
    assert!(msg.contains("attn_mask") && msg.contains("128x128"), "{msg}");
    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
}

#[test]
fn multi_shard_checkpoint() {
    // Re-save the challenge checkpoint as 3 shards with our writer (tensor by tensor).
    let src = checkout("multi-src", "challenge");
    let mut b = Bundle::open(&src).unwrap();
    let keys: Vec<String> = b.entries.keys().cloned().collect();
    let mut stored = Vec::new();
    for k in &keys {
        let e = b.entries[k].clone();
        let bytes = if e.dtype == DataType::String { vec![0u8; 4] } else { b.read(k).unwrap() };
        stored.push((k.clone(), e.dtype, e.shape.clone(), bytes));
    }
    let tensors: Vec<NewTensor> = stored.iter().map(|(k, d, s, b)| NewTensor { key: k, dtype: *d, shape: s, bytes: b }).collect();
    let dir = src.parent().unwrap().join("multi");
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = dir.join("model_3.tf");
    bundle::write_bundle(&prefix, &tensors, 3).unwrap();
    drop(stored);
    assert!(bundle::shard_path(&prefix, 2, 3).exists());
    let w = Weights::load(&index_of(&prefix), None).unwrap();
    assert_eq!(w.preset, Preset::Challenge);
    assert_pattern(&w);
    // Losing one of the three shards names exactly that shard.
    std::fs::remove_file(bundle::shard_path(&prefix, 1, 3)).unwrap();
    let msg = err_text(Weights::load(&prefix, None));
    assert!(msg.contains("model_3.tf.data-00001-of-00003") && !msg.contains("data-00000-of-00003"), "{msg}");
    let _ = std::fs::remove_dir_all(src.parent().unwrap());
}

#[test]
fn corrupted_entries_never_panic() {
    // Random byte changes inside the entries (the table re-written, so its checksums are
    // right and the damage reaches the entry decoder and the planner).
    let prefix = checkout("fuzz", "paper");
    let path = index_of(&prefix);
    let good = table::read_table(&std::fs::read(&path).unwrap(), "test").unwrap();
    let seed = 7u64;
    println!("seed {seed}");
    let mut state = seed;
    let mut next = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 33) as usize
    };
    let mut errors = 0;
    for _ in 0..300 {
        let mut entries = good.clone();
        let i = next() % entries.len();
        let v = &mut entries[i].1;
        if v.is_empty() {
            continue;
        }
        for _ in 0..1 + next() % 3 {
            let at = next() % v.len();
            v[at] = next() as u8;
        }
        std::fs::write(&path, table::write_table(&entries)).unwrap();
        if tfi::Checkpoint::open(&prefix, None).is_err() {
            errors += 1;
        }
    }
    println!("{errors} of 300 corrupted indexes refused at open");
    let _ = std::fs::remove_dir_all(prefix.parent().unwrap());
}
