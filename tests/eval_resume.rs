//! Resumable evaluation with real processes: `strajnet eval` killed with SIGKILL at random
//! moments and resumed with `--resume`, several times, ends with exactly the output of an
//! uninterrupted run (the printed metrics, the submission shard byte for byte, the part file);
//! a leftover progress file without `--resume` and a changed input or weights are refused with
//! a message. The seed of the kill points is printed (set STRAJNET_TEST_SEED to replay one).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use strajnet::scene::example::{BytesList, Example, Feature, Kind};
use strajnet::scene::tfrecord;

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes").join(name)
}

fn payloads(path: &Path) -> Vec<Vec<u8>> {
    tfrecord::open(path).unwrap().map(|r| r.unwrap().payload).collect()
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("strajnet-resume-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The real record under another scenario id (so that a submission can hold several).
fn renamed(payload: &[u8], id: &str) -> Vec<u8> {
    use prost::Message;
    let mut ex = Example::decode(payload).unwrap();
    let feature = Feature { kind: Some(Kind::BytesList(BytesList { value: vec![id.as_bytes().to_vec()] })) };
    ex.features.as_mut().unwrap().feature.insert("scenario/id".into(), feature);
    ex.encode_to_vec()
}

/// Two record files, five records with distinct ids (four distinct scenes): a plain file of
/// three and a gzip file of two.
fn make_records(dir: &Path) -> Vec<PathBuf> {
    let syn = payloads(&golden("womd-synth.tfrecord.gz"));
    let real = payloads(&golden("real/motion_data_one_example.tfrecord.gz")).remove(0);
    let mut f0 = Vec::new();
    for p in [&syn[0], &syn[1], &renamed(&real, "resume-a")] {
        tfrecord::write_record(&mut f0, p).unwrap();
    }
    let mut f1 = Vec::new();
    for p in [&syn[2], &renamed(&real, "resume-b")] {
        tfrecord::write_record(&mut f1, p).unwrap();
    }
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut gz, &f1).unwrap();
    let paths = vec![dir.join("f0.tfrecord"), dir.join("f1.tfrecord.gz")];
    std::fs::write(&paths[0], f0).unwrap();
    std::fs::write(&paths[1], gz.finish().unwrap()).unwrap();
    paths
}

fn strajnet(args: &[String]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_strajnet"));
    c.arg("eval").args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

/// A small xorshift generator: the kill points, reproducible from the printed seed.
struct Rng(u64);
impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0 % n.max(1)
    }
}

fn seed() -> u64 {
    std::env::var("STRAJNET_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64 | 1)
}

fn records_done(progress: &Path) -> Option<u64> {
    let text = std::fs::read(progress).ok()?;
    serde_json::from_slice::<serde_json::Value>(&text).ok()?["records"].as_u64()
}

/// Run `args` (which name the outputs) killed `kills` times, resumed after each, then to the
/// end; returns the last run's stdout and what each kill interrupted. Kills alternate between a
/// random moment of up to half of `span` (mostly while the model loads or the first records run)
/// and a random moment just after the run's progress file has advanced (in the middle of the
/// records, with some recorded done), so both kinds are tested in every run.
fn killed_and_resumed(args: &[String], progress: &Path, kills: usize, span: Duration, rng: &mut Rng) -> (String, Vec<String>) {
    let mut log = Vec::new();
    let mut first = true;
    let mut killed = 0;
    while killed < kills {
        let mut a = args.to_vec();
        if !first {
            a.push("--resume".into());
        }
        first = false;
        let done_at_start = records_done(progress).unwrap_or(0);
        let mut child = strajnet(&a).spawn().unwrap();
        let after_progress = killed % 2 == 1;
        // Timed: anywhere in the first half of an uninterrupted run's time (a resumed run has
        // less to do). After progress: up to 100 ms after the progress file names more records.
        let timed = Duration::from_millis(200 + rng.below(span.as_millis() as u64 / 2));
        let extra = Duration::from_millis(rng.below(100));
        let mut kill_at = (!after_progress).then_some(timed);
        let t = Instant::now();
        let finished = loop {
            if kill_at.is_none() && records_done(progress).unwrap_or(0) > done_at_start {
                kill_at = Some(t.elapsed() + extra);
            }
            if kill_at.is_some_and(|k| t.elapsed() >= k) {
                break false;
            }
            if child.try_wait().unwrap().is_some() {
                break true;
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        if finished {
            let out = child.wait_with_output().unwrap();
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            // Finished before the kill: the outputs are complete; start again from nothing.
            log.push(format!("finished before the kill at {:.2} s: start over", t.elapsed().as_secs_f64()));
            println!("{}", log.last().unwrap());
            std::fs::remove_file(progress).ok();
            first = true;
            continue;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        killed += 1;
        let how = if after_progress { "after progress" } else { "timed" };
        let at = t.elapsed().as_secs_f64();
        log.push(format!("killed at {at:.2} s ({how}) with {:?} record(s) recorded done", records_done(progress)));
        println!("{}", log.last().unwrap());
    }
    assert!(
        log.iter().any(|l| l.starts_with("killed") && l.contains("with Some(") && !l.contains("with Some(0)")),
        "no kill came after a record was recorded done: {log:?}"
    );
    let mut a = args.to_vec();
    a.push("--resume".into());
    let out = strajnet(&a).output().unwrap();
    assert!(out.status.success(), "the final resume failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(!progress.exists(), "the progress file is removed at the end");
    (String::from_utf8(out.stdout).unwrap(), log)
}

fn common(records: &[PathBuf], progress: &Path, every: usize) -> Vec<String> {
    let mut a: Vec<String> = records.iter().map(|p| p.display().to_string()).collect();
    a.extend(["--backend", "cpu", "--json", "--checkpoint-every", &every.to_string(), "--progress"].map(String::from));
    a.push(progress.display().to_string());
    a
}

#[test]
fn killed_and_resumed_equals_uninterrupted_with_a_submission() {
    let dir = tmp("whole");
    let records = make_records(&dir);
    let sub = |name: &str| ["--submit".to_string(), dir.join(name).display().to_string()];
    let header = ["--account-name", "a@b.c", "--method-name", "resume"].map(String::from);
    let progress = dir.join("progress.json");

    let t = Instant::now();
    let args = [common(&records, &progress, 2), sub("sub-whole").to_vec(), header.to_vec()].concat();
    let out = strajnet(&args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let span = t.elapsed();
    let whole = String::from_utf8(out.stdout).unwrap();

    let seed = seed();
    println!("kill seed {seed} (STRAJNET_TEST_SEED); an uninterrupted run takes {span:?}");
    let mut rng = Rng(seed);
    let args = [common(&records, &progress, 2), sub("sub-killed").to_vec(), header.to_vec()].concat();
    let (resumed, log) = killed_and_resumed(&args, &progress, 4, span, &mut rng);
    assert!(log.iter().filter(|l| l.starts_with("killed")).count() == 4);
    assert_eq!(resumed, whole, "the resumed run's metrics differ from the uninterrupted run's");
    let shard = strajnet::submit::shard_file_name(0);
    let (a, b) =
        (std::fs::read(dir.join("sub-whole").join(&shard)).unwrap(), std::fs::read(dir.join("sub-killed").join(&shard)).unwrap());
    assert!(a == b, "the submission shards differ ({} and {} bytes)", a.len(), b.len());
    let ids: Vec<String> = strajnet::submit::decode_submission(&b, "killed")
        .unwrap()
        .scenario_predictions
        .into_iter()
        .map(|p| p.scenario_id.unwrap())
        .collect();
    assert_eq!(ids.len(), 5, "{ids:?}");
    let names: Vec<String> =
        std::fs::read_dir(dir.join("sub-killed")).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert_eq!(names, [shard], "no partial file is left");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_killed_shard_resumes_to_the_same_part_and_changes_are_refused() {
    let dir = tmp("shard");
    let records = make_records(&dir);
    let progress = dir.join("progress.json");
    // Three shards over two files: file 0 is shared by two shards, which take every other
    // record; shard 0 evaluates records 0 and 2 of file 0.
    let part =
        |name: &str| ["--shard", "0/3", "--out-part"].map(String::from).into_iter().chain([dir.join(name).display().to_string()]);
    let args: Vec<String> = common(&records, &progress, 1).into_iter().chain(part("part-whole.json")).collect();
    let t = Instant::now();
    let out = strajnet(&args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let span = t.elapsed();

    let seed = seed();
    println!("kill seed {seed} (STRAJNET_TEST_SEED); an uninterrupted shard takes {span:?}");
    let args: Vec<String> = common(&records, &progress, 1).into_iter().chain(part("part-killed.json")).collect();
    let (resumed, log) = killed_and_resumed(&args, &progress, 3, span, &mut Rng(seed));
    assert!(log.iter().filter(|l| l.starts_with("killed")).count() == 3);
    assert_eq!(resumed, String::from_utf8(out.stdout).unwrap());
    let read = |name: &str| {
        let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join(name)).unwrap()).unwrap();
        v.as_object_mut().unwrap().remove("bytes_read"); // a resumed process reads less
        v
    };
    assert_eq!(read("part-killed.json"), read("part-whole.json"));
    assert_eq!(read("part-killed.json")["records"], 2);

    // A leftover progress file: refused without --resume, naming it.
    let mut child = strajnet(&args).spawn().unwrap();
    let t = Instant::now();
    while records_done(&progress).is_none() && t.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(progress.exists(), "a progress file after the first checkpoint");
    let out = strajnet(&args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("progress.json") && err.contains("--resume"), "{err}");

    // Other weights: refused, naming them.
    let seeded: Vec<String> = args.iter().cloned().chain(["--resume", "--seed", "2"].map(String::from)).collect();
    let out = strajnet(&seeded).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("the weights: deterministic seed 2, not deterministic seed 1"), "{err}");

    // A record file rewritten in place (same size, later modification time): refused.
    let f1 = std::fs::OpenOptions::new().write(true).open(&records[1]).unwrap();
    f1.set_modified(std::time::SystemTime::now() + Duration::from_secs(5)).unwrap();
    drop(f1);
    let resume: Vec<String> = args.iter().cloned().chain(["--resume".to_string()]).collect();
    let out = strajnet(&resume).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("f1.tfrecord.gz was modified since"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}
