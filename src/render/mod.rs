//! Pictures of predictions (and the truth): per waypoint, the views of the paper's qualitative
//! figure side by side, as PNG files a person reads at a glance (see docs/metrics.md).
//!
//! One picture per scene and waypoint: columns occupancy | flow | flow-traced occupancy; rows
//! prediction, then ground truth when it is known, each panel labelled with that waypoint's
//! metrics; a legend at the bottom. The flow-traced occupancy is the true flow-origin occupancy
//! (all vehicles one second earlier) warped by the flow, the factor of Waymo's flow-grounded
//! metrics ([`crate::metrics::warp`]); without truth there is no origin, so the column is left out.

pub mod font;
pub mod image;
pub mod panels;

pub use image::Image;

use crate::error::{Error, Result};
use crate::metrics::{self, warp, Metric, Prediction, Truth};
use font::draw_text;
use std::path::{Path, PathBuf};

/// Side of the output grid and the map.
pub const SIDE: usize = 256;
const GAP: usize = 6;
const HEADER: usize = 22;
const TITLE: usize = 26;
const LEGEND: usize = 50;
const BG: [u8; 3] = [16, 16, 16];
const TEXT: [u8; 3] = [235, 235, 235];
const DIM_TEXT: [u8; 3] = [170, 170, 170];

/// Everything drawn for one scene.
pub struct SceneView<'a> {
    /// Used in titles and file names (the scenario id, or `scene-<b>`).
    pub name: String,
    /// `input.map_image` of the scene, `[256,256,3]`.
    pub map_image: &'a [f32],
    /// The predicted grids of every waypoint: occupancy probabilities `[K,256,256]`, backward
    /// flow `[K,256,256,2]` in cells.
    pub prediction: Prediction<'a>,
    /// The true grids, when known: they add the truth row, the flow-traced column and the
    /// metrics in the panel labels.
    pub truth: Option<Truth<'a>>,
}

fn grid(s: &[f32], k: usize, per: usize) -> &[f32] {
    &s[k * per..(k + 1) * per]
}

fn fmt(v: Option<f32>) -> String {
    v.map_or("-".into(), |x| format!("{x:.2}"))
}

/// Draw waypoint `k` (0-based; t = k + 1 seconds) of a scene. `scene` are its metrics, when the
/// truth is known.
///
/// The grids are not checked here: ones shorter than waypoint `k` needs panic
/// ([`render_scene`] checks them first).
pub fn render_waypoint(view: &SceneView, k: usize, scene: Option<&metrics::SceneMetrics>) -> Image {
    let n = SIDE * SIDE;
    let map = panels::map_bytes(view.map_image);
    let p = &view.prediction;
    let (p_obs, p_occ, p_flow) = (grid(p.observed_occupancy, k, n), grid(p.occluded_occupancy, k, n), grid(p.flow, k, 2 * n));
    let cols = if view.truth.is_some() { 3 } else { 2 };
    let rows = if view.truth.is_some() { 2 } else { 1 };
    let width = cols * SIDE + (cols + 1) * GAP;
    let height = TITLE + rows * (HEADER + SIDE + GAP) + LEGEND;
    let mut img = Image::new(width, height, BG);
    draw_text(&mut img, GAP, 6, &format!("{}   T = +{} S (WAYPOINT {})", view.name, k + 1, k + 1), TEXT, 2);

    // One flow scale for prediction and truth: the largest true speed, else the predicted one.
    let max_mag = |f: &[f32]| f.chunks_exact(2).map(|v| (v[0] * v[0] + v[1] * v[1]).sqrt()).fold(0f32, f32::max);
    let scale = match &view.truth {
        Some(t) => max_mag(grid(t.flow, k, 2 * n)),
        None => 0.0,
    };
    let scale = if scale > 0.0 { scale } else { max_mag(p_flow).max(1e-6) };

    let value = |m: Metric| scene.and_then(|s| s.per_waypoint[k][m.index()]);
    let panel = |img: &mut Image, row: usize, col: usize, title: &str, sub: &str, pic: &Image| {
        let (x, y) = (GAP + col * (SIDE + GAP), TITLE + row * (HEADER + SIDE + GAP));
        draw_text(img, x, y + 1, title, TEXT, 1);
        draw_text(img, x, y + 11, sub, DIM_TEXT, 1);
        img.blit(pic, x, y + HEADER);
    };

    panel(
        &mut img,
        0,
        0,
        "PREDICTED OCCUPANCY",
        &if scene.is_some() {
            format!(
                "AUC/IOU  OBS {}/{}  OCC {}/{}",
                fmt(value(Metric::ObservedAuc)),
                fmt(value(Metric::ObservedIou)),
                fmt(value(Metric::OccludedAuc)),
                fmt(value(Metric::OccludedIou))
            )
        } else {
            String::new()
        },
        &panels::occupancy(&map, SIDE, p_obs, p_occ),
    );
    let epe = if scene.is_some() { format!("EPE {}  ", fmt(value(Metric::FlowEpe))) } else { String::new() };
    panel(
        &mut img,
        0,
        1,
        "PREDICTED FLOW",
        &format!("{epe}FULL BRIGHTNESS: {scale:.1} CELLS"),
        &panels::flow(&map, SIDE, p_flow, scale),
    );

    if let Some(t) = &view.truth {
        let (t_obs, t_occ, t_flow) = (grid(t.observed_occupancy, k, n), grid(t.occluded_occupancy, k, n), grid(t.flow, k, 2 * n));
        let origin = grid(t.flow_origin_occupancy, k, n);
        panel(
            &mut img,
            0,
            2,
            "PREDICTED FLOW-TRACED OCCUPANCY",
            &format!(
                "AUC {}  IOU {}  (ORIGIN BY PRED. FLOW)",
                fmt(value(Metric::FlowWarpedOccupancyAuc)),
                fmt(value(Metric::FlowWarpedOccupancyIou))
            ),
            &panels::traced(&map, SIDE, &warp::flow_warp(origin, p_flow, SIDE, SIDE)),
        );
        panel(&mut img, 1, 0, "TRUE OCCUPANCY", "", &panels::occupancy(&map, SIDE, t_obs, t_occ));
        panel(&mut img, 1, 1, "TRUE FLOW", "", &panels::flow(&map, SIDE, t_flow, scale));
        panel(
            &mut img,
            1,
            2,
            "TRUE FLOW-TRACED OCCUPANCY",
            "ORIGIN (T - 1 S) WARPED BY THE TRUE FLOW",
            &panels::traced(&map, SIDE, &warp::flow_warp(origin, t_flow, SIDE, SIDE)),
        );
    }

    // Legend.
    let y = height - LEGEND + 8;
    let mut x = GAP;
    for (color, label) in [(panels::RED, "OBSERVED"), (panels::GREEN, "OCCLUDED"), (panels::ORANGE, "FLOW-TRACED")] {
        img.fill_rect(x, y + 8, 14, 14, color);
        draw_text(&mut img, x + 20, y + 12, label, TEXT, 1);
        x += 20 + font::text_width(label, 1) + 18;
    }
    img.blit(&panels::flow_wheel(34), x, y);
    draw_text(&mut img, x + 42, y + 6, "FLOW: HUE = DIRECTION OF MOTION", TEXT, 1);
    draw_text(&mut img, x + 42, y + 18, "BRIGHTNESS = SPEED (SQUARE ROOT)", DIM_TEXT, 1);
    img
}

/// Check that a view's grids have the sizes drawing needs.
fn check(view: &SceneView, waypoints: usize) -> Result<()> {
    let n = waypoints * SIDE * SIDE;
    if view.map_image.len() != SIDE * SIDE * 3 {
        return Err(Error::tensor("input.map_image", format!("{} values, expected 256x256x3", view.map_image.len())));
    }
    let p = &view.prediction;
    for (name, len, want) in [
        ("output.observed_occupancy", p.observed_occupancy.len(), n),
        ("output.occluded_occupancy", p.occluded_occupancy.len(), n),
        ("output.flow", p.flow.len(), 2 * n),
    ] {
        if len != want {
            return Err(Error::tensor(name, format!("{len} values, expected {want}")));
        }
    }
    Ok(())
}

/// Draw every waypoint of a scene into `dir` as `<name>-t<k+1>s.png` (the name through
/// [`file_stem`]; `dir` is created if missing); returns the paths.
///
/// Returns [`Error::Tensor`] when the map or a predicted grid does not have the size of
/// `waypoints` waypoints of 256 x 256, the errors of [`metrics::scene_metrics`] (grid sizes and
/// values of prediction and truth) when the truth is known, and [`Error::Io`] /
/// [`Error::Format`] when a file cannot be written.
pub fn render_scene(view: &SceneView, waypoints: usize, dir: &Path) -> Result<Vec<PathBuf>> {
    check(view, waypoints)?;
    let scene = match &view.truth {
        Some(t) => Some(metrics::scene_metrics(&view.prediction, t, waypoints, SIDE, SIDE)?),
        None => None,
    };
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir.display(), e))?;
    let mut paths = Vec::new();
    for k in 0..waypoints {
        let path = dir.join(format!("{}-t{}s.png", file_stem(&view.name), k + 1));
        render_waypoint(view, k, scene.as_ref()).write_png(&path)?;
        paths.push(path);
    }
    Ok(paths)
}

/// A scene name made safe for a file name: every character other than an ASCII letter, digit,
/// `-` or `_` becomes `_`.
///
/// ```
/// assert_eq!(strajnet::render::file_stem("scene 7/a.b"), "scene_7_a_b");
/// ```
pub fn file_stem(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}
