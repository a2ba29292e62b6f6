//! A live replay: a recorded WOMD scenario fed to the engine the way a driving stack would feed
//! it, one `Frame` per 100 ms.
//!
//! For every step of the recording that has 10 past steps (81 frames for a 91-step record) the
//! frame holds the agents' states up to that step and nothing later (`Scene::frame_at`). Each
//! frame goes through three stages, timed separately:
//! - frame → inputs: validation, the ego-frame grids, the actor features and the road raster
//!   (`FrameInputs::new`, one thread);
//! - model: one forward pass on a `Session`;
//! - read-back: the predicted occupancy around the ego in world coordinates (a 60 m x 60 m
//!   lattice of points, every waypoint) through the frame's `Georef`.
//!
//! It prints each stage's p50 / p99 / max latency and the process's resident memory, which must
//! stay flat after the first frames. `--apng FILE` writes the replay as an animated PNG: the road
//! raster, the agents' boxes and the predicted occupancy one second ahead.
//!
//! ```sh
//! cargo run --release --example live                            # the real WOMD test record
//! cargo run --release --example live -- --apng replay.png --backend gpu RECORDS.tfrecord
//! ```

use clap::Parser;
use std::path::PathBuf;
use std::time::Instant;
use strajnet::scene::georef::{Georef, Grid};
use strajnet::scene::{self, tfrecord, Frame, FrameInputs};
use strajnet::{Backend, Model, ModelOptions, Preset, Weights};

#[derive(Parser)]
#[command(about = "Replay a WOMD record frame by frame through the engine, with latency percentiles")]
struct Args {
    /// A TFRecord file of WOMD `tf.Example` or `Scenario` records (plain or gzip)
    #[arg(default_value = "tests/golden/scenes/real/motion_data_one_example.tfrecord.gz")]
    records: PathBuf,
    /// The record to replay (0-based)
    #[arg(long, default_value_t = 0)]
    index: usize,
    /// Weights file (safetensors); default: the deterministic weights of `--seed`
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Seed of the deterministic weights
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Model preset: paper (256 input grid) or challenge (512)
    #[arg(long, default_value = "paper")]
    preset: Preset,
    /// cpu, gpu or auto
    #[arg(long, default_value = "cpu")]
    backend: Backend,
    /// Replay only the first N frames
    #[arg(long)]
    frames: Option<usize>,
    /// Write the replay as an animated PNG (10 frames per second)
    #[arg(long, value_name = "FILE")]
    apng: Option<PathBuf>,
}

/// Resident set size of this process, bytes (Linux; 0 elsewhere).
fn rss_bytes() -> u64 {
    let page = 4096;
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1).and_then(|v| v.parse::<u64>().ok()))
        .map_or(0, |pages| pages * page)
}

/// `p50 / p99 / max` of millisecond samples.
fn percentiles(samples: &[f64]) -> String {
    let mut v = samples.to_vec();
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() as f64 - 1.0) * q).round() as usize];
    format!("p50 {:7.2}  p99 {:7.2}  max {:7.2} ms", at(0.5), at(0.99), v[v.len() - 1])
}

/// World points on a lattice around the ego: 61 x 61 points 1 m apart.
fn points_around(frame: &Frame) -> Vec<[f64; 2]> {
    let h = &frame.agents.history;
    let i = h.at(frame.ego, scene::frame::CURRENT);
    let (x, y) = (h.x[i], h.y[i]);
    (-30..=30).flat_map(|dy| (-30..=30).map(move |dx| [x + dx as f64, y + dy as f64])).collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let record = tfrecord::open(&args.records)?
        .nth(args.index)
        .ok_or_else(|| format!("{}: no record {}", args.records.display(), args.index))??;
    let recorded = scene::decode_record(&record.payload, record.index)?;
    let weights = match &args.weights {
        Some(p) => Weights::load(p, Some(args.preset))?,
        None => Weights::deterministic(args.preset, args.seed),
    };
    let model = Model::load(weights, &ModelOptions { backend: args.backend, ..ModelOptions::default() })?;
    let mut session = model.session()?;
    let steps: Vec<usize> = recorded.replay_steps().take(args.frames.unwrap_or(usize::MAX)).collect();
    println!(
        "replaying `{}` ({} agents, {} map points): {} frames, preset {}, {}",
        recorded.frame.scenario_id,
        recorded.frame.agents.len(),
        recorded.frame.map.len(),
        steps.len(),
        args.preset,
        model.describe()
    );

    let mut animation = args.apng.as_ref().map(|_| Vec::new());
    let (mut build, mut run, mut read) = (Vec::new(), Vec::new(), Vec::new());
    let mut rss = Vec::new();
    let mut skipped = 0;
    for &step in &steps {
        let frame = recorded.frame_at(step).expect("a replay step");
        let t0 = Instant::now();
        let inputs = match FrameInputs::new(&frame, args.preset) {
            Ok(i) => i,
            Err(e) => {
                // The ego is not valid at every step of every record.
                eprintln!("step {step}: {e}");
                skipped += 1;
                continue;
            }
        };
        let t1 = Instant::now();
        let outputs = session.run(&inputs.inputs)?;
        let t2 = Instant::now();
        let georef = Georef::new(&frame, args.preset)?;
        let points = points_around(&frame);
        let mut occupied = 0;
        for k in 0..8 {
            let occ = georef.occupancy_at(&outputs, 0, k, &points)?;
            occupied += occ.observed.iter().zip(&occ.occluded).filter(|(o, c)| **o + **c > 0.5).count();
        }
        let t3 = Instant::now();
        build.push((t1 - t0).as_secs_f64() * 1e3);
        run.push((t2 - t1).as_secs_f64() * 1e3);
        read.push((t3 - t2).as_secs_f64() * 1e3);
        rss.push(rss_bytes());
        if let Some(frames) = animation.as_mut() {
            frames.push(picture::frame(&frame, &inputs, &outputs, &georef, step));
        }
        if step % 10 == 0 {
            println!("step {step}: {occupied} of {} lattice points occupied over the 8 waypoints", points.len() * 8);
        }
    }
    if build.is_empty() {
        return Err("no frame could be built".into());
    }
    println!("frames replayed: {} ({skipped} skipped: ego not valid)", build.len());
    println!("frame -> inputs  {}", percentiles(&build));
    println!("model            {}", percentiles(&run));
    println!("read-back        {}", percentiles(&read));
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    let settled = rss.len().min(5);
    let after = &rss[settled - 1..];
    let (lo, hi) = (after.iter().min().copied().unwrap_or(0), after.iter().max().copied().unwrap_or(0));
    println!(
        "resident memory: {:.1} MiB after {settled} frames, {:.1} .. {:.1} MiB from then on (growth {:.2} MiB)",
        mib(rss[settled - 1]),
        mib(lo),
        mib(hi),
        mib(hi) - mib(rss[settled - 1])
    );
    if let (Some(path), Some(frames)) = (&args.apng, animation) {
        picture::write_apng(path, &frames)?;
        println!("wrote {} ({} frames, 10 per second)", path.display(), frames.len());
    }
    Ok(())
}

/// The replay's animation frames.
mod picture {
    use super::*;
    use strajnet::render::{panels, Image};

    /// Pixels per grid cell in the animation.
    const SCALE: usize = 2;

    /// One picture: the road raster, the predicted occupancy one second ahead (observed in
    /// red, occluded in green), the agents' current boxes (the ego in yellow), the step.
    pub fn frame(frame: &Frame, inputs: &FrameInputs, outputs: &strajnet::Outputs, georef: &Georef, step: usize) -> Image {
        let n = 256 * 256;
        let observed = outputs.observed_occupancy();
        let occluded = outputs.occluded_occupancy();
        let base = panels::occupancy(&inputs.map_rgb, 256, &observed.data[..n], &occluded.data[..n]);
        let mut img = Image::new(256 * SCALE, 256 * SCALE, [0, 0, 0]);
        for y in 0..256 * SCALE {
            for x in 0..256 * SCALE {
                img.set(x, y, base.get(x / SCALE, y / SCALE));
            }
        }
        let h = &frame.agents.history;
        for a in 0..frame.agents.len() {
            let i = h.at(a, scene::frame::CURRENT);
            if !h.valid[i] {
                continue;
            }
            let color = if a == frame.ego { [255, 230, 0] } else { [240, 240, 240] };
            draw_box(&mut img, georef, [h.x[i], h.y[i]], h.heading[i] as f64, [h.length[i] as f64, h.width[i] as f64], color);
        }
        strajnet::render::font::draw_text(&mut img, 6, 6, &format!("t = {:.1} s", step as f64 / 10.0), [255, 255, 255], 2);
        img
    }

    /// The outline of an agent's box, drawn point by point in the output grid.
    fn draw_box(img: &mut Image, georef: &Georef, centre: [f64; 2], heading: f64, size: [f64; 2], color: [u8; 3]) {
        let (c, s) = (heading.cos(), heading.sin());
        let corner =
            |u: f64, v: f64| [centre[0] + c * u * size[0] - s * v * size[1], centre[1] + s * u * size[0] + c * v * size[1]];
        let corners = [corner(0.5, 0.5), corner(0.5, -0.5), corner(-0.5, -0.5), corner(-0.5, 0.5)];
        for k in 0..4 {
            let (p, q) = (corners[k], corners[(k + 1) % 4]);
            for t in 0..=24 {
                let f = t as f64 / 24.0;
                let cell = georef.world_to_cell(Grid::Output, p[0] + (q[0] - p[0]) * f, p[1] + (q[1] - p[1]) * f);
                let (x, y) = ((cell.col + 0.5) * SCALE as f64, (cell.row + 0.5) * SCALE as f64);
                if x >= 0.0 && y >= 0.0 && (x as usize) < img.width && (y as usize) < img.height {
                    img.set(x as usize, y as usize, color);
                }
            }
        }
    }

    /// An animated PNG of `frames` (all the same size), 100 ms per frame, looping.
    pub fn write_apng(path: &std::path::Path, frames: &[Image]) -> Result<(), Box<dyn std::error::Error>> {
        let file = std::io::BufWriter::new(std::fs::File::create(path)?);
        let mut enc = png::Encoder::new(file, frames[0].width as u32, frames[0].height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_animated(frames.len() as u32, 0)?;
        enc.set_frame_delay(1, 10)?;
        let mut writer = enc.write_header()?;
        for f in frames {
            writer.write_image_data(&f.rgb)?;
        }
        writer.finish()?;
        Ok(())
    }
}
