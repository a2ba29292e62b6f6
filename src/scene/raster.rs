//! Our own rasteriser of the road graph: STrajNet's `map_image` input.
//!
//! The authors draw the road graph with matplotlib (Agg, 256 x 256 px at dpi 1, so 1 pt =
//! 1/72 px) in the 256-config cell coordinates (column, row), then flip the image vertically so
//! its rows line up with the occupancy grid. This module draws the same elements, in the same
//! order, colours, widths and frame:
//!
//! | type | element | drawn as |
//! | --- | --- | --- |
//! | 1, 2, 3 | lane centres (bike lane 3) | grey solid lines, 14 x 80 pt (10 x 80 for 3), below the rest |
//! | 6..13 | road lines | white / yellow, solid, dashed or dotted, 1.5..4 x 80 pt |
//! | 15, 16 | road edges | `'y'` solid, 4.5 x 80 pt |
//! | 17 | stop signs | red dots of marker size 40 x 80 pt |
//! | 18, 19 | crosswalks, speed bumps | blue / orange polygons, alpha 0.7 |
//! | lights | current valid traffic lights | circles by state colour at raw world x, y |
//!
//! and draws them the way matplotlib's Agg backend does, step for step: the data-to-pixel
//! transform of the authors' figure, matplotlib's path clean-up (`mpl`: clipping of lines to
//! the canvas, snapping of rectilinear paths, simplification of paths of 128 vertices or more),
//! then Agg itself (`agg`): dashes, the stroke outline (projecting caps, butt caps on
//! dashes, round joins with Agg's inner miter joins; miter joins on patch edges), Bézier
//! flattening of the dots and circles, and the scanline rasteriser (24.8 fixed point, exact
//! area coverage, non-zero rule) with matplotlib's integer "plain" blending. A stroke is one
//! outline, as Agg makes it, filled once: drawing a wide line as separate segment rectangles and
//! join wedges of mixed orientation (our first rasteriser) cancels the winding where a wedge of
//! one sign overlaps a rectangle of the other, which leaves holes inside the roads of real WOMD
//! data, whose lines zig-zag between rounded cells every 1.6 px.
//!
//! Traffic lights are drawn, as by the authors, at their raw world coordinates (radius 120 data
//! units), which puts them far outside the axes in WOMD scenes.

mod agg;
mod mpl;

use super::frame::Frame;
use super::grids::{GridConfig, SdcFrame};
use agg::{Cells, Cmd, LineCap, LineJoin, Path, Rasterizer, Stroker};

/// Side of the map raster in pixels (`map_image` is `[256,256,3]`).
pub const SIZE: usize = 256;

/// The authors' line-width multiplier (`big`).
const BIG: f64 = 80.0;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Dash {
    Solid,
    /// matplotlib's `lines.dashed_pattern` (3.7, 1.6), scaled by the line width.
    Dashed,
    /// `lines.dotted_pattern` (1, 1.65).
    Dotted,
}

/// How the authors' `road_line_map` draws a road-graph type: colour, dash style, width (x 80 pt).
fn style(t: i64) -> Option<([u8; 3], Dash, f32)> {
    const GREY: [u8; 3] = [0x92, 0x95, 0x91]; // xkcd:grey
    const WHITE: [u8; 3] = [255, 255, 255];
    const YELLOW: [u8; 3] = [0xff, 0xff, 0x14]; // xkcd:yellow
    const Y: [u8; 3] = [191, 191, 0]; // 'y' = (0.75, 0.75, 0)
    Some(match t {
        1 | 2 => (GREY, Dash::Solid, 14.0),
        3 => (GREY, Dash::Solid, 10.0),
        6 => (WHITE, Dash::Dashed, 2.0),
        7 | 8 => (WHITE, Dash::Solid, 2.0),
        9 => (YELLOW, Dash::Dashed, 4.0),
        10 => (YELLOW, Dash::Dashed, 2.0),
        11 => (YELLOW, Dash::Solid, 2.0),
        12 => (YELLOW, Dash::Solid, 3.0),
        13 => (YELLOW, Dash::Dotted, 1.5),
        15 | 16 => (Y, Dash::Solid, 4.5),
        17 => ([255, 0, 0], Dash::Solid, 40.0),
        18 => ([0, 0, 255], Dash::Solid, 13.0),
        19 => ([0xf9, 0x73, 0x06], Dash::Solid, 13.0), // xkcd:orange
        _ => return None,
    })
}

/// The authors' `light_state_map` colours by traffic-light state (other states have none).
fn light_color(state: i64) -> Option<[u8; 3]> {
    Some(match state {
        0 => [0, 0, 0],             // 'k', unknown
        1 | 4 | 7 => [255, 0, 0],   // 'r', stop
        2 | 5 | 8 => [191, 191, 0], // 'y', caution
        3 | 6 => [0, 128, 0],       // 'g' = (0, 0.5, 0), go
        _ => return None,
    })
}

/// Map an image byte the way `train.py` reads it: as int8, divided by 256.
pub fn int8_reading(rgb: &[u8]) -> Vec<f32> {
    rgb.iter().map(|&b| (b as i8) as f32 / 256.0).collect()
}

/// matplotlib's `transData` of the authors' figure (256 x 256 in at dpi 1, `tight_layout` pad
/// 1.08 x 10 pt = 0.15 px, axes [0, 256] both ways), as `ax.transData.get_matrix()` reports it:
/// column c goes to `SCALE * c + X0` pixels, row r to `SCALE * r + Y0` (y up). The two offsets
/// differ in their last bits, as matplotlib's layout computes them.
const SCALE: f64 = 255.7 / 256.0;
const X0: f64 = 0.15000000000000002;
const Y0: f64 = 0.15000000000000568;
const CANVAS: f64 = SIZE as f64;
/// The rasteriser's clip box: the axes' box rounded to whole pixels, i.e. the canvas.
const CLIP: (f64, f64, f64, f64) = (0.0, 0.0, CANVAS, CANVAS);

/// Data (column, row) to Agg's pixel coordinates (y down), with the operations of Agg's
/// `conv_transform` on the matrix `draw_path` builds (the data transform, then `scale(1, -1)`
/// and `translate(0, 256)`).
fn device(c: f64, r: f64) -> (f64, f64) {
    (c * SCALE + X0, r * -SCALE + (CANVAS - Y0))
}

/// A polyline in data coordinates as an Agg path in pixels.
fn device_path(pts: &[(f32, f32)]) -> Path {
    pts.iter()
        .enumerate()
        .map(|(i, p)| {
            let (x, y) = device(p.0 as f64, p.1 as f64);
            (if i == 0 { Cmd::MoveTo } else { Cmd::LineTo }, x, y)
        })
        .collect()
}

/// The canvas: opaque RGB (the figure's black background), unflipped (row 0 at the top).
struct Canvas {
    rgb: Vec<u8>,
    ras: Rasterizer,
}

impl Canvas {
    /// Fill `outline` (non-zero rule, clipped to the canvas) in `color` at `alpha`.
    fn fill(&mut self, outline: &[(Cmd, f64, f64)], color: [u8; 3], alpha: u8) {
        self.ras.reset();
        self.ras.add_path(outline);
        let rgb = &mut self.rgb;
        self.ras.cells.sweep(|x, y, cover| {
            if (0..SIZE as i32).contains(&x) && (0..SIZE as i32).contains(&y) {
                let i = (y as usize * SIZE + x as usize) * 3;
                agg::blend_pixel(&mut rgb[i..i + 3], color, alpha, cover);
            }
        });
    }

    /// Blend covers rasterised elsewhere, shifted by whole pixels (Agg's serialized scanlines
    /// rendered at a marker position).
    fn blend_covers(&mut self, covers: &[(i32, i32, u8)], dx: i32, dy: i32, color: [u8; 3]) {
        for &(x, y, cover) in covers {
            let (x, y) = (x + dx, y + dy);
            if (0..SIZE as i32).contains(&x) && (0..SIZE as i32).contains(&y) {
                let i = (y as usize * SIZE + x as usize) * 3;
                agg::blend_pixel(&mut self.rgb[i..i + 3], color, 255, cover);
            }
        }
    }

    /// `ax.plot` of one polyline: matplotlib's clean-up, the dashes, the stroke, one fill.
    fn line(&mut self, pts: &[(f32, f32)], color: [u8; 3], dash: Dash, width_pt: f64) {
        let lw = width_pt / 72.0; // points_to_pixels at dpi 1
        let mut path = mpl::clip(&device_path(pts), CANVAS, CANVAS);
        mpl::snap(&mut path, pts.len(), lw);
        if pts.len() >= 128 {
            path = mpl::simplify(&path, SIMPLIFY_THRESHOLD);
        }
        let outline = match dash {
            Dash::Solid => Stroker::new(lw, LineCap::Square, LineJoin::Round).stroke(&path),
            Dash::Dashed | Dash::Dotted => {
                let (on, off) = if dash == Dash::Dashed { (3.7, 1.6) } else { (1.0, 1.65) };
                // Line2D scales the pattern by the width in points; Agg's dash_to_stroke
                // converts it with dpi / 72.
                let dpi = 1.0 / 72.0;
                let dashes = [on * width_pt * dpi, off * width_pt * dpi];
                Stroker::new(lw, LineCap::Butt, LineJoin::Round).stroke(&agg::dash(&path, &dashes))
            }
        };
        self.fill(&outline, color, 255);
    }

    /// `plt.fill` of one closed polygon (its last point repeats the first and becomes the
    /// CLOSEPOLY vertex): the face, then the 1 pt edge (miter joins), both at `alpha`.
    fn polygon(&mut self, pts: &[(f32, f32)], color: [u8; 3], alpha: u8) {
        let mut path = device_path(pts);
        if path.len() > 1 {
            let n = path.len();
            path[n - 1].0 = Cmd::Close;
        }
        mpl::snap(&mut path, pts.len(), PATCH_EDGE);
        self.fill(&path, color, alpha);
        let edge = Stroker::new(PATCH_EDGE, LineCap::Butt, LineJoin::Miter).stroke(&path);
        self.fill(&edge, color, alpha);
    }
}

/// matplotlib's `path.simplify_threshold`.
const SIMPLIFY_THRESHOLD: f64 = 0.111111111111;
/// A patch's or marker's 1 pt edge, in pixels.
const PATCH_EDGE: f64 = 1.0 / 72.0;

/// matplotlib's unit circle (`Path.unit_circle()`, 8 cubic Béziers) through the affine map
/// `f`, flattened by Agg's `curve4_div` in pixel space: the vertices of a closed outline (the
/// first one repeated at the end).
fn circle(f: impl Fn(f64, f64) -> (f64, f64)) -> Vec<(f64, f64)> {
    const MAGIC: f64 = 0.2652031;
    let sh = 0.5f64.sqrt();
    let m45 = sh * MAGIC;
    let v: [(f64, f64); 25] = [
        (0.0, -1.0),
        (MAGIC, -1.0),
        (sh - m45, -sh - m45),
        (sh, -sh),
        (sh + m45, -sh + m45),
        (1.0, -MAGIC),
        (1.0, 0.0),
        (1.0, MAGIC),
        (sh + m45, sh - m45),
        (sh, sh),
        (sh - m45, sh + m45),
        (MAGIC, 1.0),
        (0.0, 1.0),
        (-MAGIC, 1.0),
        (-sh + m45, sh + m45),
        (-sh, sh),
        (-sh - m45, sh - m45),
        (-1.0, MAGIC),
        (-1.0, 0.0),
        (-1.0, -MAGIC),
        (-sh - m45, -sh + m45),
        (-sh, -sh),
        (-sh + m45, -sh - m45),
        (-MAGIC, -1.0),
        (0.0, -1.0),
    ];
    let p: Vec<(f64, f64)> = v.iter().map(|&(x, y)| f(x, y)).collect();
    let mut out = vec![p[0]];
    for k in 0..8 {
        agg::flatten_cubic(p[3 * k], p[3 * k + 1], p[3 * k + 2], p[3 * k + 3], &mut out);
    }
    out
}

/// A closed path through `pts` (the CLOSEPOLY vertex repeating the first).
fn closed_path(pts: &[(f64, f64)]) -> Path {
    let mut path: Path =
        pts.iter().enumerate().map(|(i, p)| (if i == 0 { Cmd::MoveTo } else { Cmd::LineTo }, p.0, p.1)).collect();
    path.push((Cmd::Close, pts[0].0, pts[0].1));
    path
}

/// Covers of a path rasterised without clipping (a marker), as `(x, y, cover)`.
fn covers_of(path: &[(Cmd, f64, f64)]) -> Vec<(i32, i32, u8)> {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &(_, x, y) in path {
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    if x0 > x1 {
        return Vec::new();
    }
    let (cx0, cy0) = (x0.floor() as i32 - 2, y0.floor() as i32 - 2);
    let (w, h) = (x1.ceil() as i32 + 3 - cx0, y1.ceil() as i32 + 3 - cy0);
    let mut ras = Rasterizer::new(Cells::new(cx0, cy0, w, h), None);
    ras.add_path(path);
    let mut out = Vec::new();
    ras.cells.sweep(|x, y, c| out.push((x, y, c)));
    out
}

/// Polylines of consecutive samples with the same id (the authors' `extract_lines`), closed for
/// polygons (the first point repeated at the end).
fn extract_lines(pts: &[(f32, f32)], ids: &[i64], close: bool) -> Vec<Vec<(f32, f32)>> {
    let mut lines = Vec::new();
    let mut line = Vec::new();
    for i in 0..pts.len() {
        line.push(pts[i]);
        let last = i + 1 == pts.len();
        if last || ids[i + 1] != ids[i] {
            if close {
                line.push(line[0]);
            }
            lines.push(std::mem::take(&mut line));
        }
    }
    lines
}

/// The road-graph raster of `frame` as RGB bytes `[256, 256, 3]` (row = grid row, as the
/// authors store it), in the frame of its ego `sdc`.
pub fn map_image(frame: &Frame, sdc: &SdcFrame) -> Vec<u8> {
    let cfg = GridConfig::DEFAULT;
    let map = &frame.map;
    // The points inside the 256 grid, as rounded cell coordinates.
    let mut kept: Vec<(i64, (f32, f32), i64)> = Vec::new();
    for i in 0..map.len() {
        let (x, y) = sdc.to_frame(map.x[i], map.y[i]);
        let cell = cfg.cell(x, y);
        if cfg.in_fov(cell) {
            kept.push((map.kind[i] as i64, (cell.0 as f32, cell.1 as f32), map.id[i]));
        }
    }
    let mut types: Vec<i64> = kept.iter().map(|k| k.0).collect();
    types.sort_unstable();
    types.dedup();

    let mut canvas =
        Canvas { rgb: vec![0; SIZE * SIZE * 3], ras: Rasterizer::new(Cells::new(0, 0, SIZE as i32, SIZE as i32), Some(CLIP)) };
    // matplotlib draws zorder 1 (lane centres) first, then zorder 2 in order of creation.
    let (lanes, rest): (Vec<i64>, Vec<i64>) = types.iter().partition(|&&t| matches!(t, 1..=3));
    for t in lanes.into_iter().chain(rest) {
        let Some((color, dash, width)) = style(t) else { continue };
        let pts: Vec<(f32, f32)> = kept.iter().filter(|k| k.0 == t).map(|k| k.1).collect();
        let ids: Vec<i64> = kept.iter().filter(|k| k.0 == t).map(|k| k.2).collect();
        let width_pt = width as f64 * BIG;
        match t {
            17 => {
                // Marker '.': matplotlib's circle scaled by markersize / 4 pixels, rasterised once
                // (centred on a pixel centre: +0.5) and stamped at the whole pixels the points
                // fall in; each dot's face, then its 1 pt edge (round joins).
                let r = 0.25 * (width_pt / 72.0);
                let outline = circle(|x, y| (x * r + 0.5, y * -r + 0.5));
                let face = covers_of(&closed_path(&outline[..outline.len() - 1]));
                let edge =
                    Stroker::new(PATCH_EDGE, LineCap::Butt, LineJoin::Round).stroke(&closed_path(&outline[..outline.len() - 1]));
                let edge = covers_of(&edge);
                for p in &pts {
                    let (c, r) = (p.0 as f64, p.1 as f64);
                    let x = (c * SCALE + (X0 + 0.5)).floor() as i32;
                    let y = (r * -SCALE + (CANVAS + 0.5 - Y0)).floor() as i32;
                    canvas.blend_covers(&face, x, y, color);
                    canvas.blend_covers(&edge, x, y, color);
                }
            }
            18 | 19 => {
                for poly in extract_lines(&pts, &ids, true) {
                    canvas.polygon(&poly, color, 179);
                }
            }
            _ => {
                for line in extract_lines(&pts, &ids, false) {
                    canvas.line(&line, color, dash, width_pt);
                }
            }
        }
    }
    // Traffic lights: circles of radius 1.5 x 80 (data units) at the raw world x, y of the
    // current lights, added last (face, then the 1 pt edge with miter joins). With WOMD's
    // world coordinates they fall outside the axes, but a scene near the world origin would
    // show them, as the authors' raster does.
    let lights = &frame.lights;
    for k in 0..lights.len() {
        let Some(color) = light_color(lights.state[k] as i64) else { continue };
        let (lx, ly) = (lights.x[k], lights.y[k]);
        let radius = 1.5 * BIG;
        let c = device(lx, ly);
        let r = radius * SCALE;
        if !(c.0 + r > 0.0 && c.0 - r < CANVAS && c.1 + r > 0.0 && c.1 - r < CANVAS) {
            continue;
        }
        // The patch transform (scale by the radius, translate to the centre) composed with
        // the data transform, then Agg's flip.
        let (sx, tx, ty) = (radius * SCALE, lx * SCALE + X0, CANVAS - (ly * SCALE + Y0));
        let outline = circle(|x, y| (x * sx + tx, y * -sx + ty));
        let path = closed_path(&outline[..outline.len() - 1]);
        canvas.fill(&path, color, 255);
        let edge = Stroker::new(PATCH_EDGE, LineCap::Butt, LineJoin::Miter).stroke(&path);
        canvas.fill(&edge, color, 255);
    }

    // The authors flip the canvas vertically, so rows follow the grid's rows.
    let mut out = vec![0u8; SIZE * SIZE * 3];
    for r in 0..SIZE {
        let src = (SIZE - 1 - r) * SIZE * 3;
        out[r * SIZE * 3..(r + 1) * SIZE * 3].copy_from_slice(&canvas.rgb[src..src + SIZE * 3]);
    }
    out
}

/// Fraction of pixels whose three channels all equal `golden`'s.
pub fn agreement(ours: &[u8], golden: &[u8]) -> f64 {
    let n = ours.len().min(golden.len()) / 3;
    let same = (0..n).filter(|&i| ours[3 * i..3 * i + 3] == golden[3 * i..3 * i + 3]).count();
    same as f64 / n.max(1) as f64
}

/// Fraction of pixels with some channel more than `more_than` away from `golden`'s.
pub fn share_off_by(ours: &[u8], golden: &[u8], more_than: u8) -> f64 {
    let n = ours.len().min(golden.len()) / 3;
    let far = (0..n).filter(|&i| (0..3).any(|c| ours[3 * i + c].abs_diff(golden[3 * i + c]) > more_than)).count();
    far as f64 / n.max(1) as f64
}

/// A side-by-side PNG: ours | golden | difference (white where the pixels differ, scaled
/// absolute difference otherwise dark).
pub fn write_comparison_png(path: &std::path::Path, ours: &[u8], golden: &[u8]) -> crate::error::Result<()> {
    let (w, h) = (SIZE * 3 + 8, SIZE);
    let mut img = vec![40u8; w * h * 3];
    for y in 0..SIZE {
        for x in 0..SIZE {
            let i = (y * SIZE + x) * 3;
            let put = |img: &mut Vec<u8>, ox: usize, px: [u8; 3]| {
                let o = (y * w + ox + x) * 3;
                img[o..o + 3].copy_from_slice(&px);
            };
            let a = [ours[i], ours[i + 1], ours[i + 2]];
            let g = [golden[i], golden[i + 1], golden[i + 2]];
            put(&mut img, 0, a);
            put(&mut img, SIZE + 4, g);
            let d = (0..3).map(|c| (a[c] as i32 - g[c] as i32).unsigned_abs()).max().unwrap_or(0);
            let diff = if d == 0 { [0, 0, 0] } else { [255, (255 - d.min(255) as u8) / 2, 0] };
            put(&mut img, 2 * SIZE + 8, diff);
        }
    }
    let mut file = crate::atomic::AtomicFile::create(path)?;
    let mut enc = png::Encoder::new(&mut file, w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let png_err = |e: png::EncodingError| crate::error::Error::other(path.display(), e);
    enc.write_header().map_err(png_err)?.write_image_data(&img).map_err(png_err)?;
    file.commit().map(drop)
}
