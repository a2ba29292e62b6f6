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
//! Lines have round joins and projecting caps (butt caps on dashes), as matplotlib's defaults;
//! polygons get their 1 pt edge. Paths made only of horizontal and vertical segments
//! are snapped to pixel centres or corners like matplotlib's `PathSnapper`. Coverage is Agg's:
//! the exact area of each pixel covered by the outline (vertices at 1/256 px, non-zero rule,
//! 8-bit covers), blended with Agg's integer "plain RGBA" formula, so fully covered pixels get
//! exactly Agg's colours and most edge pixels do too (the rest differ by a unit or two).
//! Traffic lights are drawn, as by the authors, at their raw world coordinates (radius 120 data
//! units), which puts them far outside the axes in WOMD scenes.

use super::grids::{GridConfig, SdcFrame};
use super::womd::{Womd, ROADGRAPH};

pub const SIZE: usize = 256;

/// matplotlib's `tight_layout` pad (1.08 x 10 pt font = 0.15 in = 0.15 px at dpi 1) shrinks the
/// axes to [0.15, 255.85] px on both axes.
const PAD: f32 = 1.08 * 10.0 / 72.0;
/// Points per pixel at dpi 1.
const PT: f32 = 1.0 / 72.0;
/// The authors' line-width multiplier (`big`).
const BIG: f32 = 80.0;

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

/// Exact-area coverage of one draw call, as Agg computes it: vertices are quantised to 1/256
/// pixel, every outline polygon adds its signed area to the cells it crosses, a row's running
/// sum is the winding-weighted coverage, and the non-zero rule clamps its magnitude to one
/// pixel. Shapes of one call therefore merge like Agg's self-overlapping stroke outlines.
struct Mask {
    /// `SIZE` rows of `SIZE + 2` accumulators.
    acc: Vec<f64>,
    /// Rows touched since the last clear (`rows.0 <= rows.1` when any).
    rows: (usize, usize),
}

const ROW: usize = SIZE + 2;

fn quantise(v: f32) -> f64 {
    (v as f64 * 256.0).round() / 256.0
}

impl Mask {
    fn new() -> Mask {
        Mask { acc: vec![0.0; SIZE * ROW], rows: (SIZE, 0) }
    }

    /// Forget everything drawn (zeroing only the rows that were touched).
    fn clear(&mut self) {
        if self.rows.0 < self.rows.1 {
            self.acc[self.rows.0 * ROW..self.rows.1 * ROW].fill(0.0);
        }
        self.rows = (SIZE, 0);
    }

    /// Add the signed area of one closed polygon.
    fn polygon(&mut self, pts: &[(f32, f32)]) {
        let n = pts.len();
        if n < 3 {
            return;
        }
        for i in 0..n {
            let a = pts[i];
            let b = pts[(i + 1) % n];
            self.edge((quantise(a.0), quantise(a.1)), (quantise(b.0), quantise(b.1)));
        }
    }

    /// One edge, clipped to the canvas columns (parts left of 0 / right of SIZE run along the
    /// border, which keeps the winding of the pixels inside).
    fn edge(&mut self, a: (f64, f64), b: (f64, f64)) {
        let w = SIZE as f64;
        let mut cuts = vec![0.0, 1.0];
        for xb in [0.0, w] {
            if (a.0 - xb) * (b.0 - xb) < 0.0 {
                cuts.push((xb - a.0) / (b.0 - a.0));
            }
        }
        cuts.sort_by(|x, y| x.total_cmp(y));
        for k in 0..cuts.len() - 1 {
            let p = |t: f64| ((a.0 + (b.0 - a.0) * t).clamp(0.0, w), a.1 + (b.1 - a.1) * t);
            self.line(p(cuts[k]), p(cuts[k + 1]));
        }
    }

    /// Signed-area accumulation of a line inside the canvas columns (after font-rs).
    fn line(&mut self, p0: (f64, f64), p1: (f64, f64)) {
        if (p0.1 - p1.1).abs() < 1e-12 {
            return;
        }
        let (dir, p0, p1) = if p0.1 < p1.1 { (1.0, p0, p1) } else { (-1.0, p1, p0) };
        let dxdy = (p1.0 - p0.0) / (p1.1 - p0.1);
        let h = SIZE as f64;
        let y_start = p0.1.max(0.0);
        let y_end = p1.1.min(h);
        if y_start >= y_end {
            return;
        }
        let mut x = p0.0 + (y_start - p0.1) * dxdy;
        let mut y = y_start.floor() as usize;
        self.rows = (self.rows.0.min(y), self.rows.1.max((y_end.ceil() as usize).min(SIZE)));
        while (y as f64) < y_end {
            let top = (y as f64).max(y_start);
            let bottom = ((y + 1) as f64).min(y_end);
            let dy = bottom - top;
            let xnext = x + dxdy * dy;
            let d = dy * dir;
            let row = &mut self.acc[y * ROW..(y + 1) * ROW];
            let (x0, x1) = if x < xnext { (x, xnext) } else { (xnext, x) };
            let x0f = x0.floor();
            let x0i = x0f as usize;
            let x1i = x1.ceil() as usize;
            if x1i <= x0i + 1 {
                let xm = 0.5 * (x + xnext) - x0f;
                row[x0i] += d - d * xm;
                row[x0i + 1] += d * xm;
            } else {
                let s = 1.0 / (x1 - x0);
                let fx0 = x0 - x0f;
                let a0 = 0.5 * s * (1.0 - fx0) * (1.0 - fx0);
                let fx1 = x1 - x1.ceil() + 1.0;
                let am = 0.5 * s * fx1 * fx1;
                row[x0i] += d * a0;
                if x1i == x0i + 2 {
                    row[x0i + 1] += d * (1.0 - a0 - am);
                } else {
                    let a1 = s * (1.5 - fx0);
                    row[x0i + 1] += d * (a1 - a0);
                    for c in &mut row[x0i + 2..x1i - 1] {
                        *c += d * s;
                    }
                    let a2 = a1 + (x1i - x0i - 3) as f64 * s;
                    row[x1i - 1] += d * (1.0 - a2 - am);
                }
                row[x1i] += d * am;
            }
            x = xnext;
            y += 1;
        }
    }

    /// Agg's 8-bit covers (0..=255) of the touched rows: `(first row, covers)`.
    fn covers(&self) -> (usize, Vec<u8>) {
        let (y0, y1) = (self.rows.0, self.rows.1.max(self.rows.0));
        let mut out = vec![0u8; (y1 - y0) * SIZE];
        for y in y0..y1 {
            let mut sum = 0.0;
            for x in 0..SIZE {
                sum += self.acc[y * ROW + x];
                out[(y - y0) * SIZE + x] = ((sum.abs() * 256.0 - 1e-7).ceil()).min(255.0) as u8;
            }
        }
        (y0, out)
    }

    /// The rectangle of half-width `hw` around a-b, extended by `ea` / `eb` beyond its ends.
    fn segment(&mut self, a: (f32, f32), b: (f32, f32), hw: f32, ea: f32, eb: f32) {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len = (dx * dx + dy * dy).sqrt();
        let (ux, uy) = if len < 1e-6 { (1.0, 0.0) } else { (dx / len, dy / len) };
        if len < 1e-6 && ea <= 0.0 && eb <= 0.0 {
            return;
        }
        let (nx, ny) = (-uy * hw, ux * hw);
        let s = (a.0 - ux * ea, a.1 - uy * ea);
        let e = (b.0 + ux * eb, b.1 + uy * eb);
        self.polygon(&[(s.0 + nx, s.1 + ny), (e.0 + nx, e.1 + ny), (e.0 - nx, e.1 - ny), (s.0 - nx, s.1 - ny)]);
    }

    /// The round join at `v` between segments with unit directions `d1`, `d2`: the pie wedge
    /// on the outer side.
    fn round_join(&mut self, v: (f32, f32), d1: (f32, f32), d2: (f32, f32), hw: f32) {
        let cross = d1.0 * d2.1 - d1.1 * d2.0;
        let dot = d1.0 * d2.0 + d1.1 * d2.1;
        let turn = cross.atan2(dot);
        if turn.abs() < 1e-4 {
            return; // collinear: the rectangles already meet
        }
        // Outer normal of the first segment: on the side away from the turn.
        let side = if turn > 0.0 { -1.0 } else { 1.0 };
        let a0 = (d1.0 * side).atan2(-d1.1 * side); // angle of (-d1.y, d1.x) * side
        let steps = ((turn.abs() / 0.1).ceil() as usize).max(1);
        let mut pts = vec![v];
        for k in 0..=steps {
            let t = a0 + turn * k as f32 / steps as f32;
            pts.push((v.0 + hw * t.cos(), v.1 + hw * t.sin()));
        }
        self.polygon(&pts);
    }

    /// A polyline stroked with round joins; `cap` is the extension at both ends (projecting
    /// caps: half the width; butt: 0).
    fn polyline(&mut self, pts: &[(f32, f32)], hw: f32, cap: f32) {
        // Repeated points add nothing to the outline.
        let mut p: Vec<(f32, f32)> = Vec::with_capacity(pts.len());
        for &q in pts {
            if p.last().is_none_or(|l: &(f32, f32)| (l.0 - q.0).abs() > 1e-6 || (l.1 - q.1).abs() > 1e-6) {
                p.push(q);
            }
        }
        match p.len() {
            0 => {}
            1 => self.segment(p[0], p[0], hw, cap, cap),
            n => {
                let dir = |i: usize| {
                    let (dx, dy) = (p[i + 1].0 - p[i].0, p[i + 1].1 - p[i].1);
                    let l = (dx * dx + dy * dy).sqrt();
                    (dx / l, dy / l)
                };
                for i in 0..n - 1 {
                    let ea = if i == 0 { cap } else { 0.0 };
                    let eb = if i == n - 2 { cap } else { 0.0 };
                    self.segment(p[i], p[i + 1], hw, ea, eb);
                    if i > 0 {
                        self.round_join(p[i], dir(i - 1), dir(i), hw);
                    }
                }
            }
        }
    }
}

/// matplotlib's circle marker as Agg flattens it: `Path.unit_circle()` (8 cubic Béziers)
/// scaled to radius `r`, each curve subdivided by Agg's `curve4_div` (distance tolerance 0.5 px,
/// no angle tolerance), which emits the midpoint of the inner control points of every flat
/// enough piece.
fn marker_circle(c: (f32, f32), r: f32) -> Vec<(f32, f32)> {
    const MAGIC: f64 = 0.265_203_1;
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
    let r = r as f64;
    let p: Vec<(f64, f64)> = v.iter().map(|&(x, y)| (x * r, y * r)).collect();
    let mut out = vec![p[0]];
    for k in 0..8 {
        let q = &p[3 * k..3 * k + 4];
        flatten_cubic(q[0], q[1], q[2], q[3], 0, &mut out);
        out.push(q[3]);
    }
    out.into_iter().map(|(x, y)| (c.0 + x as f32, c.1 + y as f32)).collect()
}

/// Agg's `curve4_div::recursive_bezier` for the regular case (tolerance 0.5 px).
fn flatten_cubic(p1: (f64, f64), p2: (f64, f64), p3: (f64, f64), p4: (f64, f64), level: u32, out: &mut Vec<(f64, f64)>) {
    if level > 32 {
        return;
    }
    let mid = |a: (f64, f64), b: (f64, f64)| ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0);
    let (p12, p23, p34) = (mid(p1, p2), mid(p2, p3), mid(p3, p4));
    let (p123, p234) = (mid(p12, p23), mid(p23, p34));
    let p1234 = mid(p123, p234);
    let (dx, dy) = (p4.0 - p1.0, p4.1 - p1.1);
    let d2 = ((p2.0 - p4.0) * dy - (p2.1 - p4.1) * dx).abs();
    let d3 = ((p3.0 - p4.0) * dy - (p3.1 - p4.1) * dx).abs();
    let tol2 = 0.25;
    if d2 > 1e-30 && d3 > 1e-30 && (d2 + d3) * (d2 + d3) <= tol2 * (dx * dx + dy * dy) {
        out.push(p23);
        return;
    }
    flatten_cubic(p1, p12, p123, p1234, level + 1, out);
    flatten_cubic(p1234, p234, p34, p4, level + 1, out);
}

/// Split a polyline into dashes of `on` / `off` pixels along its length.
fn dashes(pts: &[(f32, f32)], on: f32, off: f32) -> Vec<Vec<(f32, f32)>> {
    let mut out = Vec::new();
    let mut cur: Vec<(f32, f32)> = vec![];
    let (mut drawing, mut left) = (true, on);
    if let Some(&p) = pts.first() {
        cur.push(p);
    }
    for w in pts.windows(2) {
        let (mut a, b) = (w[0], w[1]);
        let mut seg = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        while seg > left {
            let t = left / seg;
            let m = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            if drawing {
                cur.push(m);
                out.push(std::mem::take(&mut cur));
            } else {
                cur = vec![m];
            }
            seg -= left;
            a = m;
            drawing = !drawing;
            left = if drawing { on } else { off };
        }
        left -= seg;
        if drawing {
            cur.push(b);
        }
    }
    if drawing && cur.len() > 1 {
        out.push(cur);
    }
    out
}

/// The canvas: opaque RGB, blended with Agg's integer formula for an opaque destination.
struct Canvas {
    rgb: Vec<u8>,
}

impl Canvas {
    fn blend(&mut self, mask: &Mask, color: [u8; 3], alpha: u8) {
        let (y0, covers) = mask.covers();
        for (k, cover) in covers.into_iter().enumerate() {
            let i = y0 * SIZE + k;
            let cover = cover as u32;
            if cover == 0 {
                continue;
            }
            if alpha == 255 && cover == 255 {
                // Agg copies an opaque colour at full coverage.
                self.rgb[i * 3..i * 3 + 3].copy_from_slice(&color);
                continue;
            }
            let a = mult_cover(alpha as u32, cover);
            if a == 0 {
                continue;
            }
            for c in 0..3 {
                let p = &mut self.rgb[i * 3 + c];
                *p = blend_plain(*p as i64, color[c] as i64, a as i64);
            }
        }
    }
}

/// Agg's `rgba8::mult_cover` (a * b / 255, rounded).
fn mult_cover(a: u32, b: u32) -> u32 {
    let t = a * b + 128;
    ((t >> 8) + t) >> 8
}

/// matplotlib's `fixed_blender_rgba_plain::blend_pix` onto an opaque pixel (alpha 255).
fn blend_plain(dst: i64, src: i64, alpha: i64) -> u8 {
    let da = 255i64;
    let r = dst * da;
    let a = ((alpha + da) << 8) - alpha * da;
    ((((src << 8) - r) * alpha + (r << 8)) / a).clamp(0, 255) as u8
}

/// The drawing frame: 256-config cell coordinates (column, row; drawn with y up) to Agg's
/// device coordinates (x right, y down from the top of the unflipped canvas).
fn to_device(c: f32, r: f32) -> (f32, f32) {
    let s = (SIZE as f32 - 2.0 * PAD) / SIZE as f32;
    (PAD + c * s, SIZE as f32 - (PAD + r * s))
}

/// matplotlib's path snapping (`PathSnapper`, snap mode auto): a path of at most 1024 vertices
/// made only of horizontal and vertical segments has its vertices moved to pixel centres (odd
/// rounded widths) or pixel corners (even ones).
fn snap(pts: &mut [(f32, f32)], width_px: f32) {
    if pts.len() > 1024 || pts.is_empty() {
        return;
    }
    let rectilinear = pts.windows(2).all(|w| (w[0].0 - w[1].0).abs() < 1e-4 || (w[0].1 - w[1].1).abs() < 1e-4);
    if !rectilinear {
        return;
    }
    let v = if (width_px.round() as i64) % 2 == 1 { 0.5 } else { 0.0 };
    for p in pts.iter_mut() {
        *p = ((p.0 + 0.5).floor() + v, (p.1 + 0.5).floor() + v);
    }
}

/// Polylines of consecutive samples with the same id (the authors' `extract_lines`), closed for
/// polygons.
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

/// The road-graph raster as RGB bytes `[256, 256, 3]` (row = grid row, as the authors store it).
pub fn map_image(w: &Womd, sdc: &SdcFrame) -> Vec<u8> {
    let cfg = GridConfig::DEFAULT;
    // Valid samples inside the 256 grid, as rounded cell coordinates.
    let mut kept: Vec<(i64, (f32, f32), i64)> = Vec::new();
    for i in 0..ROADGRAPH {
        let (x, y) = sdc.to_frame(w.rg_xyz[3 * i], w.rg_xyz[3 * i + 1]);
        let cell = cfg.cell(x, y);
        if w.rg_valid[i] != 0 && cfg.in_fov(cell) {
            kept.push((w.rg_type[i], (cell.0 as f32, cell.1 as f32), w.rg_id[i]));
        }
    }
    let mut types: Vec<i64> = kept.iter().map(|k| k.0).collect();
    types.sort_unstable();
    types.dedup();

    let mut canvas = Canvas { rgb: vec![0; SIZE * SIZE * 3] };
    let (mut mask_a, mut mask_b) = (Mask::new(), Mask::new());
    // matplotlib draws zorder 1 (lane centres) first, then zorder 2 in order of creation.
    let (lanes, rest): (Vec<i64>, Vec<i64>) = types.iter().partition(|&&t| matches!(t, 1..=3));
    for t in lanes.into_iter().chain(rest) {
        let Some((color, dash, width)) = style(t) else { continue };
        let pts: Vec<(f32, f32)> = kept.iter().filter(|k| k.0 == t).map(|k| to_device(k.1 .0, k.1 .1)).collect();
        let ids: Vec<i64> = kept.iter().filter(|k| k.0 == t).map(|k| k.2).collect();
        let lw = width * BIG * PT;
        match t {
            17 => {
                // Marker '.' = a disc of diameter markersize / 2. Agg stamps markers at whole
                // pixels; the marker raster puts its centre mid-pixel. The 1 pt marker edge is
                // left out: the authors' raster agrees better without it (99.63 % of pixels
                // against 99.54 % with it), unlike the patches below, whose edge is needed.
                let centres: Vec<(f32, f32)> =
                    pts.iter().map(|p| ((p.0 + 0.5).floor() + 0.5, (p.1 + 0.5).floor() + 0.5)).collect();
                mask_a.clear();
                for &c in &centres {
                    mask_a.polygon(&marker_circle(c, lw / 4.0));
                }
                canvas.blend(&mask_a, color, 255);
            }
            18 | 19 => {
                for mut poly in extract_lines(&pts, &ids, true) {
                    // The polygon's edge is 1 pt wide: snapped as an even width.
                    snap(&mut poly, PT);
                    // Face, then the patch's 1 pt edge, both at alpha 0.7.
                    mask_a.clear();
                    mask_a.polygon(&poly);
                    canvas.blend(&mask_a, color, 179);
                    mask_b.clear();
                    mask_b.polyline(&poly, PT / 2.0, 0.0);
                    canvas.blend(&mask_b, color, 179);
                }
            }
            _ => {
                for mut line in extract_lines(&pts, &ids, false) {
                    snap(&mut line, lw);
                    let m = &mut mask_a;
                    m.clear();
                    match dash {
                        Dash::Solid => m.polyline(&line, lw / 2.0, lw / 2.0),
                        Dash::Dashed | Dash::Dotted => {
                            let (on, off) = if dash == Dash::Dashed { (3.7, 1.6) } else { (1.0, 1.65) };
                            for d in dashes(&line, on * lw, off * lw) {
                                m.polyline(&d, lw / 2.0, 0.0);
                            }
                        }
                    }
                    canvas.blend(m, color, 255);
                }
            }
        }
    }
    // Traffic lights: circles of radius 1.5 x 80 (data units) at the raw world x, y of the
    // current valid lights, added last. With WOMD's world coordinates they fall outside the
    // axes, but a scene near the world origin would show them, as the authors' raster does.
    for k in 0..w.tl_valid.len().min(w.tl_x.len()).min(w.tl_y.len()).min(w.tl_state.len()) {
        let Some(color) = light_color(w.tl_state[k]).filter(|_| w.tl_valid[k] != 0) else { continue };
        let c = to_device(w.tl_x[k], w.tl_y[k]);
        let r = 1.5 * BIG * (SIZE as f32 - 2.0 * PAD) / SIZE as f32;
        if !(c.0 + r > 0.0 && c.0 - r < SIZE as f32 && c.1 + r > 0.0 && c.1 - r < SIZE as f32) {
            continue;
        }
        let ring = marker_circle(c, r);
        mask_a.clear();
        mask_a.polygon(&ring);
        canvas.blend(&mask_a, color, 255);
        let mut closed = ring.clone();
        closed.push(ring[0]);
        mask_b.clear();
        mask_b.polyline(&closed, PT / 2.0, 0.0);
        canvas.blend(&mask_b, color, 255);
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
    let file = std::fs::File::create(path).map_err(|e| crate::error::Error::io(path.display(), e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let png_err = |e: png::EncodingError| crate::error::Error::other(path.display(), e);
    enc.write_header().map_err(png_err)?.write_image_data(&img).map_err(png_err)?;
    Ok(())
}
