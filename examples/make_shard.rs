//! Build a validation-sized shard from one real WOMD record, for measuring `strajnet eval` at
//! the size users have it (a WOMD validation file holds about 300 records, 350 MB).
//!
//! ```sh
//! cargo run --release --example make_shard -- --records 300 -o target/shard/shard-300.tfrecord
//! strajnet eval --backend cpu target/shard/shard-300.tfrecord
//! ```
//!
//! Every record is the input record (default: Waymo's test record in
//! `tests/golden/scenes/real/`) with a new `scenario/id` (`shard` + the record number in 12 hex
//! digits), re-serialized and framed with valid CRCs. A name ending in `.gz` is gzip-compressed.
//! The output is generated data: write it under `target/` (ignored by git), never commit it.

use prost::Message;
use std::io::Write;
use std::path::PathBuf;
use strajnet::scene::example::{BytesList, Example, Feature, Kind};
use strajnet::scene::tfrecord;

/// The shard file, plain or through a gzip encoder.
enum Out {
    Plain(strajnet::atomic::AtomicFile),
    Gz(flate2::write::GzEncoder<strajnet::atomic::AtomicFile>),
}

impl Out {
    fn new(file: strajnet::atomic::AtomicFile, gz: bool) -> Out {
        if gz {
            Out::Gz(flate2::write::GzEncoder::new(file, flate2::Compression::fast()))
        } else {
            Out::Plain(file)
        }
    }
    fn finish(self) -> std::io::Result<strajnet::atomic::AtomicFile> {
        match self {
            Out::Plain(f) => Ok(f),
            Out::Gz(g) => g.finish(),
        }
    }
}

impl Write for Out {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Out::Plain(f) => f.write(buf),
            Out::Gz(g) => g.write(buf),
        }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Out::Plain(f) => f.flush(),
            Out::Gz(g) => g.flush(),
        }
    }
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut records = 300usize;
    let mut input =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes/real/motion_data_one_example.tfrecord.gz");
    let mut output: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--records" | "-n" => records = args.next().ok_or("--records needs a number")?.parse()?,
            "--input" | "-i" => input = args.next().ok_or("--input needs a file")?.into(),
            "--output" | "-o" => output = Some(args.next().ok_or("--output needs a file")?.into()),
            "-h" | "--help" => {
                println!("make_shard [--records N] [--input RECORDS.tfrecord] -o OUT.tfrecord[.gz]");
                return Ok(());
            }
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    let output = output.ok_or("-o OUT is required")?;
    let first = tfrecord::open(&input)?.next().ok_or("the input has no record")??;
    let mut example = Example::decode(&first.payload[..])?;
    // Written atomically (a temporary file renamed into place), as every strajnet output.
    let file = strajnet::atomic::AtomicFile::create(&output)?;
    let gz = output.extension().is_some_and(|e| e == "gz");
    let mut out = Out::new(file, gz);
    if example.features.is_none() {
        return Err("the record has no features".into());
    }
    let mut bytes = 0u64;
    for i in 0..records {
        let id = format!("shard{i:011x}");
        example
            .features
            .as_mut()
            .expect("checked")
            .feature
            .insert("scenario/id".into(), Feature { kind: Some(Kind::BytesList(BytesList { value: vec![id.into_bytes()] })) });
        let payload = example.encode_to_vec();
        tfrecord::write_record(&mut out, &payload)?;
        bytes += payload.len() as u64 + 16;
    }
    out.finish()?.commit()?;
    println!("wrote {records} record(s), {bytes} bytes of TFRecord, to {}", output.display());
    Ok(())
}
