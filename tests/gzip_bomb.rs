//! Bounded decompression: a gzip bomb (about 1 MB that inflates to 1 GiB, made here) stops at
//! the caller's limit with a message naming the file and the limit, and the process's peak
//! memory stays near the limit; a safetensors header declaring more than the limit (or more
//! than the file holds) is refused before anything is allocated for it. One test in this
//! binary: the peak memory of the children is read with `getrusage(RUSAGE_CHILDREN)`, which
//! covers every child this process has waited for.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use strajnet::tensors::{read_maybe_gz_limited, TensorFile};

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("strajnet-bomb-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `head` then `zeros` zero bytes, gzip-compressed (best level: zeros compress ~1000:1).
fn gzip_of(path: &Path, head: &[u8], zeros: u64) {
    let mut gz = flate2::write::GzEncoder::new(std::fs::File::create(path).unwrap(), flate2::Compression::best());
    gz.write_all(head).unwrap();
    let block = vec![0u8; 1 << 20];
    let mut left = zeros;
    while left > 0 {
        let n = left.min(block.len() as u64) as usize;
        gz.write_all(&block[..n]).unwrap();
        left -= n as u64;
    }
    gz.finish().unwrap();
}

/// A safetensors header declaring one U8 tensor of `n` bytes.
fn header_declaring(n: u64) -> Vec<u8> {
    let mut json = format!(r#"{{"bomb":{{"dtype":"U8","shape":[{n}],"data_offsets":[0,{n}]}}}}"#).into_bytes();
    json.resize(json.len().next_multiple_of(8), b' ');
    let mut out = (json.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&json);
    out
}

/// Peak resident set of the largest child waited for so far, in bytes.
fn children_peak_rss() -> u64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage writes one rusage struct into the pointer given.
    assert_eq!(unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut u) }, 0);
    u.ru_maxrss as u64 * 1024
}

fn strajnet(args: &[&str], files: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_strajnet")).args(args).args(files).output().unwrap()
}

#[test]
fn gzip_bombs_stop_at_the_limit_in_bounded_memory() {
    let dir = tmp("bomb");
    const GIB: u64 = 1 << 30;
    const LIMIT: u64 = 256 << 20;

    // A submission shard that inflates to 1 GiB: `submit --pack` decodes every shard first.
    let shards = dir.join("shards");
    std::fs::create_dir_all(&shards).unwrap();
    let shard = shards.join(strajnet::submit::shard_file_name(0));
    gzip_of(&shard, b"", GIB);
    let compressed = std::fs::metadata(&shard).unwrap().len();
    println!("bomb: {compressed} bytes of gzip inflating to {GIB} bytes");
    assert!(compressed < 4 << 20, "a few MB at most");
    let out = strajnet(&["--max-inflate", "256MiB", "submit", "--pack"], &[&shards, Path::new("-o"), &dir.join("s.tar.gz")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains(&*shard.display().to_string()) && err.contains("gzip stream expands past 256 MiB"), "{err}");
    let peak = children_peak_rss();
    println!("peak RSS of `submit --pack` on the bomb with --max-inflate 256MiB: {} kB", peak / 1024);
    assert!(peak < LIMIT + (64 << 20), "peak RSS {peak} bytes with a limit of {LIMIT}");
    assert!(!dir.join("s.tar.gz").exists());

    // The library call with a limit of its own.
    let e = read_maybe_gz_limited(&shard, 1 << 20).unwrap_err().to_string();
    assert!(e.contains("expands past 1 MiB"), "{e}");

    // A safetensors stream declaring 1 GiB, with the data behind it: refused from the header
    // (nothing inflated), and read whole under a limit above it.
    let st = dir.join("bomb.safetensors.gz");
    gzip_of(&st, &header_declaring(GIB), GIB);
    let out = strajnet(&["--max-inflate", "256MiB", "compare"], &[&st, &st]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("gzip stream expands past 256 MiB: the header declares"), "{err}");
    assert!(children_peak_rss() < LIMIT + (64 << 20));
    let f = TensorFile::open_limited(&st, 2 * GIB).unwrap();
    assert_eq!(f.tensors["bomb"].bytes.len() as u64, GIB);
    drop(f);

    // A plain file whose header declares more than the file holds: refused before allocating.
    let plain = dir.join("liar.safetensors");
    let mut bytes = header_declaring(1 << 40);
    bytes.extend_from_slice(&[0; 64]);
    std::fs::write(&plain, &bytes).unwrap();
    let e = TensorFile::open(&plain).unwrap_err().to_string();
    assert!(e.contains("liar.safetensors") && e.contains(&format!("but the file holds {}", bytes.len())), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}
