//! `strajnet render` on golden data: the road map of record 0 (the authors' raster, stored as
//! the model reads it: int8 codes / 256), the official truth grids and the seeded predictions.
//! Set STRAJNET_KEEP_RENDER=DIR to keep the pictures for a look.

use strajnet::render::{self, panels, SceneView};
use strajnet::tensors::{TensorFile, TensorWriter};

fn golden(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/scenes").join(name)
}

const GRID: [usize; 4] = [1, 8, 256, 256];
const FLOW: [usize; 5] = [1, 8, 256, 256, 2];

struct Files {
    dir: std::path::PathBuf,
    pred: std::path::PathBuf,
    scene: std::path::PathBuf,
    truth_obs: Vec<u8>,
    map: Vec<u8>,
}

/// Write a prediction file and a scene file (map, truth, scenario id) for record 0.
fn files(tag: &str) -> Files {
    let dir = std::env::temp_dir().join(format!("strajnet-render-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let grids = TensorFile::open(golden("record-0-grids.safetensors.gz")).unwrap();
    let inputs = TensorFile::open(golden("record-0-inputs.safetensors.gz")).unwrap();
    let preds = TensorFile::open(golden("metrics-0.safetensors.gz")).unwrap();
    let (_, map) = inputs.u8("map_image").unwrap();
    let map_codes: Vec<f32> = map.iter().map(|&b| (b as i8) as f32 / 256.0).collect();
    let u8_of = |name: &str| grids.u8(&format!("waypoints/vehicles/{name}")).unwrap().1;
    let truth_obs = u8_of("observed_occupancy");
    let pred = dir.join("pred.safetensors");
    let scene = dir.join("scene.safetensors");
    TensorWriter::new()
        .f32("output.observed_occupancy", &GRID, &preds.f32("pred/observed_occupancy").unwrap().data)
        .f32("output.occluded_occupancy", &GRID, &preds.f32("pred/occluded_occupancy").unwrap().data)
        .f32("output.flow", &FLOW, &preds.f32("pred/flow").unwrap().data)
        .write(&pred)
        .unwrap();
    TensorWriter::new()
        .f32("input.map_image", &[1, 256, 256, 3], &map_codes)
        .u8("truth.observed_occupancy", &GRID, &truth_obs)
        .u8("truth.occluded_occupancy", &GRID, &u8_of("occluded_occupancy"))
        .u8("truth.flow_origin_occupancy", &GRID, &u8_of("flow_origin_occupancy"))
        .f32("truth.flow", &FLOW, &grids.f32("waypoints/vehicles/flow").unwrap().data)
        .meta("scenario_ids", r#"["0248922f6360c618"]"#)
        .write(&scene)
        .unwrap();
    Files { dir, pred, scene, truth_obs, map }
}

fn read_png(path: &std::path::Path) -> (usize, usize, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width as usize, info.height as usize, buf)
}

#[test]
fn render_command_draws_prediction_beside_truth() {
    let f = files("cli");
    let out = match std::env::var_os("STRAJNET_KEEP_RENDER") {
        Some(d) => std::path::PathBuf::from(d),
        None => f.dir.join("out"),
    };
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_strajnet"))
        .args(["render", f.pred.to_str().unwrap(), "--scene", f.scene.to_str().unwrap(), "-o", out.to_str().unwrap()])
        .args(["--waypoints", "1,8"])
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    for k in [1usize, 8] {
        let (w, h, rgb) = read_png(&out.join(format!("0248922f6360c618-t{k}s.png")));
        // Three columns, two rows of 256-pixel panels.
        assert_eq!(w, 3 * 256 + 4 * 6);
        assert!(h > 2 * 256);
        // The "true occupancy" panel: row 1, column 0. Its top-left pixel in the picture:
        let (x0, y0) = (6, 26 + (22 + 256 + 6) + 22);
        let px = |x: usize, y: usize| {
            let i = ((y0 + y) * w + x0 + x) * 3;
            [rgb[i], rgb[i + 1], rgb[i + 2]]
        };
        let n = 256 * 256;
        let obs = &f.truth_obs[(k - 1) * n..k * n];
        let (mut red, mut occupied, mut map_ok, mut free) = (0, 0, 0, 0);
        for (i, &o) in obs.iter().enumerate() {
            let (x, y) = (i % 256, i / 256);
            let c = px(x, y);
            if o == 1 {
                occupied += 1;
                red += (c[0] as i32 > c[1] as i32 + 60) as usize;
            } else if i % 97 == 0 {
                // Away from vehicles the panel is the dimmed grey map.
                free += 1;
                let m = &f.map[i * 3..i * 3 + 3];
                let grey = ((0.299 * m[0] as f32 + 0.587 * m[1] as f32 + 0.114 * m[2] as f32) * 0.45).round() as u8;
                map_ok += (c == [grey; 3]) as usize;
            }
        }
        assert!(occupied > 1000);
        assert_eq!(red, occupied, "waypoint {k}: every observed cell is drawn red");
        // Occluded (green) cells are drawn over observed ones; elsewhere the map shows through.
        assert!(map_ok as f64 > 0.95 * free as f64, "waypoint {k}: {map_ok} of {free} free cells show the map");
    }
    if std::env::var_os("STRAJNET_KEEP_RENDER").is_none() {
        let _ = std::fs::remove_dir_all(&f.dir);
    }
}

#[test]
fn prediction_only_has_two_columns() {
    let map = vec![0f32; 256 * 256 * 3];
    let obs = vec![0.25f32; 8 * 256 * 256];
    let flow = vec![1.0f32; 8 * 256 * 256 * 2];
    let view = SceneView {
        name: "x".into(),
        map_image: &map,
        prediction: strajnet::metrics::Prediction { observed_occupancy: &obs, occluded_occupancy: &obs, flow: &flow },
        truth: None,
    };
    let img = render::render_waypoint(&view, 0, None);
    assert_eq!(img.width, 2 * 256 + 3 * 6);
    // Uniform flow (backward (1, 1): moving up-left) at full brightness in the flow panel.
    let c = img.get(6 + 256 + 6 + 100, 26 + 22 + 100);
    assert_eq!(c, panels::flow_color(1.0, 1.0, 2f32.sqrt()));
    assert_eq!(c.iter().copied().max(), Some(255));
}

/// The scene file as `strajnet scene` writes it (the scene pipeline's own map raster and truth).
#[test]
fn render_reads_a_scene_file_written_by_the_scene_pipeline() {
    let f = files("scene");
    let sample =
        strajnet::scene::samples(&golden("womd-synth.tfrecord.gz"), strajnet::Preset::Paper).unwrap().next().unwrap().unwrap();
    let scene_path = f.dir.join("from-scene.safetensors");
    strajnet::scene::write_scene_file(&[sample], strajnet::Preset::Paper, &scene_path).unwrap();
    let out = match std::env::var_os("STRAJNET_KEEP_RENDER") {
        Some(d) => std::path::PathBuf::from(d).join("from-scene"),
        None => f.dir.join("out"),
    };
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_strajnet"))
        .args(["render", f.pred.to_str().unwrap(), "--scene", scene_path.to_str().unwrap(), "-o", out.to_str().unwrap()])
        .args(["--waypoints", "3"])
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let (w, _, _) = read_png(&out.join("0248922f6360c618-t3s.png"));
    assert_eq!(w, 3 * 256 + 4 * 6);
    if std::env::var_os("STRAJNET_KEEP_RENDER").is_none() {
        let _ = std::fs::remove_dir_all(&f.dir);
    }
}
