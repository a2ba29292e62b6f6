//! Randomised robustness: thousands of mutated records through the TFRecord reader, the
//! tf.Example decoder, the WOMD feature checks and (for a sample of those that decode) the whole
//! scene pipeline. Nothing may panic; every failure must be an error.
//!
//! The seed is printed; set STRAJNET_FUZZ_SEED to replay one.

use prost::Message;
use std::path::PathBuf;
use strajnet::config::Preset;
use strajnet::scene::example::{Example, Feature, FloatList, Int64List, Kind};
use strajnet::scene::{self, tfrecord, womd};

/// xorshift64*: small, seedable, good enough to pick mutations.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn seed() -> u64 {
    std::env::var("STRAJNET_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or_else(|| {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(1) | 1
    })
}

fn payloads() -> Vec<Vec<u8>> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes/womd-synth.tfrecord.gz");
    tfrecord::open(&p).unwrap().map(|r| r.unwrap().payload).collect()
}

fn framed(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    tfrecord::write_record(&mut out, payload).unwrap();
    out
}

/// Read every record of `bytes`; decode each good one. Returns (records ok, errors).
fn read_all(bytes: &[u8]) -> (usize, usize) {
    let (mut ok, mut err) = (0, 0);
    for rec in tfrecord::RecordReader::new(bytes, "fuzz") {
        match rec {
            Ok(r) => {
                ok += 1;
                if womd::decode(&r.payload, r.index).is_err() {
                    err += 1;
                }
            }
            Err(e) => {
                assert!(!e.to_string().is_empty());
                err += 1;
            }
        }
    }
    (ok, err)
}

#[test]
fn mutated_framing_never_panics() {
    let seed = seed();
    println!("seed {seed} (STRAJNET_FUZZ_SEED={seed} to replay)");
    let mut rng = Rng(seed);
    let payloads = payloads();
    // A small well-framed file: a few short records and one real one.
    let mut base = Vec::new();
    for p in [&b"short"[..], &payloads[0][..200], &[], &payloads[1]] {
        base.extend(framed(p));
    }
    let mut errors = 0;
    for _ in 0..3000 {
        let mut b = base.clone();
        match rng.below(4) {
            0 => {
                for _ in 0..1 + rng.below(4) {
                    let i = rng.below(b.len());
                    b[i] ^= 1 << rng.below(8);
                }
            }
            1 => b.truncate(rng.below(b.len())),
            2 => {
                // Rewrite the first length field (its CRC stays stale or is recomputed).
                let len = match rng.below(3) {
                    0 => rng.next(),
                    1 => rng.below(64) as u64,
                    _ => u64::MAX - rng.below(16) as u64,
                };
                b[..8].copy_from_slice(&len.to_le_bytes());
                if rng.below(2) == 0 {
                    let crc = tfrecord::masked_crc(&b[..8]);
                    b[8..12].copy_from_slice(&crc.to_le_bytes());
                }
            }
            _ => {
                let i = rng.below(b.len());
                let junk: Vec<u8> = (0..rng.below(40)).map(|_| rng.next() as u8).collect();
                b.splice(i..i, junk);
            }
        }
        errors += read_all(&b).1;
    }
    println!("{errors} errors reported");
    assert!(errors > 0);
}

#[test]
fn mutated_payloads_with_valid_crcs_never_panic() {
    let seed = seed();
    println!("seed {seed} (STRAJNET_FUZZ_SEED={seed} to replay)");
    let mut rng = Rng(seed);
    let payloads = payloads();
    let (mut decoded, mut rejected, mut full) = (0, 0, 0);
    for n in 0..1500 {
        let mut p = payloads[rng.below(3)].clone();
        match rng.below(3) {
            0 => {
                for _ in 0..1 + rng.below(8) {
                    let i = rng.below(p.len());
                    p[i] = rng.next() as u8;
                }
            }
            1 => p.truncate(rng.below(p.len())),
            _ => {
                // Cut a slice out of the middle: lengths inside the message no longer match.
                let i = rng.below(p.len());
                let j = (i + rng.below(64)).min(p.len());
                p.drain(i..j);
            }
        }
        // Framed with correct CRCs, so the reader passes it on to the decoder.
        let bytes = framed(&p);
        let rec = tfrecord::RecordReader::new(&bytes[..], "fuzz").next().unwrap().unwrap();
        match womd::decode(&rec.payload, n) {
            Ok(w) => {
                decoded += 1;
                // The whole pipeline on a sample of them (it takes tens of ms per scene).
                if decoded % 40 == 1 && full < 12 {
                    full += 1;
                    let _ = scene::sample(&w, Preset::Paper);
                }
            }
            Err(e) => {
                rejected += 1;
                assert!(e.to_string().contains(&format!("record {n}")), "{e}");
            }
        }
    }
    println!("{decoded} decoded, {rejected} rejected, {full} run through the whole pipeline");
    assert!(rejected > 0 && decoded > 0);
}

/// Structural mutations of the tf.Example: features removed, resized, retyped, or filled with
/// extreme values; each gives a named error or a sample, never a panic.
#[test]
fn mutated_features_never_panic() {
    let seed = seed();
    println!("seed {seed} (STRAJNET_FUZZ_SEED={seed} to replay)");
    let mut rng = Rng(seed);
    let payloads = payloads();
    let base = Example::decode(&payloads[0][..]).unwrap();
    let names: Vec<String> = {
        let mut v: Vec<String> = base.features.as_ref().unwrap().feature.keys().cloned().collect();
        v.sort();
        v
    };
    let (mut errors, mut samples) = (0, 0);
    for n in 0..40 {
        let mut ex = base.clone();
        let feats = &mut ex.features.as_mut().unwrap().feature;
        let name = &names[rng.below(names.len())];
        let extreme = [f32::NAN, f32::INFINITY, -f32::INFINITY, f32::MAX, -f32::MAX, 1e30, -1e-30, 0.0];
        let f = feats.get_mut(name).unwrap();
        match (rng.below(6), f.kind.as_mut()) {
            (0, _) => {
                feats.remove(name);
            }
            (1, Some(Kind::FloatList(l))) => {
                let k = rng.below(l.value.len() + 1);
                l.value.truncate(k);
            }
            (1, Some(Kind::Int64List(l))) => l.value.push(7),
            (2, Some(Kind::FloatList(l))) => {
                let v = l.value.iter().map(|&x| x as i64).collect();
                f.kind = Some(Kind::Int64List(Int64List { value: v }));
            }
            (2, Some(Kind::Int64List(l))) => {
                let v = l.value.iter().map(|&x| x as f32).collect();
                f.kind = Some(Kind::FloatList(FloatList { value: v }));
            }
            (3, Some(Kind::FloatList(l))) => {
                for _ in 0..1 + rng.below(50) {
                    let i = rng.below(l.value.len());
                    l.value[i] = extreme[rng.below(extreme.len())];
                }
            }
            (3, Some(Kind::Int64List(l))) => {
                for _ in 0..1 + rng.below(50) {
                    let i = rng.below(l.value.len());
                    l.value[i] = [i64::MIN, i64::MAX, -1, 0, 1, 2, 3, 18, 19][rng.below(9)];
                }
            }
            (4, _) => *f = Feature { kind: None },
            _ => {
                // Several SDCs, or none.
                let sdc = feats.get_mut("state/is_sdc").unwrap();
                if let Some(Kind::Int64List(l)) = sdc.kind.as_mut() {
                    let v = if rng.below(2) == 0 { 0 } else { 1 };
                    l.value.iter_mut().take(20).for_each(|x| *x = v);
                }
            }
        }
        match scene::sample_from_record(&ex.encode_to_vec(), n, Preset::Paper) {
            Ok(s) => {
                samples += 1;
                assert!(s.inputs.actors.data.iter().all(|v| v.is_finite()));
                assert!(s.truth.flow.data.iter().all(|v| v.is_finite()));
            }
            Err(e) => {
                errors += 1;
                let msg = e.to_string();
                assert!(msg.contains(&format!("record {n}")), "{msg}");
            }
        }
    }
    println!("{errors} named errors, {samples} samples");
}

#[test]
fn cut_gzip_streams_are_errors() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes/womd-synth.tfrecord.gz");
    let gz = std::fs::read(p).unwrap();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    for (k, cut) in [10usize, 1000, gz.len() / 2, gz.len() - 3].into_iter().enumerate() {
        let path = dir.join(format!("cut-{k}.tfrecord.gz"));
        std::fs::write(&path, &gz[..cut]).unwrap();
        let items: Vec<_> = tfrecord::open(&path).unwrap().collect();
        let last = items.last().expect("at least one item");
        assert!(last.is_err(), "cut at {cut}: no error");
        println!("cut at {cut}: {} good record(s), then: {}", items.len() - 1, last.as_ref().unwrap_err());
        let _ = std::fs::remove_file(path);
    }
}
