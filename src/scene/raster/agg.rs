//! The parts of Anti-Grain Geometry 2.4 (as bundled with matplotlib) that decide the pixels of
//! the authors' raster, re-implemented in Rust with the same arithmetic: the stroke generator
//! (`vcgen_stroke` / `math_stroke`: caps, round / miter joins, inner miter joins), the dash
//! generator (`vcgen_dash`), Bézier flattening (`curve4_div`), and the scanline rasteriser
//! (`rasterizer_scanline_aa` with the double-precision clipper, 24.8 fixed-point cells, exact
//! area coverage, non-zero fill rule, linear gamma).
//!
//! The rasteriser fills *one* outline per draw call: a stroke is the single (self-overlapping)
//! contour the stroke generator emits, not a union of separately oriented pieces, so its
//! winding numbers, and therefore its covers, are Agg's.

use std::f64::consts::PI;

/// A path command, as Agg's `path_cmd_*` (curves are flattened before they get here).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Cmd {
    MoveTo,
    LineTo,
    /// `path_cmd_end_poly | path_flags_close`.
    Close,
}

pub type Path = Vec<(Cmd, f64, f64)>;

/// Agg's `vertex_dist_epsilon`: consecutive points closer than this coincide.
const VERTEX_DIST_EPSILON: f64 = 1e-14;
/// Agg's `intersection_epsilon`.
const INTERSECTION_EPSILON: f64 = 1.0e-30;

fn calc_distance(x1: f64, y1: f64, x2: f64, y2: f64) -> f64 {
    let dx = x2 - x1;
    let dy = y2 - y1;
    (dx * dx + dy * dy).sqrt()
}

fn cross_product(x1: f64, y1: f64, x2: f64, y2: f64, x: f64, y: f64) -> f64 {
    (x - x2) * (y2 - y1) - (y - y2) * (x2 - x1)
}

/// Agg's `calc_intersection`: where line `a b` meets line `c d`, `None` for parallel lines.
fn calc_intersection(
    (ax, ay): (f64, f64),
    (bx, by): (f64, f64),
    (cx, cy): (f64, f64),
    (dx, dy): (f64, f64),
) -> Option<(f64, f64)> {
    let num = (ay - cy) * (dx - cx) - (ax - cx) * (dy - cy);
    let den = (bx - ax) * (dy - cy) - (by - ay) * (dx - cx);
    if den.abs() < INTERSECTION_EPSILON {
        return None;
    }
    let r = num / den;
    Some((ax + r * (bx - ax), ay + r * (by - ay)))
}

/// A vertex with the distance to the next one (Agg's `vertex_dist`).
#[derive(Clone, Copy, Debug)]
struct VertexDist {
    x: f64,
    y: f64,
    dist: f64,
}

impl VertexDist {
    fn new(x: f64, y: f64) -> VertexDist {
        VertexDist { x, y, dist: 0.0 }
    }
    /// Agg's `vertex_dist::operator()`: records the distance to `next`, false when they coincide.
    fn measure(&mut self, next: &VertexDist) -> bool {
        self.dist = calc_distance(self.x, self.y, next.x, next.y);
        let ret = self.dist > VERTEX_DIST_EPSILON;
        if !ret {
            self.dist = 1.0 / VERTEX_DIST_EPSILON;
        }
        ret
    }
}

/// Agg's `vertex_sequence<vertex_dist>`: drops coincident consecutive points as they are added.
#[derive(Default)]
struct VertexSequence {
    v: Vec<VertexDist>,
}

impl VertexSequence {
    fn add(&mut self, val: VertexDist) {
        let n = self.v.len();
        if n > 1 {
            let last = self.v[n - 1];
            if !self.v[n - 2].measure(&last) {
                self.v.pop();
            }
        }
        self.v.push(val);
    }
    fn modify_last(&mut self, val: VertexDist) {
        self.v.pop();
        self.add(val);
    }
    fn close(&mut self, closed: bool) {
        while self.v.len() > 1 {
            let n = self.v.len();
            let last = self.v[n - 1];
            if self.v[n - 2].measure(&last) {
                break;
            }
            let t = self.v[n - 1];
            self.v.pop();
            self.modify_last(t);
        }
        if closed {
            while self.v.len() > 1 {
                let n = self.v.len();
                let first = self.v[0];
                if self.v[n - 1].measure(&first) {
                    break;
                }
                self.v.pop();
            }
        }
    }
    fn len(&self) -> usize {
        self.v.len()
    }
    fn prev(&self, i: usize) -> VertexDist {
        let n = self.v.len();
        self.v[(i + n - 1) % n]
    }
    fn curr(&self, i: usize) -> VertexDist {
        self.v[i]
    }
    fn next(&self, i: usize) -> VertexDist {
        self.v[(i + 1) % self.v.len()]
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LineCap {
    Butt,
    /// matplotlib's "projecting".
    Square,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LineJoin {
    /// matplotlib's `"miter"`, which is Agg's `miter_join_revert`.
    Miter,
    Round,
}

/// Agg's `math_stroke` as matplotlib 3.10's Agg renderer sets it up: the miter limit is the line
/// width in pixels (`stroke.miter_limit(points_to_pixels(gc.linewidth))`, for lines, patch
/// edges and markers alike), and Agg's defaults for the rest: inner join `inner_miter` (limit
/// 1.01), approximation scale 1.
pub struct Stroker {
    width: f64,
    width_abs: f64,
    width_eps: f64,
    width_sign: f64,
    miter_limit: f64,
    inner_miter_limit: f64,
    approx_scale: f64,
    cap: LineCap,
    join: LineJoin,
}

impl Stroker {
    /// `width` is the full line width in pixels.
    pub fn new(width: f64, cap: LineCap, join: LineJoin) -> Stroker {
        let w = width * 0.5;
        Stroker {
            width: w,
            width_abs: w.abs(),
            width_eps: w / 1024.0,
            width_sign: if w < 0.0 { -1.0 } else { 1.0 },
            miter_limit: width,
            inner_miter_limit: 1.01,
            approx_scale: 1.0,
            cap,
            join,
        }
    }

    /// Agg's `calc_arc`: a round join around `(x, y)` from offset `(dx1, dy1)` to offset
    /// `(dx2, dy2)`.
    fn calc_arc(&self, out: &mut Vec<(f64, f64)>, (x, y): (f64, f64), (dx1, dy1): (f64, f64), (dx2, dy2): (f64, f64)) {
        let mut a1 = (dy1 * self.width_sign).atan2(dx1 * self.width_sign);
        let mut a2 = (dy2 * self.width_sign).atan2(dx2 * self.width_sign);
        let mut da = (self.width_abs / (self.width_abs + 0.125 / self.approx_scale)).acos() * 2.0;
        out.push((x + dx1, y + dy1));
        if self.width_sign > 0.0 {
            if a1 > a2 {
                a2 += 2.0 * PI;
            }
            let n = ((a2 - a1) / da) as i32;
            da = (a2 - a1) / (n + 1) as f64;
            a1 += da;
            for _ in 0..n {
                out.push((x + a1.cos() * self.width, y + a1.sin() * self.width));
                a1 += da;
            }
        } else {
            if a1 < a2 {
                a2 -= 2.0 * PI;
            }
            let n = ((a1 - a2) / da) as i32;
            da = (a1 - a2) / (n + 1) as f64;
            a1 -= da;
            for _ in 0..n {
                out.push((x + a1.cos() * self.width, y + a1.sin() * self.width));
                a1 -= da;
            }
        }
        out.push((x + dx2, y + dy2));
    }

    /// `calc_miter` with `miter_join_revert`, the only miter join that reaches it: matplotlib
    /// maps its `"miter"` join style to Agg's `miter_join_revert` (a plain bevel where the miter
    /// limit is exceeded, not Agg's clipped miter), and inner joins use it too.
    fn calc_miter(
        &self,
        out: &mut Vec<(f64, f64)>,
        v0: &VertexDist,
        v1: &VertexDist,
        v2: &VertexDist,
        d: (f64, f64, f64, f64),
        mlimit: f64,
    ) {
        let (dx1, dy1, dx2, dy2) = d;
        let lim = self.width_abs * mlimit;
        let within_limit = match calc_intersection(
            (v0.x + dx1, v0.y - dy1),
            (v1.x + dx1, v1.y - dy1),
            (v1.x + dx2, v1.y - dy2),
            (v2.x + dx2, v2.y - dy2),
        ) {
            Some((xi, yi)) => {
                let inside = calc_distance(v1.x, v1.y, xi, yi) <= lim;
                if inside {
                    out.push((xi, yi));
                }
                inside
            }
            None => {
                // The three points are collinear: a straight continuation takes one offset
                // point, a turn back exceeds any limit.
                let x2 = v1.x + dx1;
                let y2 = v1.y - dy1;
                let straight = (cross_product(v0.x, v0.y, v1.x, v1.y, x2, y2) < 0.0)
                    == (cross_product(v1.x, v1.y, v2.x, v2.y, x2, y2) < 0.0);
                if straight {
                    out.push((v1.x + dx1, v1.y - dy1));
                }
                straight
            }
        };
        if !within_limit {
            out.push((v1.x + dx1, v1.y - dy1));
            out.push((v1.x + dx2, v1.y - dy2));
        }
    }

    fn calc_cap(&self, out: &mut Vec<(f64, f64)>, v0: &VertexDist, v1: &VertexDist, len: f64) {
        out.clear();
        let mut dx1 = (v1.y - v0.y) / len;
        let mut dy1 = (v1.x - v0.x) / len;
        let (mut dx2, mut dy2) = (0.0, 0.0);
        dx1 *= self.width;
        dy1 *= self.width;
        if self.cap == LineCap::Square {
            dx2 = dy1 * self.width_sign;
            dy2 = dx1 * self.width_sign;
        }
        out.push((v0.x - dx1 - dx2, v0.y + dy1 - dy2));
        out.push((v0.x + dx1 - dx2, v0.y - dy1 - dy2));
    }

    fn calc_join(&self, out: &mut Vec<(f64, f64)>, v0: &VertexDist, v1: &VertexDist, v2: &VertexDist, len1: f64, len2: f64) {
        let dx1 = self.width * (v1.y - v0.y) / len1;
        let dy1 = self.width * (v1.x - v0.x) / len1;
        let dx2 = self.width * (v2.y - v1.y) / len2;
        let dy2 = self.width * (v2.x - v1.x) / len2;
        out.clear();
        let cp = cross_product(v0.x, v0.y, v1.x, v1.y, v2.x, v2.y);
        if cp != 0.0 && (cp > 0.0) == (self.width > 0.0) {
            // Inner join: inner_miter.
            let mut limit = len1.min(len2) / self.width_abs;
            if limit < self.inner_miter_limit {
                limit = self.inner_miter_limit;
            }
            self.calc_miter(out, v0, v1, v2, (dx1, dy1, dx2, dy2), limit);
        } else {
            // Outer join.
            let dx = (dx1 + dx2) / 2.0;
            let dy = (dy1 + dy2) / 2.0;
            let dbevel = (dx * dx + dy * dy).sqrt();
            if self.join == LineJoin::Round && self.approx_scale * (self.width_abs - dbevel) < self.width_eps {
                match calc_intersection(
                    (v0.x + dx1, v0.y - dy1),
                    (v1.x + dx1, v1.y - dy1),
                    (v1.x + dx2, v1.y - dy2),
                    (v2.x + dx2, v2.y - dy2),
                ) {
                    Some(p) => out.push(p),
                    None => out.push((v1.x + dx1, v1.y - dy1)),
                }
                return;
            }
            match self.join {
                LineJoin::Miter => self.calc_miter(out, v0, v1, v2, (dx1, dy1, dx2, dy2), self.miter_limit),
                LineJoin::Round => self.calc_arc(out, (v1.x, v1.y), (dx1, -dy1), (dx2, -dy2)),
            }
        }
    }

    /// The outline of one sub-path (`vcgen_stroke`): contours for the rasteriser.
    fn stroke_subpath(&self, src: &mut VertexSequence, closed: bool, out: &mut Path) {
        src.close(closed);
        let closed = closed && src.len() >= 3;
        let n = src.len();
        if n < 2 + closed as usize {
            return;
        }
        let mut buf = Vec::new();
        let mut first = true;
        fn emit(buf: &[(f64, f64)], out: &mut Path, first: &mut bool) {
            for &(x, y) in buf {
                out.push((if *first { Cmd::MoveTo } else { Cmd::LineTo }, x, y));
                *first = false;
            }
        }
        if closed {
            for i in 0..n {
                self.calc_join(&mut buf, &src.prev(i), &src.curr(i), &src.next(i), src.prev(i).dist, src.curr(i).dist);
                emit(&buf, out, &mut first);
            }
            out.push((Cmd::Close, 0.0, 0.0));
            first = true;
            for i in (0..n).rev() {
                self.calc_join(&mut buf, &src.next(i), &src.curr(i), &src.prev(i), src.curr(i).dist, src.prev(i).dist);
                emit(&buf, out, &mut first);
            }
            out.push((Cmd::Close, 0.0, 0.0));
        } else {
            self.calc_cap(&mut buf, &src.curr(0), &src.curr(1), src.curr(0).dist);
            emit(&buf, out, &mut first);
            for i in 1..n - 1 {
                self.calc_join(&mut buf, &src.prev(i), &src.curr(i), &src.next(i), src.prev(i).dist, src.curr(i).dist);
                emit(&buf, out, &mut first);
            }
            self.calc_cap(&mut buf, &src.curr(n - 1), &src.curr(n - 2), src.curr(n - 2).dist);
            emit(&buf, out, &mut first);
            for i in (1..n - 1).rev() {
                self.calc_join(&mut buf, &src.next(i), &src.curr(i), &src.prev(i), src.curr(i).dist, src.prev(i).dist);
                emit(&buf, out, &mut first);
            }
            out.push((Cmd::Close, 0.0, 0.0));
        }
    }

    /// `conv_stroke` over a path: each sub-path (split at move-tos, closed by a close command)
    /// stroked in turn.
    pub fn stroke(&self, path: &[(Cmd, f64, f64)]) -> Path {
        let mut out = Vec::new();
        for_each_subpath(path, |seq, closed| self.stroke_subpath(seq, closed, &mut out));
        out
    }
}

/// `conv_adaptor_vcgen`'s accumulation: the first vertex starts a sub-path whatever its
/// command, a move-to starts the next one, a close command ends one (and the next sub-path
/// then starts again at the previous start point).
fn for_each_subpath(path: &[(Cmd, f64, f64)], mut f: impl FnMut(&mut VertexSequence, bool)) {
    let mut it = path.iter().copied();
    let Some((_, mut sx, mut sy)) = it.next() else { return };
    let mut done = false;
    while !done {
        let mut seq = VertexSequence::default();
        seq.modify_last(VertexDist::new(sx, sy));
        let mut closed = false;
        loop {
            match it.next() {
                None => {
                    done = true;
                    break;
                }
                Some((Cmd::MoveTo, x, y)) => {
                    (sx, sy) = (x, y);
                    break;
                }
                Some((Cmd::LineTo, x, y)) => seq.add(VertexDist::new(x, y)),
                Some((Cmd::Close, _, _)) => {
                    closed = true;
                    break;
                }
            }
        }
        f(&mut seq, closed);
    }
}

/// `conv_dash`: the dashes of every sub-path (`vcgen_dash`, dash start 0), as move-to /
/// line-to commands (gaps come out as move-tos).
pub fn dash(path: &[(Cmd, f64, f64)], dashes: &[f64]) -> Path {
    let mut out = Vec::new();
    for_each_subpath(path, |seq, closed| {
        seq.close(closed);
        let n = seq.len();
        if dashes.len() < 2 || n < 2 {
            return;
        }
        // calc_dash_start(0).
        let (mut curr_dash, mut curr_dash_start) = (0usize, 0.0f64);
        let mut src_vertex = 1usize;
        let mut v1 = seq.curr(0);
        let mut v2 = seq.curr(1);
        let mut curr_rest = v1.dist;
        out.push((Cmd::MoveTo, v1.x, v1.y));
        loop {
            let dash_rest = dashes[curr_dash] - curr_dash_start;
            let cmd = if curr_dash & 1 == 1 { Cmd::MoveTo } else { Cmd::LineTo };
            if curr_rest > dash_rest {
                curr_rest -= dash_rest;
                curr_dash += 1;
                if curr_dash >= dashes.len() {
                    curr_dash = 0;
                }
                curr_dash_start = 0.0;
                let x = v2.x - (v2.x - v1.x) * curr_rest / v1.dist;
                let y = v2.y - (v2.y - v1.y) * curr_rest / v1.dist;
                out.push((cmd, x, y));
            } else {
                curr_dash_start += curr_rest;
                out.push((cmd, v2.x, v2.y));
                src_vertex += 1;
                v1 = v2;
                curr_rest = v1.dist;
                if closed {
                    if src_vertex > n {
                        break;
                    }
                    v2 = seq.curr(if src_vertex >= n { 0 } else { src_vertex });
                } else {
                    if src_vertex >= n {
                        break;
                    }
                    v2 = seq.curr(src_vertex);
                }
            }
        }
    });
    out
}

/// Agg's `curve4_div` (approximation scale 1: distance tolerance 0.5 px, no angle tolerance,
/// no cusp limit): the points after `p1`, ending with `p4`.
pub fn flatten_cubic(p1: (f64, f64), p2: (f64, f64), p3: (f64, f64), p4: (f64, f64), out: &mut Vec<(f64, f64)>) {
    recursive_bezier(p1, p2, p3, p4, 0, out);
    out.push(p4);
}

fn sq_distance(a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    dx * dx + dy * dy
}

fn recursive_bezier(p1: (f64, f64), p2: (f64, f64), p3: (f64, f64), p4: (f64, f64), level: u32, out: &mut Vec<(f64, f64)>) {
    const TOL2: f64 = 0.25;
    const COLLINEARITY_EPSILON: f64 = 1e-30;
    if level > 32 {
        return;
    }
    let mid = |a: (f64, f64), b: (f64, f64)| ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0);
    let (p12, p23, p34) = (mid(p1, p2), mid(p2, p3), mid(p3, p4));
    let (p123, p234) = (mid(p12, p23), mid(p23, p34));
    let p1234 = mid(p123, p234);
    let (dx, dy) = (p4.0 - p1.0, p4.1 - p1.1);
    let mut d2 = ((p2.0 - p4.0) * dy - (p2.1 - p4.1) * dx).abs();
    let mut d3 = ((p3.0 - p4.0) * dy - (p3.1 - p4.1) * dx).abs();
    match ((d2 > COLLINEARITY_EPSILON) as u8) << 1 | (d3 > COLLINEARITY_EPSILON) as u8 {
        0 => {
            // All collinear, or p1 == p4.
            let k = dx * dx + dy * dy;
            if k == 0.0 {
                d2 = sq_distance(p1, p2);
                d3 = sq_distance(p4, p3);
            } else {
                let k = 1.0 / k;
                d2 = k * ((p2.0 - p1.0) * dx + (p2.1 - p1.1) * dy);
                d3 = k * ((p3.0 - p1.0) * dx + (p3.1 - p1.1) * dy);
                if d2 > 0.0 && d2 < 1.0 && d3 > 0.0 && d3 < 1.0 {
                    return;
                }
                d2 = if d2 <= 0.0 {
                    sq_distance(p2, p1)
                } else if d2 >= 1.0 {
                    sq_distance(p2, p4)
                } else {
                    sq_distance(p2, (p1.0 + d2 * dx, p1.1 + d2 * dy))
                };
                d3 = if d3 <= 0.0 {
                    sq_distance(p3, p1)
                } else if d3 >= 1.0 {
                    sq_distance(p3, p4)
                } else {
                    sq_distance(p3, (p1.0 + d3 * dx, p1.1 + d3 * dy))
                };
            }
            if d2 > d3 {
                if d2 < TOL2 {
                    out.push(p2);
                    return;
                }
            } else if d3 < TOL2 {
                out.push(p3);
                return;
            }
        }
        1 => {
            if d3 * d3 <= TOL2 * (dx * dx + dy * dy) {
                out.push(p23);
                return;
            }
        }
        2 => {
            if d2 * d2 <= TOL2 * (dx * dx + dy * dy) {
                out.push(p23);
                return;
            }
        }
        _ => {
            if (d2 + d3) * (d2 + d3) <= TOL2 * (dx * dx + dy * dy) {
                out.push(p23);
                return;
            }
        }
    }
    recursive_bezier(p1, p12, p123, p1234, level + 1, out);
    recursive_bezier(p1234, p234, p34, p4, level + 1, out);
}

/// Agg's `iround`.
fn iround(v: f64) -> i32 {
    (if v < 0.0 { v - 0.5 } else { v + 0.5 }) as i32
}

const SUBPIXEL_SHIFT: i32 = 8;
const SUBPIXEL_SCALE: i32 = 1 << SUBPIXEL_SHIFT;
const SUBPIXEL_MASK: i32 = SUBPIXEL_SCALE - 1;

/// The cell accumulators of `rasterizer_cells_aa`, dense over a window of cells: every cell's
/// cover and area are sums, so the order in which Agg's sorted cell list holds them does not
/// matter.
pub struct Cells {
    x0: i32,
    y0: i32,
    w: i32,
    h: i32,
    cover: Vec<i32>,
    area: Vec<i32>,
    cur: (i32, i32),
    /// Rows touched: `rows.0 <= rows.1` once something was added.
    rows: (i32, i32),
    /// Columns touched in each row (window indices; `(w, 0)` for an untouched row).
    row_cols: Vec<(u32, u32)>,
}

impl Cells {
    /// Cells `x0 .. x0 + w`, `y0 .. y0 + h`; anything outside is dropped (callers size the
    /// window to hold every cell a path can reach).
    pub fn new(x0: i32, y0: i32, w: i32, h: i32) -> Cells {
        let n = usize::try_from(w)
            .ok()
            .zip(usize::try_from(h).ok())
            .and_then(|(w, h)| w.checked_mul(h))
            .unwrap_or_else(|| panic!("raster cell window of {w} x {h} cells: not a size"));
        Cells {
            x0,
            y0,
            w,
            h,
            cover: vec![0; n],
            area: vec![0; n],
            cur: (0, 0),
            rows: (i32::MAX, i32::MIN),
            row_cols: vec![(w as u32, 0); h as usize],
        }
    }

    /// The touched rows as window indices, each with its touched columns.
    fn touched(&self) -> impl Iterator<Item = (usize, std::ops::RangeInclusive<usize>)> + '_ {
        let rows = if self.rows.0 <= self.rows.1 {
            (self.rows.0 - self.y0) as usize..(self.rows.1 - self.y0 + 1) as usize
        } else {
            0..0
        };
        rows.filter_map(|r| {
            let (a, b) = self.row_cols[r];
            (a <= b).then_some((r, a as usize..=b as usize))
        })
    }

    pub fn clear(&mut self) {
        let w = self.w as usize;
        if self.rows.0 <= self.rows.1 {
            for r in (self.rows.0 - self.y0) as usize..=(self.rows.1 - self.y0) as usize {
                let (a, b) = self.row_cols[r];
                if a <= b {
                    self.cover[r * w + a as usize..=r * w + b as usize].fill(0);
                    self.area[r * w + a as usize..=r * w + b as usize].fill(0);
                }
                self.row_cols[r] = (self.w as u32, 0);
            }
        }
        self.rows = (i32::MAX, i32::MIN);
    }

    fn set_curr_cell(&mut self, x: i32, y: i32) {
        self.cur = (x, y);
    }

    fn add(&mut self, cover: i32, area: i32) {
        let (x, y) = (self.cur.0 - self.x0, self.cur.1 - self.y0);
        if x < 0 || y < 0 || x >= self.w || y >= self.h || (cover == 0 && area == 0) {
            return;
        }
        let i = (y * self.w + x) as usize;
        self.cover[i] += cover;
        self.area[i] += area;
        self.rows = (self.rows.0.min(self.cur.1), self.rows.1.max(self.cur.1));
        let cols = &mut self.row_cols[y as usize];
        *cols = (cols.0.min(x as u32), cols.1.max(x as u32));
    }

    fn render_hline(&mut self, ey: i32, x1: i32, y1: i32, x2: i32, y2: i32) {
        let mut ex1 = x1 >> SUBPIXEL_SHIFT;
        let ex2 = x2 >> SUBPIXEL_SHIFT;
        let fx1 = x1 & SUBPIXEL_MASK;
        let fx2 = x2 & SUBPIXEL_MASK;
        if y1 == y2 {
            self.set_curr_cell(ex2, ey);
            return;
        }
        if ex1 == ex2 {
            let delta = y2 - y1;
            self.add(delta, (fx1 + fx2) * delta);
            return;
        }
        let mut p = (SUBPIXEL_SCALE - fx1) * (y2 - y1);
        let mut first = SUBPIXEL_SCALE;
        let mut incr = 1;
        let mut dx = x2 - x1;
        if dx < 0 {
            p = fx1 * (y2 - y1);
            first = 0;
            incr = -1;
            dx = -dx;
        }
        let mut delta = p / dx;
        let mut m = p % dx;
        if m < 0 {
            delta -= 1;
            m += dx;
        }
        self.add(delta, (fx1 + first) * delta);
        ex1 += incr;
        self.set_curr_cell(ex1, ey);
        let mut y1 = y1 + delta;
        if ex1 != ex2 {
            let p = SUBPIXEL_SCALE * (y2 - y1 + delta);
            let mut lift = p / dx;
            let mut rem = p % dx;
            if rem < 0 {
                lift -= 1;
                rem += dx;
            }
            m -= dx;
            while ex1 != ex2 {
                delta = lift;
                m += rem;
                if m >= 0 {
                    m -= dx;
                    delta += 1;
                }
                self.add(delta, SUBPIXEL_SCALE * delta);
                y1 += delta;
                ex1 += incr;
                self.set_curr_cell(ex1, ey);
            }
        }
        let delta = y2 - y1;
        self.add(delta, (fx2 + SUBPIXEL_SCALE - first) * delta);
    }

    /// `rasterizer_cells_aa::line` in 24.8 fixed point.
    fn line(&mut self, x1: i32, y1: i32, x2: i32, y2: i32) {
        const DX_LIMIT: i32 = 16384 << SUBPIXEL_SHIFT;
        let dx = x2 - x1;
        if dx >= DX_LIMIT || dx <= -DX_LIMIT {
            let cx = (x1 >> 1) + (x2 >> 1) + ((x1 & 1) & (x2 & 1));
            let cy = (y1 >> 1) + (y2 >> 1) + ((y1 & 1) & (y2 & 1));
            self.line(x1, y1, cx, cy);
            self.line(cx, cy, x2, y2);
            return;
        }
        let mut dy = y2 - y1;
        let ex1 = x1 >> SUBPIXEL_SHIFT;
        let mut ey1 = y1 >> SUBPIXEL_SHIFT;
        let ey2 = y2 >> SUBPIXEL_SHIFT;
        let fy1 = y1 & SUBPIXEL_MASK;
        let fy2 = y2 & SUBPIXEL_MASK;
        self.set_curr_cell(ex1, ey1);
        if ey1 == ey2 {
            self.render_hline(ey1, x1, fy1, x2, fy2);
            return;
        }
        let mut incr = 1;
        if dx == 0 {
            let ex = x1 >> SUBPIXEL_SHIFT;
            let two_fx = (x1 - (ex << SUBPIXEL_SHIFT)) << 1;
            let mut first = SUBPIXEL_SCALE;
            if dy < 0 {
                first = 0;
                incr = -1;
            }
            let delta = first - fy1;
            self.add(delta, two_fx * delta);
            ey1 += incr;
            self.set_curr_cell(ex, ey1);
            let delta = first + first - SUBPIXEL_SCALE;
            let area = two_fx * delta;
            while ey1 != ey2 {
                // Agg assigns (the cell is fresh here); adding to a fresh cell is the same.
                self.add(delta, area);
                ey1 += incr;
                self.set_curr_cell(ex, ey1);
            }
            let delta = fy2 - SUBPIXEL_SCALE + first;
            self.add(delta, two_fx * delta);
            return;
        }
        let mut p = (SUBPIXEL_SCALE - fy1) * dx;
        let mut first = SUBPIXEL_SCALE;
        if dy < 0 {
            p = fy1 * dx;
            first = 0;
            incr = -1;
            dy = -dy;
        }
        let mut delta = p / dy;
        let mut m = p % dy;
        if m < 0 {
            delta -= 1;
            m += dy;
        }
        let mut x_from = x1 + delta;
        self.render_hline(ey1, x1, fy1, x_from, first);
        ey1 += incr;
        self.set_curr_cell(x_from >> SUBPIXEL_SHIFT, ey1);
        if ey1 != ey2 {
            let p = SUBPIXEL_SCALE * dx;
            let mut lift = p / dy;
            let mut rem = p % dy;
            if rem < 0 {
                lift -= 1;
                rem += dy;
            }
            m -= dy;
            while ey1 != ey2 {
                delta = lift;
                m += rem;
                if m >= 0 {
                    m -= dy;
                    delta += 1;
                }
                let x_to = x_from + delta;
                self.render_hline(ey1, x_from, SUBPIXEL_SCALE - first, x_to, first);
                x_from = x_to;
                ey1 += incr;
                self.set_curr_cell(x_from >> SUBPIXEL_SHIFT, ey1);
            }
        }
        self.render_hline(ey1, x_from, SUBPIXEL_SCALE - first, x2, fy2);
    }

    /// `calculate_alpha` with the non-zero rule and linear gamma.
    fn alpha(area: i32) -> u8 {
        let cover = (area >> (SUBPIXEL_SHIFT * 2 + 1 - 8)).abs();
        cover.min(255) as u8
    }

    /// The 8-bit covers of the touched rows, as `sweep_scanline` computes them: calls
    /// `f(x, y, cover)` for every non-zero cover in the window. Left of a row's touched columns
    /// the running cover is 0; right of them it stays what it is, which is not 0 where a contour
    /// ran on past the window's right edge (its cells there are dropped): those pixels are
    /// covered up to the edge.
    pub fn sweep(&self, mut f: impl FnMut(i32, i32, u8)) {
        let w = self.w as usize;
        for (r, cols) in self.touched() {
            let (row, y) = (r * w, self.y0 + r as i32);
            let mut cover = 0i32;
            for x in cols.clone() {
                cover += self.cover[row + x];
                let a = Self::alpha((cover << (SUBPIXEL_SHIFT + 1)) - self.area[row + x]);
                if a != 0 {
                    f(self.x0 + x as i32, y, a);
                }
            }
            let a = Self::alpha(cover << (SUBPIXEL_SHIFT + 1));
            if a != 0 {
                for x in cols.end() + 1..w {
                    f(self.x0 + x as i32, y, a);
                }
            }
        }
    }
}

/// Agg's Liang-Barsky clipping flags.
fn clipping_flags(x: f64, y: f64, b: &(f64, f64, f64, f64)) -> u32 {
    (x > b.2) as u32 | ((y > b.3) as u32) << 1 | ((x < b.0) as u32) << 2 | ((y < b.1) as u32) << 3
}

fn clipping_flags_y(y: f64, b: &(f64, f64, f64, f64)) -> u32 {
    ((y > b.3) as u32) << 1 | ((y < b.1) as u32) << 3
}

/// `rasterizer_scanline_aa<rasterizer_sl_clip_dbl>`: move-to / line-to / close in pixel
/// coordinates, clipped to the clip box like Agg (segments outside in x run along the box
/// border, which keeps the winding inside), auto-closing every contour.
pub struct Rasterizer {
    pub cells: Cells,
    clip: Option<(f64, f64, f64, f64)>,
    start: (f64, f64),
    last: (f64, f64),
    f1: u32,
    open: bool,
}

fn xi(v: f64) -> i32 {
    iround(v * SUBPIXEL_SCALE as f64)
}

impl Rasterizer {
    pub fn new(cells: Cells, clip: Option<(f64, f64, f64, f64)>) -> Rasterizer {
        Rasterizer { cells, clip, start: (0.0, 0.0), last: (0.0, 0.0), f1: 0, open: false }
    }

    fn clip_y(&mut self, (x1, y1): (f64, f64), (x2, y2): (f64, f64), f1: u32, f2: u32) {
        let b = self.clip.expect("clipping");
        let (f1, f2) = (f1 & 10, f2 & 10);
        if (f1 | f2) == 0 {
            self.cells.line(xi(x1), xi(y1), xi(x2), xi(y2));
            return;
        }
        if f1 == f2 {
            return;
        }
        let (mut tx1, mut ty1, mut tx2, mut ty2) = (x1, y1, x2, y2);
        if f1 & 8 != 0 {
            tx1 = x1 + (b.1 - y1) * (x2 - x1) / (y2 - y1);
            ty1 = b.1;
        }
        if f1 & 2 != 0 {
            tx1 = x1 + (b.3 - y1) * (x2 - x1) / (y2 - y1);
            ty1 = b.3;
        }
        if f2 & 8 != 0 {
            tx2 = x1 + (b.1 - y1) * (x2 - x1) / (y2 - y1);
            ty2 = b.1;
        }
        if f2 & 2 != 0 {
            tx2 = x1 + (b.3 - y1) * (x2 - x1) / (y2 - y1);
            ty2 = b.3;
        }
        self.cells.line(xi(tx1), xi(ty1), xi(tx2), xi(ty2));
    }

    fn clipper_line_to(&mut self, x2: f64, y2: f64) {
        let Some(b) = self.clip else {
            self.cells.line(xi(self.last.0), xi(self.last.1), xi(x2), xi(y2));
            self.last = (x2, y2);
            return;
        };
        let f2 = clipping_flags(x2, y2, &b);
        if (self.f1 & 10) == (f2 & 10) && (self.f1 & 10) != 0 {
            self.last = (x2, y2);
            self.f1 = f2;
            return;
        }
        let (x1, y1) = self.last;
        let f1 = self.f1;
        let md = |a: f64, bb: f64, c: f64| a * bb / c;
        match ((f1 & 5) << 1) | (f2 & 5) {
            0 => self.clip_y((x1, y1), (x2, y2), f1, f2),
            1 => {
                let y3 = y1 + md(b.2 - x1, y2 - y1, x2 - x1);
                let f3 = clipping_flags_y(y3, &b);
                self.clip_y((x1, y1), (b.2, y3), f1, f3);
                self.clip_y((b.2, y3), (b.2, y2), f3, f2);
            }
            2 => {
                let y3 = y1 + md(b.2 - x1, y2 - y1, x2 - x1);
                let f3 = clipping_flags_y(y3, &b);
                self.clip_y((b.2, y1), (b.2, y3), f1, f3);
                self.clip_y((b.2, y3), (x2, y2), f3, f2);
            }
            3 => self.clip_y((b.2, y1), (b.2, y2), f1, f2),
            4 => {
                let y3 = y1 + md(b.0 - x1, y2 - y1, x2 - x1);
                let f3 = clipping_flags_y(y3, &b);
                self.clip_y((x1, y1), (b.0, y3), f1, f3);
                self.clip_y((b.0, y3), (b.0, y2), f3, f2);
            }
            6 => {
                let y3 = y1 + md(b.2 - x1, y2 - y1, x2 - x1);
                let y4 = y1 + md(b.0 - x1, y2 - y1, x2 - x1);
                let f3 = clipping_flags_y(y3, &b);
                let f4 = clipping_flags_y(y4, &b);
                self.clip_y((b.2, y1), (b.2, y3), f1, f3);
                self.clip_y((b.2, y3), (b.0, y4), f3, f4);
                self.clip_y((b.0, y4), (b.0, y2), f4, f2);
            }
            8 => {
                let y3 = y1 + md(b.0 - x1, y2 - y1, x2 - x1);
                let f3 = clipping_flags_y(y3, &b);
                self.clip_y((b.0, y1), (b.0, y3), f1, f3);
                self.clip_y((b.0, y3), (x2, y2), f3, f2);
            }
            9 => {
                let y3 = y1 + md(b.0 - x1, y2 - y1, x2 - x1);
                let y4 = y1 + md(b.2 - x1, y2 - y1, x2 - x1);
                let f3 = clipping_flags_y(y3, &b);
                let f4 = clipping_flags_y(y4, &b);
                self.clip_y((b.0, y1), (b.0, y3), f1, f3);
                self.clip_y((b.0, y3), (b.2, y4), f3, f4);
                self.clip_y((b.2, y4), (b.2, y2), f4, f2);
            }
            12 => self.clip_y((b.0, y1), (b.0, y2), f1, f2),
            _ => {}
        }
        self.f1 = f2;
        self.last = (x2, y2);
    }

    pub fn close_polygon(&mut self) {
        if self.open {
            let (x, y) = self.start;
            self.clipper_line_to(x, y);
            self.open = false;
        }
    }

    pub fn move_to(&mut self, x: f64, y: f64) {
        self.close_polygon();
        self.start = (x, y);
        self.last = (x, y);
        if let Some(b) = self.clip {
            self.f1 = clipping_flags(x, y, &b);
        }
    }

    pub fn line_to(&mut self, x: f64, y: f64) {
        self.clipper_line_to(x, y);
        self.open = true;
    }

    /// `add_path` of a flattened path.
    pub fn add_path(&mut self, path: &[(Cmd, f64, f64)]) {
        for &(cmd, x, y) in path {
            match cmd {
                Cmd::MoveTo => self.move_to(x, y),
                Cmd::LineTo => self.line_to(x, y),
                Cmd::Close => self.close_polygon(),
            }
        }
        self.close_polygon();
    }

    /// Forget the outline (keeping the clip box).
    pub fn reset(&mut self) {
        self.cells.clear();
        self.open = false;
    }
}

/// Agg's `rgba8::mult_cover` (a * b / 255, rounded).
pub fn mult_cover(a: u32, b: u32) -> u32 {
    let t = a * b + 128;
    ((t >> 8) + t) >> 8
}

/// matplotlib's `fixed_blender_rgba_plain::blend_pix` onto an opaque pixel (alpha 255).
pub fn blend_plain(dst: i64, src: i64, alpha: i64) -> u8 {
    let da = 255i64;
    let r = dst * da;
    let a = ((alpha + da) << 8) - alpha * da;
    ((((src << 8) - r) * alpha + (r << 8)) / a) as u8
}

/// Blend one pixel as `renderer_scanline_aa_solid` does: an opaque colour at full cover is
/// copied, anything else goes through the plain blender with `mult_cover(alpha, cover)`.
pub fn blend_pixel(px: &mut [u8], color: [u8; 3], alpha: u8, cover: u8) {
    if alpha == 255 && cover == 255 {
        px.copy_from_slice(&color);
        return;
    }
    let a = mult_cover(alpha as u32, cover as u32) as i64;
    if a == 0 {
        return;
    }
    for c in 0..3 {
        px[c] = blend_plain(px[c] as i64, color[c] as i64, a);
    }
}
