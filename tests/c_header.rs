//! `include/strajnet.h` is what cbindgen (the version pinned in Cargo.toml) generates from
//! `src/capi/` with `cbindgen.toml`, so the checked-in header cannot drift from the code: a
//! function, struct field or constant added, removed or changed in Rust fails this test until
//! the header is regenerated with `STRAJNET_BLESS=1 cargo test --release --test c_header`.
//! (Parsing the sources needs no `capi` build, so this runs in every `cargo test`.)

use std::path::Path;

fn generate(root: &Path) -> String {
    let config = cbindgen::Config::from_file(root.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(root.join("src/capi/mod.rs"))
        .generate()
        .expect("cbindgen could not generate the header from src/capi/");
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).expect("the header is UTF-8")
}

#[test]
fn header_is_generated_from_the_code() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let fresh = generate(root);
    let path = root.join("include/strajnet.h");
    if std::env::var_os("STRAJNET_BLESS").is_some() {
        std::fs::write(&path, &fresh).expect("writing include/strajnet.h");
        return;
    }
    let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
    if checked_in != fresh {
        let line = checked_in.lines().zip(fresh.lines()).position(|(a, b)| a != b);
        let at = line.unwrap_or(checked_in.lines().count().min(fresh.lines().count()));
        panic!(
            "include/strajnet.h differs from what src/capi/ generates, from line {}:\n  checked in: {:?}\n  generated:  {:?}\nregenerate with `STRAJNET_BLESS=1 cargo test --release --test c_header`",
            at + 1,
            checked_in.lines().nth(at).unwrap_or("<end of file>"),
            fresh.lines().nth(at).unwrap_or("<end of file>")
        );
    }
}

/// Every exported function of the sources is declared in the header (a guard on the generator's
/// configuration: an `extern "C"` function cbindgen skipped would otherwise go unnoticed).
#[test]
fn every_exported_function_is_declared() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let header = generate(root);
    let mut exported = 0;
    for entry in std::fs::read_dir(root.join("src/capi")).unwrap() {
        let source = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        for line in source.lines() {
            let Some(rest) = line
                .trim_start()
                .strip_prefix("pub unsafe extern \"C\" fn ")
                .or_else(|| line.trim_start().strip_prefix("pub extern \"C\" fn "))
            else {
                continue;
            };
            let name = &rest[..rest.find('(').unwrap()];
            let declared = header.contains(&format!(" {name}(")) || header.contains(&format!("*{name}("));
            assert!(declared, "`{name}` is not declared in the generated header");
            exported += 1;
        }
    }
    assert!(exported > 30, "only {exported} exported functions found in src/capi/");
}
