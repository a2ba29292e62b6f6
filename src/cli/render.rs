//! `strajnet render`: PNG pictures of predictions beside the truth (see docs/metrics.md).

use anyhow::{bail, Context};
use std::path::PathBuf;
use strajnet::config::dims::{MAP, WAYPOINTS};
use strajnet::metrics::{PredictionBatch, TruthBatch};
use strajnet::render::{self, SceneView};
use strajnet::tensors::{check_finite, check_shape, TensorFile};

/// Draw, for every scene and waypoint, the predicted observed (red) and occluded (green)
/// occupancy over the road map, the flow field (hue = direction of motion, brightness = speed)
/// and the flow-traced occupancy, beside the same views of the ground truth when the scene file
/// holds `truth.*`. Writes DIR/<scenario id>-t<k>s.png (k = 1..8 seconds).
#[derive(clap::Args)]
#[command(after_help = "One PNG per scene and waypoint, DIR/<scenario id>-t<k>s.png (k = 1..8 seconds): predicted \
observed (red) and occluded (green) occupancy over the road map (input.map_image), the flow field (hue = direction of \
motion, brightness = speed) and the flow-traced occupancy (the true flow-origin occupancy warped by the flow), beside \
the same views of the truth when SCENES holds truth.*. See docs/metrics.md.")]
pub struct Args {
    /// Model outputs (`output.observed_occupancy`, `output.occluded_occupancy`, `output.flow`)
    pub prediction: PathBuf,
    /// The scene file the prediction was made from (`strajnet scene`): the road map
    /// (`input.map_image`), the truth (`truth.*`, optional) and the scenario ids
    #[arg(long)]
    pub scene: PathBuf,
    /// Output directory (created if needed)
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Only these waypoints (1-8, comma-separated); default all
    #[arg(long, value_delimiter = ',')]
    pub waypoints: Vec<usize>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let pred_file = TensorFile::open(&args.prediction)?;
    let pred = PredictionBatch::from_file(&pred_file).with_context(|| format!("prediction {}", args.prediction.display()))?;
    let scene_file = TensorFile::open(&args.scene)?;
    let map = scene_file.f32("input.map_image")?;
    check_shape("input.map_image", &map.shape, &[None, Some(MAP), Some(MAP), Some(3)])?;
    check_finite("input.map_image", &map)?;
    if map.shape[0] != pred.batch() {
        bail!("the scene file holds {} scene(s), the prediction {}", map.shape[0], pred.batch());
    }
    let truth = if TruthBatch::present(&scene_file) {
        Some(
            TruthBatch::from_file(&scene_file, Some(pred.batch()))
                .with_context(|| format!("truth in {}", args.scene.display()))?,
        )
    } else {
        eprintln!("note: {} holds no truth.*; drawing the prediction only", args.scene.display());
        None
    };
    let ids: Vec<String> = match scene_file.meta("scenario_ids") {
        Some(s) => serde_json::from_str(s)
            .with_context(|| format!("{}: metadata `scenario_ids` is not a JSON list of strings", args.scene.display()))?,
        None => Vec::new(),
    };
    if let Some(&bad) = args.waypoints.iter().find(|&&k| k == 0 || k > WAYPOINTS) {
        bail!("--waypoints: {bad} is not a waypoint (1-{WAYPOINTS})");
    }
    let n_map = MAP * MAP * 3;
    let mut written = 0;
    for b in 0..pred.batch() {
        let view = SceneView {
            name: ids.get(b).cloned().unwrap_or_else(|| format!("scene-{b}")),
            map_image: &map.data[b * n_map..(b + 1) * n_map],
            prediction: pred.scene(b),
            truth: truth.as_ref().map(|t| t.scene(b)),
        };
        if args.waypoints.is_empty() {
            written += render::render_scene(&view, WAYPOINTS, &args.out)?.len();
        } else {
            let scene = match &view.truth {
                Some(t) => Some(strajnet::metrics::scene_metrics(&view.prediction, t, WAYPOINTS, render::SIDE, render::SIDE)?),
                None => None,
            };
            std::fs::create_dir_all(&args.out).with_context(|| args.out.display().to_string())?;
            for &k in &args.waypoints {
                let path = args.out.join(format!("{}-t{k}s.png", render::file_stem(&view.name)));
                render::render_waypoint(&view, k - 1, scene.as_ref()).write_png(&path)?;
                written += 1;
            }
        }
    }
    eprintln!("wrote {written} picture(s) to {}", args.out.display());
    Ok(())
}
