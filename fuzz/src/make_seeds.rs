//! Seed corpora for the fuzz targets, made from the repository's test fixtures (nothing is
//! committed): `cargo run --release --manifest-path fuzz/Cargo.toml --bin make_seeds -- DIR`
//! writes `DIR/<target>/seed-*`. Seeds are kept small (the fixtures' structure, not their bulk:
//! large tensors are dropped, records cut), except the `tf.Example` records, which the scene
//! builder needs whole to get past the first missing feature.

use std::path::{Path, PathBuf};
use strajnet::scene::tfrecord;
use strajnet::tensors::{TensorFile, TensorWriter};

type Res<T> = Result<T, Box<dyn std::error::Error>>;

fn golden(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden").join(rel)
}

struct Seeds {
    dir: PathBuf,
    n: usize,
}

impl Seeds {
    fn put(&mut self, bytes: &[u8]) -> Res<()> {
        std::fs::create_dir_all(&self.dir)?;
        std::fs::write(self.dir.join(format!("seed-{}", self.n)), bytes)?;
        self.n += 1;
        Ok(())
    }
}

fn seeds(root: &Path, target: &str) -> Seeds {
    Seeds { dir: root.join(target), n: 0 }
}

fn payloads(rel: &str) -> Res<Vec<Vec<u8>>> {
    Ok(tfrecord::open(&golden(rel))?.map(|r| r.map(|r| r.payload)).collect::<Result<_, _>>()?)
}

/// The small tensors of a fixture (at most 64 KiB each) and its metadata, as a new file.
fn small_tensors(file: &TensorFile) -> Res<Vec<u8>> {
    let mut w = TensorWriter::new();
    for (name, t) in file.tensors.iter().filter(|(_, t)| t.bytes.len() <= 64 << 10) {
        w.raw(name, t.dtype, &t.shape, t.bytes.clone());
    }
    for (k, v) in &file.metadata {
        w.meta(k, v.clone());
    }
    Ok(w.to_bytes()?)
}

fn safetensors(root: &Path) -> Res<()> {
    let mut s = seeds(root, "safetensors");
    for rel in ["scenes/record-0-inputs.safetensors.gz", "submission/predictions.safetensors.gz", "case-2.safetensors.gz"] {
        s.put(&small_tensors(&TensorFile::open(golden(rel))?)?)?;
    }
    let mut w = TensorWriter::new();
    w.f32("input.actors", &[1, 48, 11, 8], &vec![0.5; 48 * 11 * 8]).u8("input.ogm", &[1, 2, 2, 11, 2], &[1; 88]);
    w.meta("strajnet.preset", "paper");
    s.put(&w.to_bytes()?)
}

fn tfrecords(root: &Path) -> Res<()> {
    let mut s = seeds(root, "tfrecord");
    let mut plain = Vec::new();
    for p in payloads("scenes/womd-synth.tfrecord.gz")? {
        tfrecord::write_record(&mut plain, &p[..200])?;
    }
    s.put(&plain)?;
    s.put(&plain[..plain.len() - 7])?;
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut gz, &plain)?;
    s.put(&gz.finish()?)?;
    let mut ex = seeds(root, "tf_example");
    for rel in ["scenes/womd-synth.tfrecord.gz", "scenes/real/motion_data_one_example.tfrecord.gz"] {
        for p in payloads(rel)? {
            ex.put(&p)?;
        }
    }
    ex.put(&payloads("scenes/scenario/motion_data_one_scenario-cut.tfrecord.gz")?[0])?;
    let mut sc = seeds(root, "scenario");
    sc.put(&payloads("scenes/scenario/motion_data_one_scenario.tfrecord.gz")?[0])?;
    sc.put(&payloads("scenes/scenario/motion_data_one_scenario-cut.tfrecord.gz")?[0])?;
    // Frames: a few agents, map points and lights over plain values (see testing::fuzz::frame).
    let mut fr = seeds(root, "frame");
    let values: Vec<u8> = (0..400).flat_map(|i| (f64::from(i) * 0.37 - 40.0).to_le_bytes()).collect();
    for header in [[3u8, 4, 2, 0, 0, 0], [12, 30, 5, 3, 0, 0], [1, 0, 0, 0, 1, 0], [5, 2, 1, 4, 2, 0]] {
        fr.put(&[&header[..], &values[..]].concat())?;
    }
    Ok(())
}

fn checkpoints(root: &Path) -> Res<()> {
    use strajnet::weights::tf_import::bundle::{index_path, shard_path, write_bundle, NewTensor};
    use strajnet::weights::tf_import::proto::DataType;
    let mut s = seeds(root, "tf_index");
    for preset in ["paper", "challenge"] {
        s.put(&std::fs::read(golden(&format!("tf-checkpoint/{preset}.tf.index")))?)?;
    }
    let dir = std::env::temp_dir().join(format!("strajnet-seeds-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let prefix = dir.join("seed.tf");
    let a: Vec<u8> = [1.0f32, 2.0, 3.0, 4.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let tensors = [
        NewTensor { key: "dense/kernel/.ATTRIBUTES/VARIABLE_VALUE", dtype: DataType::Float, shape: &[2, 2], bytes: &a },
        NewTensor { key: "dense/bias/.ATTRIBUTES/VARIABLE_VALUE", dtype: DataType::Float, shape: &[1], bytes: &a[..4] },
        NewTensor { key: "_CHECKPOINTABLE_OBJECT_GRAPH", dtype: DataType::String, shape: &[], bytes: b"graph" },
    ];
    write_bundle(&prefix, &tensors, 1)?;
    let index = std::fs::read(index_path(&prefix))?;
    let data = std::fs::read(shard_path(&prefix, 0, 1))?;
    s.put(&index)?;
    let mut b = seeds(root, "tf_bundle");
    let mut joined = (index.len() as u16).to_le_bytes().to_vec();
    joined.extend_from_slice(&index);
    joined.extend_from_slice(&data);
    b.put(&joined)?;
    let _ = std::fs::remove_dir_all(dir);
    Ok(())
}

fn parts_and_submissions(root: &Path) -> Res<()> {
    use strajnet::eval::{FileShare, Part, RunInfo, PART_FORMAT};
    use strajnet::metrics::{scene_metrics, Aggregate, Prediction, Truth};
    let n = 8 * 256 * 256;
    let (zeros, half) = (vec![0f32; n], vec![0.5f32; n]);
    let flow = vec![0.25f32; 2 * n];
    let truth = Truth { observed_occupancy: &zeros, occluded_occupancy: &zeros, flow_origin_occupancy: &zeros, flow: &flow };
    let pred = Prediction { observed_occupancy: &half, occluded_occupancy: &half, flow: &flow };
    let mut agg = Aggregate::new(8);
    agg.add(&scene_metrics(&pred, &truth, 8, 256, 256)?)?;
    let run = RunInfo {
        records: vec!["a.tfrecord".into(), "b.tfrecord".into()],
        sizes: vec![100, 200],
        limit: Some(3),
        preset: "paper".into(),
        weights: "deterministic seed 1".into(),
    };
    let part = Part {
        format: PART_FORMAT.into(),
        shard: 1,
        shards: 2,
        run,
        shares: vec![FileShare { file: 1, sharers: 1, slot: 0 }],
        records: 1,
        bytes_read: 200,
        aggregate: agg,
    };
    let mut s = seeds(root, "eval_part");
    s.put(serde_json::to_string_pretty(&part)?.as_bytes())?;
    s.put(serde_json::to_string(&Part { aggregate: Aggregate::new(8), records: 0, ..part })?.as_bytes())?;

    let mut sub = seeds(root, "submission");
    let golden_shard =
        strajnet::tensors::read_maybe_gz(&golden("submission/occupancy_flow_submission.binproto-00000-of-00150.gz"))?;
    sub.put(&golden_shard)?;
    // A small shard: one scenario of constant grids (each compresses to a few dozen bytes).
    let dir = std::env::temp_dir().join(format!("strajnet-seeds-sub-{}", std::process::id()));
    let header = strajnet::submit::SubmissionHeader {
        account_name: "a@b.c".into(),
        unique_method_name: "seed".into(),
        num_model_parameters: "13M".into(),
        ..Default::default()
    };
    let mut w = strajnet::submit::SubmissionWriter::new(&dir, header, 0)?;
    w.add("seed-scenario", &half, &zeros, &flow)?;
    let path = w.finish()?;
    sub.put(&std::fs::read(&path)?)?;
    let _ = std::fs::remove_dir_all(dir);
    Ok(())
}

fn main() -> Res<()> {
    let root = PathBuf::from(std::env::args().nth(1).ok_or("usage: make_seeds DIR")?);
    safetensors(&root)?;
    tfrecords(&root)?;
    checkpoints(&root)?;
    parts_and_submissions(&root)?;
    println!("seeds written to {}", root.display());
    Ok(())
}
