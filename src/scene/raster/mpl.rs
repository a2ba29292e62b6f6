//! matplotlib's path clean-up before Agg sees a path (`src/path_converters.h`), in the order
//! the Agg backend's `draw_path` applies them: clipping of stroked lines to the canvas plus one
//! pixel (`PathClipper`), snapping of rectilinear paths to pixel centres (`PathSnapper`), and
//! the simplification of paths of 128 vertices or more (`PathSimplifier`, which merges nearly
//! parallel runs of segments). Each works on a whole path here instead of vertex by vertex;
//! the output is the same sequence of commands.

use super::agg::{Cmd, Path};

/// Agg's `clip_line_segment` (Liang-Barsky) against `b = (x1, y1, x2, y2)`: returns `>= 4`
/// when fully clipped, bit 1 when the first point moved, bit 2 when the second did.
fn clip_line_segment(p1: &mut (f64, f64), p2: &mut (f64, f64), b: &(f64, f64, f64, f64)) -> u32 {
    let flags = |x: f64, y: f64| (x > b.2) as u32 | ((y > b.3) as u32) << 1 | ((x < b.0) as u32) << 2 | ((y < b.1) as u32) << 3;
    let f1 = flags(p1.0, p1.1);
    let f2 = flags(p2.0, p2.1);
    if (f1 | f2) == 0 {
        return 0;
    }
    const X: u32 = 4 | 1;
    const Y: u32 = 8 | 2;
    if (f1 & X) != 0 && (f1 & X) == (f2 & X) {
        return 4;
    }
    if (f1 & Y) != 0 && (f1 & Y) == (f2 & Y) {
        return 4;
    }
    let (t1, t2) = (*p1, *p2);
    // clip_move_point
    let move_point = |p: &mut (f64, f64), flags: u32| -> bool {
        if flags & X != 0 {
            if t1.0 == t2.0 {
                return false;
            }
            let bound = if flags & 4 != 0 { b.0 } else { b.2 };
            p.1 = (bound - t1.0) * (t2.1 - t1.1) / (t2.0 - t1.0) + t1.1;
            p.0 = bound;
        }
        let fy = ((p.1 > b.3) as u32) << 1 | ((p.1 < b.1) as u32) << 3;
        if fy & Y != 0 {
            if t1.1 == t2.1 {
                return false;
            }
            let bound = if fy & 8 != 0 { b.1 } else { b.3 };
            p.0 = (bound - t1.1) * (t2.0 - t1.0) / (t2.1 - t1.1) + t1.0;
            p.1 = bound;
        }
        true
    };
    let mut ret = 0;
    if f1 != 0 {
        if !move_point(p1, f1) {
            return 4;
        }
        if p1.0 == p2.0 && p1.1 == p2.1 {
            return 4;
        }
        ret |= 1;
    }
    if f2 != 0 {
        if !move_point(p2, f2) {
            return 4;
        }
        if p1.0 == p2.0 && p1.1 == p2.1 {
            return 4;
        }
        ret |= 2;
    }
    ret
}

/// `PathClipper` with its rectangle `[-1, w + 1] x [-1, h + 1]`, for a path of move-tos and
/// line-tos (the stroked lines; filled paths are not clipped).
pub fn clip(path: &[(Cmd, f64, f64)], w: f64, h: f64) -> Path {
    let b = (-1.0, -1.0, w + 1.0, h + 1.0);
    let inside = |x: f64, y: f64| x >= b.0 && x <= b.2 && y >= b.1 && y <= b.3;
    let mut out = Vec::new();
    let (mut last, mut init) = ((f64::NAN, f64::NAN), (f64::NAN, f64::NAN));
    let (mut moveto, mut has_init, mut was_clipped) = (true, false, false);
    for &(cmd, x, y) in path {
        match cmd {
            Cmd::MoveTo => {
                if moveto && has_init && inside(last.0, last.1) {
                    out.push((Cmd::MoveTo, last.0, last.1));
                }
                init = (x, y);
                last = (x, y);
                has_init = true;
                moveto = true;
                was_clipped = false;
            }
            Cmd::LineTo | Cmd::Close => {
                let (end, closed) = if cmd == Cmd::Close { (init, true) } else { ((x, y), false) };
                if cmd == Cmd::Close && !has_init {
                    out.push((Cmd::Close, last.0, last.1));
                    continue;
                }
                let (mut p0, mut p1) = (last, end);
                let moved = clip_line_segment(&mut p0, &mut p1, &b);
                was_clipped = was_clipped || moved != 0;
                if moved < 4 {
                    if moved & 1 != 0 || moveto {
                        out.push((Cmd::MoveTo, p0.0, p0.1));
                    }
                    out.push((Cmd::LineTo, p1.0, p1.1));
                    if closed && !was_clipped {
                        out.push((Cmd::Close, p1.0, p1.1));
                    }
                    moveto = false;
                }
                if cmd == Cmd::LineTo {
                    last = (x, y);
                }
            }
        }
    }
    if moveto && has_init && inside(last.0, last.1) {
        out.push((Cmd::MoveTo, last.0, last.1));
    }
    out
}

/// matplotlib's `mpl_round_to_int`.
fn round_to_int(v: f64) -> i64 {
    (v + if v >= 0.0 { 0.5 } else { -0.5 }) as i64
}

/// `PathSnapper` in snap mode "auto": a path of at most 1024 vertices (`total_vertices`, the
/// path's own count) whose line-tos are all horizontal or vertical has its vertices moved to
/// pixel centres (odd rounded stroke widths) or pixel corners (even ones). As in matplotlib
/// only line-to segments are tested: a polygon's closing segment may be diagonal.
pub fn snap(path: &mut [(Cmd, f64, f64)], total_vertices: usize, stroke_width: f64) {
    if total_vertices > 1024 || path.is_empty() {
        return;
    }
    let (mut x0, mut y0) = (path[0].1, path[0].2);
    for &(cmd, x1, y1) in &path[1..] {
        if cmd == Cmd::LineTo && (x0 - x1).abs() >= 1e-4 && (y0 - y1).abs() >= 1e-4 {
            return;
        }
        (x0, y0) = (x1, y1);
    }
    let v = if round_to_int(stroke_width) % 2 != 0 { 0.5 } else { 0.0 };
    for p in path.iter_mut().filter(|p| p.0 != Cmd::Close) {
        p.1 = (p.1 + 0.5).floor() + v;
        p.2 = (p.2 + 0.5).floor() + v;
    }
}

/// `PathSimplifier` (threshold `path.simplify_threshold` = 0.111111111111 px) for a path of
/// move-tos and line-tos.
pub fn simplify(path: &[(Cmd, f64, f64)], threshold: f64) -> Path {
    let mut s = Simplifier::new(threshold);
    for &(cmd, x, y) in path {
        if s.moveto || cmd == Cmd::MoveTo {
            s.move_to(x, y);
        } else {
            s.line_to(x, y);
        }
    }
    s.finish()
}

/// `PathSimplifier`'s state between vertices, with matplotlib's member names (without `m_`):
/// the current run of nearly parallel segments starts at `start`, has the direction `orig`,
/// reaches `next` forwards (`fwd_max`, its squared length along `orig`) and `nextb` backwards,
/// and its latest vertex is `last`.
struct Simplifier {
    q: Path,
    thr2: f64,
    moveto: bool,
    after_moveto: bool,
    clipped: bool,
    lastx: f64,
    lasty: f64,
    origdx: f64,
    origdy: f64,
    orig_norm2: f64,
    fwd_max: f64,
    bwd_max: f64,
    last_fwd: bool,
    last_bwd: bool,
    nextx: f64,
    nexty: f64,
    nextbx: f64,
    nextby: f64,
    startx: f64,
    starty: f64,
}

impl Simplifier {
    fn new(threshold: f64) -> Simplifier {
        Simplifier {
            q: Vec::new(),
            thr2: threshold * threshold,
            moveto: true,
            after_moveto: false,
            clipped: false,
            lastx: 0.0,
            lasty: 0.0,
            origdx: 0.0,
            origdy: 0.0,
            orig_norm2: 0.0,
            fwd_max: 0.0,
            bwd_max: 0.0,
            last_fwd: false,
            last_bwd: false,
            nextx: 0.0,
            nexty: 0.0,
            nextbx: 0.0,
            nextby: 0.0,
            startx: 0.0,
            starty: 0.0,
        }
    }

    /// `_push`: emit the run so far and start a new one from its end towards `(x, y)`. At a
    /// move-to this sets state that [`Simplifier::move_to`] then resets, as in matplotlib.
    fn push(&mut self, x: f64, y: f64) {
        let q = &mut self.q;
        if self.bwd_max > 0.0 {
            if self.last_fwd {
                q.push((Cmd::LineTo, self.nextbx, self.nextby));
                q.push((Cmd::LineTo, self.nextx, self.nexty));
            } else {
                q.push((Cmd::LineTo, self.nextx, self.nexty));
                q.push((Cmd::LineTo, self.nextbx, self.nextby));
            }
        } else {
            q.push((Cmd::LineTo, self.nextx, self.nexty));
        }
        if self.clipped {
            q.push((Cmd::MoveTo, self.lastx, self.lasty));
        } else if !self.last_fwd && !self.last_bwd {
            q.push((Cmd::LineTo, self.lastx, self.lasty));
        }
        self.origdx = x - self.lastx;
        self.origdy = y - self.lasty;
        self.orig_norm2 = self.origdx * self.origdx + self.origdy * self.origdy;
        self.fwd_max = self.orig_norm2;
        self.last_fwd = true;
        let l = q[q.len() - 1];
        self.startx = l.1;
        self.starty = l.2;
        self.lastx = x;
        self.nextx = x;
        self.lasty = y;
        self.nexty = y;
        self.bwd_max = 0.0;
        self.last_bwd = false;
        self.clipped = false;
    }

    /// A move-to (or the path's first vertex): ends the run, if any.
    fn move_to(&mut self, x: f64, y: f64) {
        if self.orig_norm2 != 0.0 && !self.after_moveto {
            self.push(x, y);
        }
        self.after_moveto = true;
        self.lastx = x;
        self.lasty = y;
        self.moveto = false;
        self.orig_norm2 = 0.0;
        self.bwd_max = 0.0;
        self.clipped = true;
    }

    /// A line-to: starts a run, extends the current one when `(x, y)` lies within the threshold
    /// of its line, or ends it.
    fn line_to(&mut self, x: f64, y: f64) {
        self.after_moveto = false;
        if self.orig_norm2 == 0.0 {
            if self.clipped {
                self.q.push((Cmd::MoveTo, self.lastx, self.lasty));
                self.clipped = false;
            }
            self.origdx = x - self.lastx;
            self.origdy = y - self.lasty;
            self.orig_norm2 = self.origdx * self.origdx + self.origdy * self.origdy;
            self.fwd_max = self.orig_norm2;
            self.bwd_max = 0.0;
            self.last_fwd = true;
            self.last_bwd = false;
            self.startx = self.lastx;
            self.starty = self.lasty;
            self.lastx = x;
            self.nextx = x;
            self.lasty = y;
            self.nexty = y;
            return;
        }
        let totdx = x - self.startx;
        let totdy = y - self.starty;
        let totdot = self.origdx * totdx + self.origdy * totdy;
        let paradx = totdot * self.origdx / self.orig_norm2;
        let parady = totdot * self.origdy / self.orig_norm2;
        let perpdx = totdx - paradx;
        let perpdy = totdy - parady;
        let perp_norm2 = perpdx * perpdx + perpdy * perpdy;
        if perp_norm2 < self.thr2 {
            let para_norm2 = paradx * paradx + parady * parady;
            self.last_fwd = false;
            self.last_bwd = false;
            if totdot > 0.0 {
                if para_norm2 > self.fwd_max {
                    self.last_fwd = true;
                    self.fwd_max = para_norm2;
                    self.nextx = x;
                    self.nexty = y;
                }
            } else if para_norm2 > self.bwd_max {
                self.last_bwd = true;
                self.bwd_max = para_norm2;
                self.nextbx = x;
                self.nextby = y;
            }
            self.lastx = x;
            self.lasty = y;
            return;
        }
        self.push(x, y);
    }

    /// The end of the path: the pending run and the last vertex.
    fn finish(mut self) -> Path {
        let first_cmd = |moveto: bool, after: bool| if moveto || after { Cmd::MoveTo } else { Cmd::LineTo };
        if self.orig_norm2 != 0.0 {
            self.q.push((first_cmd(self.moveto, self.after_moveto), self.nextx, self.nexty));
            if self.bwd_max > 0.0 {
                self.q.push((first_cmd(self.moveto, self.after_moveto), self.nextbx, self.nextby));
            }
            self.moveto = false;
        }
        self.q.push((first_cmd(self.moveto, self.after_moveto), self.lastx, self.lasty));
        self.q
    }
}
