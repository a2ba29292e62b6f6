//! Replays the inputs kept from fuzzing (`tests/fuzz/TARGET/*`, see docs/fuzzing.md) through
//! the fuzz targets' own bodies (`strajnet::testing::fuzz`): each once crashed or hung a
//! parser, and must now come back as an error (or a result), not a panic. Every target also
//! gets a few degenerate inputs, so a target that panics on them fails here first.

use std::path::Path;
use strajnet::testing::fuzz::TARGETS;

#[test]
fn kept_fuzz_inputs_are_errors_not_panics() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz");
    let mut replayed = 0;
    for (name, target) in TARGETS {
        for input in [&b""[..], b"\0", &[0xff; 64], b"\x1f\x8b\x08\0\0\0\0\0", &[0u8; 4096]] {
            target(input);
        }
        let dir = root.join(name);
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for e in entries {
            let path = e.unwrap().path();
            if path.extension().is_some_and(|x| x == "md") {
                continue;
            }
            let bytes = std::fs::read(&path).unwrap();
            println!("{name}: {} ({} bytes)", path.display(), bytes.len());
            target(&bytes);
            replayed += 1;
        }
    }
    println!("{replayed} kept input(s) replayed over {} targets", TARGETS.len());
    // Every kept input belongs to a target of that name.
    for e in std::fs::read_dir(&root).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            let n = e.file_name().into_string().unwrap();
            assert!(TARGETS.iter().any(|(t, _)| *t == n), "tests/fuzz/{n}: no fuzz target of that name");
        }
    }
}
