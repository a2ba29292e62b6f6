//! Embedding strajnet: load a model once, run it on a scene file, print a summary.
//!
//! ```sh
//! cargo run --release --example embed -- [SCENE.safetensors[.gz]] [WEIGHTS.safetensors]
//! ```
//! Without arguments it runs golden case 1 (`tests/golden/case-1.safetensors.gz`) with the
//! deterministic weights of seed 1; a scene file is what `strajnet scene` writes (or any file
//! with the `input.*` tensors).

use strajnet::{Backend, Inputs, Model, ModelOptions, Preset, Weights};

fn main() -> Result<(), strajnet::Error> {
    let mut args = std::env::args().skip(1);
    let scene = args.next().unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/case-1.safetensors.gz").into());
    let inputs = Inputs::open(&scene)?;
    // The preset follows the input's grid (256: paper, 512: challenge) when the weights do not say.
    let preset = Preset::from_grid(inputs.grid()).unwrap_or(Preset::Paper);
    let weights = match args.next() {
        Some(path) => Weights::load(path.as_ref(), None)?,
        None => Weights::deterministic(preset, 1),
    };
    // `Auto`: a hardware GPU when there is one, else the CPU path.
    let model = Model::load(weights, &ModelOptions { backend: Backend::Auto, ..Default::default() })?;
    let mut session = model.session()?;
    let t = std::time::Instant::now();
    let out = session.run(&inputs)?;
    let elapsed = t.elapsed();

    let occupancy = out.observed_occupancy(); // [B, 8, 256, 256], sigmoid of the logits
    let flow = out.flow(); // [B, 8, 256, 256, 2], backward flow in cells
    println!(
        "{scene}: {} scene(s), preset {}, on {}, {:.0} ms",
        out.batch(),
        model.preset(),
        model.describe(),
        elapsed.as_secs_f64() * 1e3
    );
    let cells = 256 * 256;
    for k in 0..8 {
        let p = &occupancy.data[k * cells..(k + 1) * cells];
        let occupied = p.iter().filter(|&&v| v > 0.5).count();
        let f = &flow.data[2 * k * cells..2 * (k + 1) * cells];
        let mean_speed = f.chunks(2).map(|d| (d[0] * d[0] + d[1] * d[1]).sqrt()).sum::<f32>() / cells as f32;
        println!(
            "  waypoint {} ({} s ahead): {occupied:6} cells with observed occupancy > 0.5, mean |flow| {mean_speed:.2} cells",
            k,
            k + 1
        );
    }
    Ok(())
}
