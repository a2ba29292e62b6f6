//! Sharded evaluation that reads each byte once: N `strajnet eval --shard K/N` processes over M
//! files (N < M: whole files; N > M: shared files split by records), merged, equal one process
//! bit for bit; every process's bytes read are checked against the exact count its share of
//! the files implies. Plus the library alone (a stand-in model, no forward pass): the plan, the
//! bytes, `--limit` across shards, a cut file shared by two shards.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use strajnet::eval::{self, FileShare, Hooks, Options, Shard};
use strajnet::scene::tfrecord;
use strajnet::Preset;

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes").join(name)
}

fn payloads(path: &Path) -> Vec<Vec<u8>> {
    tfrecord::open(path).unwrap().map(|r| r.unwrap().payload).collect()
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("strajnet-shards-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn framed(records: &[&Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for p in records {
        tfrecord::write_record(&mut out, p).unwrap();
    }
    out
}

/// Three small record files from the synthetic and the real records: two plain, one gzip.
/// Returns the paths and each file's record payload lengths.
fn make_files(dir: &Path) -> (Vec<PathBuf>, Vec<Vec<u64>>) {
    let syn = payloads(&golden("womd-synth.tfrecord.gz"));
    let real = payloads(&golden("real/motion_data_one_example.tfrecord.gz")).remove(0);
    let files = [
        ("f0.tfrecord", vec![&syn[0], &syn[1]], false),
        ("f1.tfrecord.gz", vec![&real], true),
        ("f2.tfrecord", vec![&syn[2], &real], false),
    ];
    let mut paths = Vec::new();
    let mut lens = Vec::new();
    for (name, recs, gz) in files {
        let bytes = framed(&recs);
        let bytes = if gz {
            let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
            std::io::Write::write_all(&mut e, &bytes).unwrap();
            e.finish().unwrap()
        } else {
            bytes
        };
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        paths.push(p);
        lens.push(recs.iter().map(|r| r.len() as u64).collect());
    }
    (paths, lens)
}

/// The bytes a share of a file must read: the whole file when gzip or not shared; else every
/// record's 12-byte header and the payload and checksum of its own records (EOF reads nothing).
fn expected_bytes(path: &Path, lens: &[u64], share: &FileShare) -> u64 {
    let gz = path.extension().is_some_and(|e| e == "gz");
    if gz || share.sharers == 1 {
        return std::fs::metadata(path).unwrap().len();
    }
    lens.iter().enumerate().map(|(i, &l)| 12 + if share.takes(i) { l + 4 } else { 0 }).sum()
}

fn eval_cmd(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_strajnet"));
    c.arg("eval").args(args);
    c
}

fn ok(out: Output) -> String {
    assert!(out.status.success(), "eval failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Run all N shards at once as separate processes, merge their parts, and check the merge
/// equals `single` and each process read exactly the bytes of its share.
fn shards_equal_single(n: usize, files: &[PathBuf], lens: &[Vec<u64>], single: &serde_json::Value, dir: &Path) -> Vec<u64> {
    let file_args: Vec<&str> = files.iter().map(|p| p.to_str().unwrap()).collect();
    let parts: Vec<PathBuf> = (0..n).map(|k| dir.join(format!("part-{k}-of-{n}.json"))).collect();
    let children: Vec<_> = (0..n)
        .map(|k| {
            let shard = format!("{k}/{n}");
            let mut c = eval_cmd(&file_args);
            c.args(["--backend", "cpu", "--json", "--shard", &shard, "--out-part", parts[k].to_str().unwrap()]);
            c.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap()
        })
        .collect();
    let mut bytes = Vec::new();
    let mut records = 0;
    for (k, child) in children.into_iter().enumerate() {
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        ok(out);
        let part: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&parts[k]).unwrap()).unwrap();
        let shares: Vec<FileShare> = serde_json::from_value(part["shares"].clone()).unwrap();
        let want: u64 = shares.iter().map(|s| expected_bytes(&files[s.file], &lens[s.file], s)).sum();
        let got = part["bytes_read"].as_u64().unwrap();
        println!("{k}/{n}: shares {shares:?}, {} record(s), read {got} bytes (expected {want})", part["records"]);
        assert_eq!(got, want, "shard {k}/{n} read {got} bytes, its share is {want}");
        assert!(stderr.contains(&format!("read {got} of ")), "summary lacks the bytes read: {stderr}");
        let own: usize = shares.iter().map(|s| (0..lens[s.file].len()).filter(|&i| s.takes(i)).count()).sum();
        assert_eq!(part["records"], own, "shard {k}/{n}");
        records += own;
        bytes.push(got);
    }
    assert_eq!(records, 5, "every record once");
    let mut merge_args = vec!["--merge"];
    merge_args.extend(parts.iter().rev().map(|p| p.to_str().unwrap()));
    merge_args.push("--json");
    let merged: serde_json::Value = serde_json::from_str(&ok(eval_cmd(&merge_args).output().unwrap())).unwrap();
    assert_eq!(&merged, single, "{n} merged shards differ from one process");
    bytes
}

#[test]
fn processes_over_files_read_each_byte_once_and_merge_exactly() {
    let dir = tmp("proc");
    let (files, lens) = make_files(&dir);
    let sizes: Vec<u64> = files.iter().map(|p| std::fs::metadata(p).unwrap().len()).collect();
    let total: u64 = sizes.iter().sum();
    let file_args: Vec<&str> = files.iter().map(|p| p.to_str().unwrap()).collect();
    let single = ok(eval_cmd(&[&file_args[..], &["--backend", "cpu", "--json"]].concat()).output().unwrap());
    let single: serde_json::Value = serde_json::from_str(&single).unwrap();
    assert_eq!(single["scenes"], 5);

    // N = 2 < M = 3: whole files; together the processes read every byte exactly once.
    let two = shards_equal_single(2, &files, &lens, &single, &dir);
    assert_eq!(two.iter().sum::<u64>(), total);
    assert_eq!(two, [sizes[0], sizes[1] + sizes[2]], "f0 to shard 0; f2, then f1, to shard 1");

    // N = 5 > M = 3: f0 and f2 are shared by two processes each, f1 (gzip) has its own.
    let five = shards_equal_single(5, &files, &lens, &single, &dir);
    // Payloads are read once; the only repeated bytes are the other sharer's 12-byte headers.
    assert_eq!(five.iter().sum::<u64>(), total + 12 * 2 + 12 * 2);
    assert!(five.iter().all(|&b| b < 1_300_000), "no process reads a whole shared file: {five:?}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A stand-in model: constant logits (the metrics still run; the scores mean nothing).
fn zero_model(inputs: &strajnet::Inputs) -> strajnet::Result<strajnet::Outputs> {
    let b = inputs.batch();
    Ok(strajnet::Outputs {
        logits: strajnet::tensors::Array::new(&[b, 256, 256, 32], vec![0.0; b * 256 * 256 * 32]),
        intermediates: Default::default(),
    })
}

fn run_lib(files: &[PathBuf], shard: Shard, limit: Option<usize>) -> strajnet::Result<eval::Report> {
    let opts = Options { files: files.to_vec(), preset: Preset::Paper, limit, shard, scene_threads: 2, resume: None };
    let mut progress = Vec::new();
    let mut on_progress = |p: &eval::Progress| progress.push((p.records, p.bytes_done, p.bytes_total));
    let report = eval::evaluate(&opts, &mut zero_model, Hooks { progress: Some(&mut on_progress), ..Default::default() })?;
    // Progress ends at the shard's total bytes, and never goes back.
    assert_eq!(progress.last().map(|p| p.1), Some(report.bytes_total));
    assert!(progress.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1), "{progress:?}");
    Ok(report)
}

#[test]
fn library_shards_merge_exactly_with_and_without_a_limit() {
    let dir = tmp("lib");
    let (files, lens) = make_files(&dir);
    for limit in [None, Some(3)] {
        let single = run_lib(&files, Shard::ALL, limit).unwrap();
        assert_eq!(single.records, limit.unwrap_or(5));
        for n in [2, 6] {
            let mut agg = strajnet::metrics::Aggregate::new(8);
            let mut records = 0;
            for k in 0..n {
                let r = run_lib(&files, Shard { index: k, count: n }, limit).unwrap();
                if limit.is_none() {
                    let want: u64 = r.shares.iter().map(|s| expected_bytes(&files[s.file], &lens[s.file], s)).sum();
                    assert_eq!(r.bytes_read, want, "{k}/{n}");
                }
                records += r.records;
                agg.merge(&r.aggregate).unwrap();
            }
            assert_eq!(records, single.records, "{n} shards, limit {limit:?}");
            assert_eq!(agg, single.aggregate, "{n} shards, limit {limit:?}");
        }
    }
    // A gzip file shared by two shards: each reads it through (it cannot seek).
    let gz = vec![files[1].clone()];
    let size = std::fs::metadata(&gz[0]).unwrap().len();
    let r: Vec<eval::Report> = (0..2).map(|k| run_lib(&gz, Shard { index: k, count: 2 }, None).unwrap()).collect();
    assert_eq!((r[0].records, r[1].records), (1, 0));
    assert_eq!((r[0].bytes_read, r[1].bytes_read), (size, size));
    let _ = std::fs::remove_dir_all(dir);
}

/// A plain file cut inside its last record, shared by two shards: the shard that owns the cut
/// record reports it, naming the file and record; the other, which only skips it, ends cleanly.
#[test]
fn a_cut_shared_file_is_an_error_for_the_owner() {
    let dir = tmp("cut");
    let syn = payloads(&golden("womd-synth.tfrecord.gz"));
    let bytes = framed(&[&syn[0], &syn[1]]);
    let path = dir.join("cut.tfrecord");
    std::fs::write(&path, &bytes[..bytes.len() - 1000]).unwrap();
    let files = vec![path];
    let owner = run_lib(&files, Shard { index: 1, count: 2 }, None).unwrap_err().to_string();
    assert!(owner.contains("cut.tfrecord") && owner.contains("record 1") && owner.contains("truncated payload"), "{owner}");
    let other = run_lib(&files, Shard { index: 0, count: 2 }, None).unwrap();
    assert_eq!(other.records, 1);
    let _ = std::fs::remove_dir_all(dir);
}
