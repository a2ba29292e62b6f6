//! Challenge submissions: our shard for the golden predictions decodes to the same messages and
//! arrays as the shard written with Waymo's Python protos; `--pack` makes a real .tar.gz; bad
//! predictions are named errors.

use std::io::Read;
use std::path::{Path, PathBuf};
use strajnet::submit::{self, proto::ChallengeSubmission, SubmissionHeader, SubmissionWriter};
use strajnet::tensors::{TensorFile, TensorWriter};

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/submission").join(name)
}

fn tmp(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("strajnet-submit-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn golden_header() -> SubmissionHeader {
    SubmissionHeader {
        account_name: "someone@example.com".into(),
        unique_method_name: "strajnet-golden".into(),
        authors: vec!["A. Author".into(), "B. Author".into()],
        affiliation: "Example Lab".into(),
        description: "golden submission for tests".into(),
        method_link: "https://example.com/strajnet".into(),
        num_model_parameters: "12.5M".into(),
    }
}

fn golden_ids(pred: &TensorFile) -> Vec<String> {
    serde_json::from_str(pred.meta("scenario_ids").unwrap()).unwrap()
}

/// Compare two submissions after decoding: every header field, the scenario order and ids, and
/// every waypoint's arrays after decompression.
fn assert_same_submission(ours: &ChallengeSubmission, theirs: &ChallengeSubmission) {
    let header = |s: &ChallengeSubmission| ChallengeSubmission { scenario_predictions: vec![], ..s.clone() };
    assert_eq!(header(ours), header(theirs));
    assert_eq!(ours.scenario_predictions.len(), theirs.scenario_predictions.len());
    for (a, b) in ours.scenario_predictions.iter().zip(&theirs.scenario_predictions) {
        assert_eq!(a.scenario_id, b.scenario_id);
        assert_eq!(a.waypoints.len(), 8);
        assert_eq!(b.waypoints.len(), 8);
        for (k, (wa, wb)) in a.waypoints.iter().zip(&b.waypoints).enumerate() {
            let (ua, ub) = (submit::unpack_waypoint(wa).unwrap(), submit::unpack_waypoint(wb).unwrap());
            for (what, x, y) in [("observed", &ua.observed, &ub.observed), ("occluded", &ua.occluded, &ub.occluded)] {
                if let Some(i) = (0..x.len()).find(|&i| x[i] != y[i]) {
                    panic!("{:?} waypoint {k} {what} cell {i}: ours {} golden {}", a.scenario_id, x[i], y[i]);
                }
            }
            if let Some(i) = (0..ua.flow.len()).find(|&i| ua.flow[i] != ub.flow[i]) {
                panic!("{:?} waypoint {k} flow value {i}: ours {} golden {}", a.scenario_id, ua.flow[i], ub.flow[i]);
            }
        }
    }
}

#[test]
fn writer_reproduces_the_golden_shard() {
    let pred = TensorFile::open(golden("predictions.safetensors.gz")).unwrap();
    let (obs, occ, flow) = (
        pred.f32("output.observed_occupancy").unwrap(),
        pred.f32("output.occluded_occupancy").unwrap(),
        pred.f32("output.flow").unwrap(),
    );
    let ids = golden_ids(&pred);
    let dir = tmp("writer");
    let mut w = SubmissionWriter::new(&dir, golden_header(), 0).unwrap();
    let per = 8 * 256 * 256;
    for (b, id) in ids.iter().enumerate() {
        w.add(id, &obs.data[b * per..][..per], &occ.data[b * per..][..per], &flow.data[2 * b * per..][..2 * per]).unwrap();
    }
    let path = w.finish().unwrap();
    assert_eq!(path, dir.join("occupancy_flow_submission.binproto-00000-of-00150"));
    let ours = submit::read_submission(&path).unwrap();
    let theirs = submit::read_submission(&golden("occupancy_flow_submission.binproto-00000-of-00150.gz")).unwrap();
    assert_eq!(theirs.scenario_predictions.len(), 2);
    assert_same_submission(&ours, &theirs);
    // The golden data exercise the rounding: some occupancy is neither 0 nor 255, some flow
    // is non-zero, so the comparison above is not between empty grids.
    let u = submit::unpack_waypoint(&theirs.scenario_predictions[0].waypoints[3]).unwrap();
    assert!(u.observed.iter().any(|&v| v != 0 && v != 255));
    assert!(u.flow.iter().any(|&v| v != 0));
    let _ = std::fs::remove_dir_all(dir);
}

fn pred_ids_json() -> String {
    TensorFile::open(golden("predictions.safetensors.gz")).unwrap().meta("scenario_ids").unwrap().to_string()
}

fn strajnet(args: &[&std::ffi::OsStr]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_strajnet")).args(args).output().unwrap()
}

#[test]
fn cli_submit_then_pack() {
    let dir = tmp("cli");
    let out = dir.join("sub");
    let pred = golden("predictions.safetensors.gz");
    let mut args: Vec<std::ffi::OsString> = vec!["submit".into(), pred.clone().into(), "-o".into(), out.clone().into()];
    for a in [
        "--account-name",
        "someone@example.com",
        "--method-name",
        "strajnet-golden",
        "--authors",
        "A. Author",
        "B. Author",
        "--affiliation",
        "Example Lab",
        "--description",
        "golden submission for tests",
        "--method-link",
        "https://example.com/strajnet",
        "--num-model-parameters",
        "12.5M",
    ] {
        args.push(a.into());
    }
    // No --scene: the ids come from the predictions' own metadata.
    let r = strajnet(&args.iter().map(|a| a.as_os_str()).collect::<Vec<_>>());
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let shard = out.join("occupancy_flow_submission.binproto-00000-of-00150");
    let theirs = submit::read_submission(&golden("occupancy_flow_submission.binproto-00000-of-00150.gz")).unwrap();
    assert_same_submission(&submit::read_submission(&shard).unwrap(), &theirs);

    // With --scene: the ids come from the scene file, and --shard names the file. A scene
    // whose ids differ from those the predictions carry is refused.
    let ids_of = |list: &str| {
        let scene = dir.join(format!("scene-{}.safetensors", list.len()));
        TensorWriter::new().meta("scenario_ids", list).u8("dummy", &[1], &[0]).write(&scene).unwrap();
        scene
    };
    let other = ids_of(r#"["aaaa", "bbbb"]"#);
    let mut args2 = args.clone();
    args2.extend(["--scene".into(), other.into(), "--shard".into(), "7".into()]);
    let r = strajnet(&args2.iter().map(|a| a.as_os_str()).collect::<Vec<_>>());
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("different scenario ids"), "{}", String::from_utf8_lossy(&r.stderr));
    let same = ids_of(pred_ids_json().as_str());
    let mut args2 = args.clone();
    args2.extend(["--scene".into(), same.into(), "--shard".into(), "7".into()]);
    let r = strajnet(&args2.iter().map(|a| a.as_os_str()).collect::<Vec<_>>());
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s7 = submit::read_submission(&out.join("occupancy_flow_submission.binproto-00007-of-00150")).unwrap();
    let ids: Vec<_> = s7.scenario_predictions.iter().map(|p| p.scenario_id.clone().unwrap()).collect();
    assert_eq!(ids, ["0248922f6360c618", "3d63edc20a45a9d5"]);

    // --pack: a gzip-compressed tar holding both shards, byte for byte.
    let archive = dir.join("submission.tar.gz");
    let r = strajnet(&["submit".as_ref(), "--pack".as_ref(), out.as_os_str(), "-o".as_ref(), archive.as_os_str()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let raw = std::fs::read(&archive).unwrap();
    assert_eq!(&raw[..2], &[0x1f, 0x8b], "gzip magic");
    let mut tar = tar::Archive::new(flate2::read::GzDecoder::new(&raw[..]));
    let mut names = Vec::new();
    for entry in tar.entries().unwrap() {
        let mut entry = entry.unwrap();
        let name = entry.path().unwrap().to_string_lossy().into_owned();
        let mut bytes = Vec::new();
        entry.read_to_end(&mut bytes).unwrap();
        assert_eq!(bytes, std::fs::read(out.join(&name)).unwrap(), "{name}");
        names.push(name);
    }
    assert_eq!(names, ["occupancy_flow_submission.binproto-00000-of-00150", "occupancy_flow_submission.binproto-00007-of-00150"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_predictions_are_named_errors() {
    let dir = tmp("bad");
    let n = 8 * 256 * 256;
    let ok = vec![0.25f32; n];
    let flow = vec![1.5f32; 2 * n];
    let mut w = SubmissionWriter::new(&dir, golden_header(), 3).unwrap();
    // NaN probability: names the scenario, waypoint and cell.
    let mut nan = ok.clone();
    nan[2 * 65536 + 5 * 256 + 9] = f32::NAN;
    let e = w.add("scn-nan", &nan, &ok, &flow).unwrap_err().to_string();
    assert!(e.contains("scn-nan") && e.contains("waypoint 2") && e.contains("row 5, col 9"), "{e}");
    // A probability above 1.
    let mut big = ok.clone();
    big[0] = 1.5;
    assert!(w.add("scn-big", &ok, &big, &flow).unwrap_err().to_string().contains("occluded"));
    // NaN flow.
    let mut fnan = flow.clone();
    fnan[2 * n - 1] = f32::NAN;
    let e = w.add("scn-flow", &ok, &ok, &fnan).unwrap_err().to_string();
    assert!(e.contains("flow of waypoint 7") && e.contains("row 255, col 255"), "{e}");
    // Wrong sizes.
    assert!(w.add("scn-short", &ok[..10], &ok, &flow).unwrap_err().to_string().contains("observed has 10 values"));
    // A good one, then its duplicate.
    w.add("scn-1", &ok, &ok, &flow).unwrap();
    assert!(w.add("scn-1", &ok, &ok, &flow).unwrap_err().to_string().contains("twice"));
    assert_eq!(w.len(), 1);
    let s = submit::read_submission(&w.finish().unwrap()).unwrap();
    assert_eq!(s.scenario_predictions.len(), 1);
    let u = submit::unpack_waypoint(&s.scenario_predictions[0].waypoints[0]).unwrap();
    // 0.25 * 255 = 63.75 -> 64; 1.5 -> 2 (half to even).
    assert!(u.observed.iter().all(|&v| v == 64) && u.flow.iter().all(|&v| v == 2));

    assert!(SubmissionWriter::new(&dir, golden_header(), 150).is_err());
    let mut h = golden_header();
    h.account_name.clear();
    assert!(SubmissionWriter::new(&dir, h, 0).unwrap_err().to_string().contains("account_name"));

    // CLI: ids that do not match the batch, and packing an empty directory.
    let scene = dir.join("scene.safetensors");
    TensorWriter::new().meta("scenario_ids", r#"["only-one"]"#).u8("dummy", &[1], &[0]).write(&scene).unwrap();
    let pred = golden("predictions.safetensors.gz");
    let r = strajnet(&[
        "submit".as_ref(),
        pred.as_os_str(),
        "--scene".as_ref(),
        scene.as_os_str(),
        "-o".as_ref(),
        dir.as_os_str(),
        "--account-name".as_ref(),
        "a@b".as_ref(),
        "--method-name".as_ref(),
        "m".as_ref(),
        "--num-model-parameters".as_ref(),
        "1M".as_ref(),
    ]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("1 scenario ids for a batch of 2"));
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let r = strajnet(&["submit".as_ref(), "--pack".as_ref(), empty.as_os_str(), "-o".as_ref(), dir.join("x.tar.gz").as_os_str()]);
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("no occupancy_flow_submission"));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn parameter_counts_are_formatted_for_the_server() {
    assert_eq!(submit::format_parameter_count(12_510_452), "12.5M");
    assert_eq!(submit::format_parameter_count(13_277_788), "13.3M");
    assert_eq!(submit::format_parameter_count(200_000), "200K");
}

fn submit_args(pred: &Path, out: &Path) -> Vec<std::ffi::OsString> {
    let mut a: Vec<std::ffi::OsString> = vec!["submit".into(), pred.into(), "-o".into(), out.into()];
    for s in ["--account-name", "someone@example.com", "--method-name", "strajnet-golden", "--num-model-parameters", "12.5M"] {
        a.push(s.into());
    }
    a
}

fn run_ok(args: &[std::ffi::OsString]) {
    let r = strajnet(&args.iter().map(|a| a.as_os_str()).collect::<Vec<_>>());
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

#[test]
fn plain_predictions_are_read_by_seeking_and_logits_work_too() {
    let dir = tmp("plain");
    // The golden predictions as an uncompressed file: the CLI seeks per scenario.
    let pred = TensorFile::open(golden("predictions.safetensors.gz")).unwrap();
    let plain = dir.join("pred.safetensors");
    let mut w = TensorWriter::new();
    for (name, t) in &pred.tensors {
        w.raw(name, t.dtype, &t.shape, t.bytes.clone());
    }
    w.meta("scenario_ids", pred.meta("scenario_ids").unwrap());
    w.write(&plain).unwrap();
    run_ok(&submit_args(&plain, &dir.join("a")));
    let ours = submit::read_submission(&dir.join("a/occupancy_flow_submission.binproto-00000-of-00150")).unwrap();
    let theirs = submit::read_submission(&golden("occupancy_flow_submission.binproto-00000-of-00150.gz")).unwrap();
    let strip = |s: &ChallengeSubmission| ChallengeSubmission {
        authors: vec![],
        affiliation: None,
        description: None,
        method_link: None,
        ..s.clone()
    };
    assert_same_submission(&strip(&ours), &strip(&theirs));

    // A file holding only `output.logits` (seeded values, seed printed): the CLI derives the
    // grids through `Outputs`, exactly as the writer does when given them directly.
    let seed = 20261213u64;
    println!("logits seed {seed}");
    let mut state = seed;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 20.0
    };
    let logits: Vec<f32> = (0..256 * 256 * 32).map(|_| next()).collect();
    let lfile = dir.join("logits.safetensors");
    TensorWriter::new()
        .f32("output.logits", &[1, 256, 256, 32], &logits)
        .meta("scenario_ids", r#"["lg"]"#)
        .write(&lfile)
        .unwrap();
    run_ok(&submit_args(&lfile, &dir.join("b")));
    let o = strajnet::io::Outputs {
        logits: strajnet::tensors::Array::new(&[1, 256, 256, 32], logits),
        intermediates: Default::default(),
    };
    let mut wr = SubmissionWriter::new(
        &dir.join("c"),
        SubmissionHeader {
            account_name: "someone@example.com".into(),
            unique_method_name: "strajnet-golden".into(),
            num_model_parameters: "12.5M".into(),
            ..Default::default()
        },
        0,
    )
    .unwrap();
    wr.add("lg", &o.observed_occupancy().data, &o.occluded_occupancy().data, &o.flow().data).unwrap();
    let direct = submit::read_submission(&wr.finish().unwrap()).unwrap();
    let via_cli = submit::read_submission(&dir.join("b/occupancy_flow_submission.binproto-00000-of-00150")).unwrap();
    assert_same_submission(&via_cli, &direct);
    let _ = std::fs::remove_dir_all(dir);
}
