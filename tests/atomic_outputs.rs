//! Every output is written atomically (`strajnet::atomic`): a process killed during a large
//! write leaves the old file or the complete new one; a full disk or a read-only directory is
//! one error naming the path once, and no partial file is left. The full disk is a 2 MiB tmpfs
//! and the read-only directory a read-only tmpfs, mounted by the test (as root); where mounting
//! is not allowed those two tests say so and pass without checking.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Instant;
use strajnet::tensors::TensorFile;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("strajnet-atomic-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn strajnet(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_strajnet"));
    c.args(args);
    c
}

fn listing(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    v.sort();
    v
}

/// A tmpfs mounted at a new directory (unmounted on drop), or `None` with the reason printed.
struct Mount(PathBuf);

impl Mount {
    fn tmpfs(tag: &str, options: &str) -> Option<Mount> {
        let dir = tmp(tag);
        let out = Command::new("mount").args(["-t", "tmpfs", "-o", options, "tmpfs"]).arg(&dir).output();
        match out {
            Ok(o) if o.status.success() => Some(Mount(dir)),
            Ok(o) => {
                println!("SKIPPED: cannot mount a tmpfs ({options}) here: {}", String::from_utf8_lossy(&o.stderr).trim());
                None
            }
            Err(e) => {
                println!("SKIPPED: cannot run mount: {e}");
                None
            }
        }
    }
}

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn failed_naming_once(out: &Output, path: &Path, cause: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected a failure: {err}");
    let p = path.display().to_string();
    assert_eq!(err.matches(&p).count(), 1, "the path once: {err}");
    assert!(err.contains(cause), "{err}");
}

#[test]
fn a_full_disk_is_a_named_error_and_leaves_the_old_file() {
    let Some(m) = Mount::tmpfs("full", "size=2m") else { return };
    // `run`'s outputs (16 MB) do not fit: the old file stays, nothing else is left.
    let out_path = m.0.join("out.safetensors");
    std::fs::write(&out_path, b"the old file").unwrap();
    let out = strajnet(&["run", "--backend", "cpu", "-o"]).arg(&out_path).output().unwrap();
    failed_naming_once(&out, &out_path, "No space left on device");
    assert_eq!(std::fs::read(&out_path).unwrap(), b"the old file");
    assert_eq!(listing(&m.0), ["out.safetensors"]);
    // The same for gzip-compressed weights (written through the encoder) and a scene file
    // (laid out, then written in place).
    let w = m.0.join("w.safetensors.gz");
    failed_naming_once(
        &strajnet(&["init-weights", "--preset", "paper", "--seed", "1", "-o"]).arg(&w).output().unwrap(),
        &w,
        "No space left on device",
    );
    let scenes = m.0.join("scenes.safetensors");
    let rec = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes/womd-synth.tfrecord.gz");
    let out = strajnet(&["scene"]).arg(&rec).args(["--all", "-o"]).arg(&scenes).output().unwrap();
    failed_naming_once(&out, &scenes, "No space left on device");
    assert_eq!(listing(&m.0), ["out.safetensors"], "no partial file is left");
}

#[test]
fn a_read_only_directory_is_a_named_error() {
    let Some(m) = Mount::tmpfs("ro", "ro,size=1m") else { return };
    let w = m.0.join("w.safetensors");
    let out = strajnet(&["init-weights", "--preset", "paper", "--seed", "1", "-o"]).arg(&w).output().unwrap();
    failed_naming_once(&out, &w, "Read-only file system");
    let part = m.0.join("sub");
    let pack = strajnet(&["submit", "--pack"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/submission"))
        .arg("-o")
        .arg(part.join("s.tar.gz"))
        .output()
        .unwrap();
    assert!(!pack.status.success());
    assert!(String::from_utf8_lossy(&pack.stderr).contains("Read-only file system"), "{}", String::from_utf8_lossy(&pack.stderr));
}

/// The temporary file a writer of `name` in `dir` is filling, once it holds a first MiB.
fn writing(dir: &Path, name: &str) -> bool {
    std::fs::read_dir(dir).unwrap().any(|e| {
        let e = e.unwrap();
        let n = e.file_name().into_string().unwrap();
        n.starts_with(&format!(".{name}.tmp-")) && e.metadata().is_ok_and(|m| m.len() > 1 << 20)
    })
}

/// Spawn `init-weights --seed SEED -o PATH` and wait until it is writing; returns the child
/// and when the writing was seen to start.
fn start_writing(path: &Path, seed: u32) -> (std::process::Child, Instant) {
    let seed = seed.to_string();
    let mut child = strajnet(&["init-weights", "--preset", "paper", "--seed", &seed, "-o"]).arg(path).spawn().unwrap();
    let dir = path.parent().unwrap();
    let name = path.file_name().unwrap().to_str().unwrap();
    while !writing(dir, name) {
        assert!(child.try_wait().unwrap().is_none(), "the writer finished before it was seen writing");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    (child, Instant::now())
}

/// Weights (53 MB, gzip-compressed on the way) written again and again, each writer killed
/// with SIGKILL at a moment spread over its write: the final name always holds the old
/// weights or the complete new ones, never a truncated file.
#[test]
fn a_kill_during_a_large_write_leaves_old_or_new() {
    let dir = tmp("kill");
    let path = dir.join("w.safetensors.gz");
    assert!(strajnet(&["init-weights", "--preset", "paper", "--seed", "1", "-o"]).arg(&path).status().unwrap().success());
    let (mut child, started) = start_writing(&path, 2);
    assert!(child.wait().unwrap().success());
    let span = started.elapsed();
    let size = |p: &Path| TensorFile::open(p).map(|f| f.tensors.values().map(|t| t.bytes.len()).sum::<usize>());
    let seed_of = |p: &Path| TensorFile::open(p).unwrap().meta("strajnet.seed").unwrap().to_string();
    let full = size(&path).unwrap();
    let mut outcomes = Vec::new();
    for i in 0..8u32 {
        let before = seed_of(&path);
        let (mut child, started) = start_writing(&path, i + 3);
        let at = span.mul_f64(f64::from(i) / 8.0);
        std::thread::sleep(at.saturating_sub(started.elapsed()));
        let finished = child.try_wait().unwrap().is_some();
        let _ = child.kill();
        child.wait().unwrap();
        // Old or new, never a truncated file under the final name.
        assert_eq!(size(&path).unwrap(), full, "kill {i}: a complete file");
        let after = seed_of(&path);
        assert!(after == before || after == (i + 3).to_string(), "kill {i}: seed {after}");
        let what = if after == before {
            "old"
        } else if finished {
            "new (finished)"
        } else {
            "new"
        };
        outcomes.push(format!("{:.2} s: {what}", at.as_secs_f64()));
    }
    println!("writing takes {span:?}; kills into the write: {}", outcomes.join(", "));
    // What SIGKILL leaves is hidden temporary files, never the final name.
    let names = listing(&dir);
    assert!(names.iter().all(|n| n == "w.safetensors.gz" || n.starts_with(".w.safetensors.gz.tmp-")), "{names:?}");
    let _ = std::fs::remove_dir_all(dir);
}
