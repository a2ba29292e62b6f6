//! Waymo's occupancy-flow grids (occupancy_flow_renderer / occupancy_flow_grids), for any task
//! config.
//!
//! Every agent box is moved into the SDC frame (SDC at the origin, heading up the image; the
//! headings' sines and cosines as TensorFlow computes them, [`super::trig`]), sampled
//! on a lattice of `points_length x points_width` points that includes its edges, and each point
//! is rounded (half to even, as `tf.round`) to a cell. Occupancy is "some valid point of the
//! agent type lands in the cell". Flow is backward and in cells: a point drawn at its step-`t`
//! cell carries `cell(t - w) - cell(t)` (w = steps per waypoint), averaged over the points that
//! land in the cell. The arithmetic is float32 in the same order as the reference, so the cells
//! agree exactly.

use super::frame::{Frame, MapPoints, ObjectType, Scene, Tracks, CURRENT};
use super::trig::{tf_cos, tf_sin};

/// An `OccupancyFlowTaskConfig` (only the fields the grids use).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridConfig {
    /// Grid width in cells (columns).
    pub width: usize,
    /// Grid height in cells (rows).
    pub height: usize,
    /// The SDC's column and row (`sdc_x`, `sdc_y`), in cells.
    pub sdc_x: i32,
    /// See `sdc_x`.
    pub sdc_y: i32,
    /// Cells per metre (3.2: a cell is 0.3125 m).
    pub pixels_per_meter: f32,
    /// Lattice points sampled along an agent box's length.
    pub points_length: usize,
    /// Lattice points sampled across an agent box's width.
    pub points_width: usize,
    /// History steps before the current one (10 at 10 Hz).
    pub num_past_steps: usize,
    /// Future steps after the current one (80: 8 s at 10 Hz).
    pub num_future_steps: usize,
    /// Waypoints the future is divided into (8, one per second).
    pub num_waypoints: usize,
}

impl GridConfig {
    /// The challenge's (and STrajNet's truth) config: 256 cells, SDC at column 128, row 192.
    pub const DEFAULT: GridConfig = GridConfig {
        width: 256,
        height: 256,
        sdc_x: 128,
        sdc_y: 192,
        pixels_per_meter: 3.2,
        points_length: 48,
        points_width: 16,
        num_past_steps: 10,
        num_future_steps: 80,
        num_waypoints: 8,
    };
    /// STrajNet's 512-cell input config (challenge preset): SDC at column 256, row 320.
    pub const LARGE: GridConfig = GridConfig { width: 512, height: 512, sdc_x: 256, sdc_y: 320, ..Self::DEFAULT };

    /// The input grid of a preset (256: paper, 512: challenge).
    pub fn for_grid(g: usize) -> GridConfig {
        if g == 512 {
            Self::LARGE
        } else {
            Self::DEFAULT
        }
    }
    /// Steps per waypoint (`num_future_steps / num_waypoints`, 10).
    pub fn waypoint_size(&self) -> usize {
        self.num_future_steps / self.num_waypoints
    }
    /// Image column and row of an SDC-frame point (x right, y forward), unbounded.
    pub fn cell(&self, x: f32, y: f32) -> (i32, i32) {
        let c = round_even(x * self.pixels_per_meter);
        let r = round_even(-y * self.pixels_per_meter);
        (sat(c) + self.sdc_x, sat(r) + self.sdc_y)
    }
    /// Whether cell `(column, row)` lies inside the grid.
    pub fn in_fov(&self, (c, r): (i32, i32)) -> bool {
        c >= 0 && r >= 0 && (c as usize) < self.width && (r as usize) < self.height
    }
}

/// `tf.round`: to the nearest integer, ties to even. Adding and removing 1.5 * 2^23 rounds in
/// the FPU's default (ties-to-even) mode, without the libm call `round_ties_even` becomes on
/// targets without SSE4.1; beyond 2^22 every f32 is already an integer (or NaN / infinite).
#[inline]
pub fn round_even(v: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    if v.abs() < 4_194_304.0 {
        (v + MAGIC) - MAGIC
    } else {
        v.round_ties_even()
    }
}

/// f32 -> i32 that saturates far outside any grid (inputs are finite; a far-off point must stay
/// far off, never wrap into the grid).
fn sat(v: f32) -> i32 {
    v.clamp(-1.0e9, 1.0e9) as i32
}

/// Agent classes of the occupancy task (`state/type` values).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AgentType {
    /// `TYPE_VEHICLE`.
    Vehicle = 1,
    /// `TYPE_PEDESTRIAN`.
    Pedestrian = 2,
    /// `TYPE_CYCLIST`.
    Cyclist = 3,
}

impl AgentType {
    /// The three types, in `state/type` code order.
    pub const ALL: [AgentType; 3] = [AgentType::Vehicle, AgentType::Pedestrian, AgentType::Cyclist];
    /// Plural lower-case name (`vehicles`, `pedestrians`, `cyclists`), as Waymo's metric names use it.
    pub fn name(self) -> &'static str {
        match self {
            AgentType::Vehicle => "vehicles",
            AgentType::Pedestrian => "pedestrians",
            AgentType::Cyclist => "cyclists",
        }
    }
}

/// Which agents a future grid shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Who {
    /// Every agent of the type.
    All,
    /// Agents valid at some history step (past or current).
    Observed,
    /// Agents never valid in the history.
    Occluded,
}

/// The SDC's current pose and the rotation into its frame.
#[derive(Clone, Copy, Debug)]
pub struct SdcFrame {
    /// The SDC's agent index.
    pub index: usize,
    /// The SDC's current world x, metres.
    pub x: f64,
    /// The SDC's current world y, metres.
    pub y: f64,
    /// The SDC's current heading, radians.
    pub yaw: f32,
    /// The rotation into the SDC frame, `pi/2 - yaw` (f32), radians.
    pub angle: f32,
    /// `cos(angle)`.
    pub cos: f32,
    /// `sin(angle)`.
    pub sin: f32,
}

impl SdcFrame {
    /// The frame of the ego of `frame` (which must be valid at the current step: see
    /// [`Frame::validate`]).
    pub fn new(frame: &Frame) -> SdcFrame {
        let h = &frame.agents.history;
        let i = h.at(frame.ego, CURRENT);
        let yaw = h.heading[i];
        let angle = std::f32::consts::FRAC_PI_2 - yaw;
        SdcFrame { index: frame.ego, x: h.x[i], y: h.y[i], yaw, angle, cos: angle.cos(), sin: angle.sin() }
    }
    /// World x, y to the SDC frame: translate (in f64, rounded to f32: for f32 positions the
    /// reference's f32 subtraction), then rotate by `angle` in f32.
    pub fn to_frame(&self, x: f64, y: f64) -> (f32, f32) {
        let (dx, dy) = ((x - self.x) as f32, (y - self.y) as f32);
        (self.cos * dx - self.sin * dy, self.sin * dx + self.cos * dy)
    }
    /// A world-frame vector (velocity) rotated into the SDC frame.
    pub fn rotate(&self, x: f32, y: f32) -> (f32, f32) {
        (self.cos * x - self.sin * y, self.sin * x + self.cos * y)
    }
}

/// One agent state in the SDC frame, ready for sampling.
#[derive(Clone, Copy, Debug, Default)]
struct BoxState {
    x: f32,
    y: f32,
    cos: f32,
    sin: f32,
    length: f32,
    width: f32,
}

/// All agent boxes of a frame (and, for truth, its future) in the SDC frame, with their types
/// and validity. Steps are absolute: 0..=10 the history, 11.. the future.
pub struct AgentBoxes {
    agents: usize,
    steps: usize,
    boxes: Vec<BoxState>,
    valid: Vec<bool>,
    kind: Vec<ObjectType>,
    /// Valid at some history step.
    observed: Vec<bool>,
    /// The SDC frame the boxes are in.
    pub sdc: SdcFrame,
}

impl AgentBoxes {
    /// The history boxes of `frame` (steps 0..=10), for the model inputs.
    pub fn history(frame: &Frame) -> AgentBoxes {
        Self::of(frame, &[&frame.agents.history])
    }
    /// The history and future boxes of a recorded scene (steps 0..=90), for the truth grids.
    pub fn recorded(scene: &Scene) -> AgentBoxes {
        Self::of(&scene.frame, &[&scene.frame.agents.history, &scene.future])
    }

    /// The boxes of `parts` (consecutive runs of steps of the frame's agents) moved into the
    /// ego's frame.
    fn of(frame: &Frame, parts: &[&Tracks]) -> AgentBoxes {
        let sdc = SdcFrame::new(frame);
        let agents = frame.agents.len();
        let steps: usize = parts.iter().map(|t| t.steps).sum();
        let mut boxes = Vec::with_capacity(agents * steps);
        let mut valid = Vec::with_capacity(agents * steps);
        for a in 0..agents {
            for t in parts {
                for i in t.at(a, 0)..t.at(a, t.steps) {
                    let (x, y) = sdc.to_frame(t.x[i], t.y[i]);
                    let yaw = t.heading[i] + sdc.angle;
                    boxes.push(BoxState { x, y, cos: tf_cos(yaw), sin: tf_sin(yaw), length: t.length[i], width: t.width[i] });
                    valid.push(t.valid[i]);
                }
            }
        }
        let observed = (0..agents).map(|a| valid[a * steps..a * steps + CURRENT + 1].iter().any(|&v| v)).collect();
        AgentBoxes { agents, steps, boxes, valid, kind: frame.agents.kind.clone(), observed, sdc }
    }

    fn shows(&self, a: usize, ty: AgentType, who: Who) -> bool {
        self.kind[a].class() == Some(ty)
            && match who {
                Who::All => true,
                Who::Observed => self.observed[a],
                Who::Occluded => !self.observed[a],
            }
    }

    /// Whether some lattice point of agent `a`'s box at `step` can land in the grid: false only
    /// when the whole box, widened by a cell on every side, lies outside it, so skipping such
    /// boxes changes nothing (a lattice point is within half the box's extent of its centre).
    fn reaches_grid(&self, cfg: &GridConfig, a: usize, step: usize) -> bool {
        let b = &self.boxes[a * self.steps + step];
        let half_x = 0.5 * ((b.cos * b.length).abs() + (b.sin * b.width).abs());
        let half_y = 0.5 * ((b.sin * b.length).abs() + (b.cos * b.width).abs());
        let ppm = cfg.pixels_per_meter;
        let (c, r) = (b.x * ppm + cfg.sdc_x as f32, -b.y * ppm + cfg.sdc_y as f32);
        let (ex, ey) = (half_x * ppm + 1.0, half_y * ppm + 1.0);
        c + ex >= -0.5 && c - ex <= cfg.width as f32 - 0.5 && r + ey >= -0.5 && r - ey <= cfg.height as f32 - 0.5
    }

    /// Call `f` with the (unbounded) cell of every sample point of agent `a` at `step`, in a
    /// fixed point order (length-major): the hot loop of the scene pipeline, 768 points per box
    /// and step. The products of the box's axes with the unit lattice are computed once per box
    /// (the same f32 products the reference forms per point), and a lattice row's cells at once
    /// by [`row_cells`] wherever its rounding is exact: every point within 2^22 cells of the
    /// SDC, which holds unless a box is kilometres long or hundreds of kilometres away.
    fn for_each_cell(&self, lat: &mut Lattice, cfg: &GridConfig, a: usize, step: usize, mut f: impl FnMut(usize, (i32, i32))) {
        let b = &self.boxes[a * self.steps + step];
        lat.scale(b.cos * b.length, b.sin * b.length, b.sin * b.width, b.cos * b.width);
        let nw = lat.v.len();
        let ppm = cfg.pixels_per_meter;
        let reach = (b.x.abs().max(b.y.abs()) + b.length.abs() + b.width.abs()) * ppm;
        if reach < 4.0e6 {
            for i in 0..lat.u.len() {
                let row = RowOrigin { cu: lat.cu[i], su: lat.su[i], x: b.x, y: b.y, ppm, sdc: (cfg.sdc_x, cfg.sdc_y) };
                row_cells(&row, (&lat.sv, &lat.cv), (&mut lat.cols[..nw], &mut lat.rows[..nw]));
                for j in 0..nw {
                    f(i * nw + j, (lat.cols[j], lat.rows[j]));
                }
            }
        } else {
            for i in 0..lat.u.len() {
                for j in 0..nw {
                    // px = cl * u - sw * v + x, py = sl * u + cw * v + y, in the reference's order.
                    let px = lat.cu[i] - lat.sv[j] + b.x;
                    let py = lat.su[i] + lat.cv[j] + b.y;
                    f(i * nw + j, cfg.cell(px, py));
                }
            }
        }
    }

    /// Mark every cell agent `a`'s box at `step` covers: `grid[cell * stride + offset] = 1`.
    fn mark(
        &self,
        lat: &mut Lattice,
        cfg: &GridConfig,
        (a, step): (usize, usize),
        grid: &mut [u8],
        (stride, offset): (usize, usize),
    ) {
        if !self.valid[a * self.steps + step] || !self.reaches_grid(cfg, a, step) {
            return;
        }
        let (w, h) = (cfg.width as u32, cfg.height as u32);
        self.for_each_cell(lat, cfg, a, step, |_, (c, r)| {
            let (c, r) = (c as u32, r as u32);
            if c < w && r < h {
                grid[(r * w + c) as usize * stride + offset] = 1;
            }
        });
    }

    /// Occupancy of one agent type at absolute `steps`, as `[H, W, steps.len()]` 0/1 bytes.
    pub fn occupancy(&self, cfg: &GridConfig, ty: AgentType, steps: &[usize], who: Who) -> Vec<u8> {
        let n = steps.len();
        let mut grid = vec![0u8; cfg.height * cfg.width * n];
        let mut lat = Lattice::new(cfg);
        for a in (0..self.agents).filter(|&a| self.shows(a, ty, who)) {
            for (k, &s) in steps.iter().enumerate() {
                self.mark(&mut lat, cfg, (a, s), &mut grid, (n, k));
            }
        }
        grid
    }

    /// STrajNet's occupancy input in one pass: the history steps `0..=CURRENT` of vehicles in
    /// channel 0 and of pedestrians and cyclists in channel 1 (their clipped sum is their
    /// union), `[H, W, 11, 2]` 0/1 bytes.
    pub fn history_occupancy(&self, cfg: &GridConfig) -> Vec<u8> {
        let n = CURRENT + 1;
        let mut grid = vec![0u8; cfg.height * cfg.width * n * 2];
        let mut lat = Lattice::new(cfg);
        for a in 0..self.agents {
            let channel = match self.kind[a].class() {
                Some(AgentType::Vehicle) => 0,
                Some(AgentType::Pedestrian | AgentType::Cyclist) => 1,
                None => continue,
            };
            for s in 0..n {
                self.mark(&mut lat, cfg, (a, s), &mut grid, (2 * n, 2 * s + channel));
            }
        }
        grid
    }

    /// Backward flow of one agent type at absolute `steps` (each >= waypoint size), as
    /// `[H, W, steps.len(), 2]` (dx, dy) in cells.
    pub fn flow(&self, cfg: &GridConfig, ty: AgentType, steps: &[usize]) -> Vec<f32> {
        let n = steps.len();
        let cells = cfg.height * cfg.width;
        let mut sum = vec![[0i64; 3]; cells * n];
        let wp = cfg.waypoint_size();
        let mut lat = Lattice::new(cfg);
        let mut origin = vec![(0i32, 0i32); cfg.points_length * cfg.points_width];
        for a in (0..self.agents).filter(|&a| self.shows(a, ty, Who::All)) {
            for (k, &s) in steps.iter().enumerate() {
                if s < wp || !self.valid[a * self.steps + s] || !self.valid[a * self.steps + s - wp] {
                    continue;
                }
                // Only the later cell is tested against the grid; the origin may lie outside it.
                if !self.reaches_grid(cfg, a, s) {
                    continue;
                }
                self.for_each_cell(&mut lat, cfg, a, s - wp, |p, cell| origin[p] = cell);
                self.for_each_cell(&mut lat, cfg, a, s, |p, cell| {
                    if cfg.in_fov(cell) {
                        let acc = &mut sum[(cell.1 as usize * cfg.width + cell.0 as usize) * n + k];
                        acc[0] += origin[p].0 as i64 - cell.0 as i64;
                        acc[1] += origin[p].1 as i64 - cell.1 as i64;
                        acc[2] += 1;
                    }
                });
            }
        }
        let mut out = vec![0f32; cells * n * 2];
        for (i, acc) in sum.iter().enumerate() {
            if acc[2] > 0 {
                out[2 * i] = acc[0] as f32 / acc[2] as f32;
                out[2 * i + 1] = acc[1] as f32 / acc[2] as f32;
            }
        }
        out
    }

    /// The waypoint grids of one agent type (non-cumulative waypoints).
    pub fn waypoints(&self, cfg: &GridConfig, ty: AgentType) -> WaypointGrids {
        let wp = cfg.waypoint_size();
        let now = cfg.num_past_steps;
        let ends: Vec<usize> = (1..=cfg.num_waypoints).map(|k| now + k * wp).collect();
        let starts: Vec<usize> = ends.iter().map(|e| e - wp).collect();
        let per_step =
            |steps: &[usize], who: Who| -> Vec<u8> { steps.iter().flat_map(|&s| self.occupancy(cfg, ty, &[s], who)).collect() };
        WaypointGrids {
            observed_occupancy: per_step(&ends, Who::Observed),
            occluded_occupancy: per_step(&ends, Who::Occluded),
            flow_origin_occupancy: per_step(&starts, Who::All),
            flow: ends.iter().flat_map(|&s| self.flow(cfg, ty, &[s])).collect(),
            waypoints: cfg.num_waypoints,
            height: cfg.height,
            width: cfg.width,
        }
    }
}

/// `i / (n - 1) - 0.5` computed in double and stored as float32, as the reference builds its
/// unit lattice (a single point sits at the centre).
fn lattice(i: usize, n: usize) -> f32 {
    if n == 1 {
        0.0
    } else {
        (i as f64 * (1.0 / (n - 1) as f64) - 0.5) as f32
    }
}

/// What one row of a box's lattice shares: the length-axis products of its `u`, the box
/// centre, the grid's scale and the SDC's cell.
struct RowOrigin {
    cu: f32,
    su: f32,
    x: f32,
    y: f32,
    ppm: f32,
    sdc: (i32, i32),
}

/// The cells of one lattice row (`px = cu - sv + x`, `py = su + cv + y`, in the reference's
/// order), for the vectoriser: the ties-to-even rounding of [`round_even`] by adding
/// `1.5 * 2^23`, and the rounded integer read straight from the sum's mantissa bits, exact for
/// |value| < 2^22 cells, which [`AgentBoxes::for_each_cell`] checks before it calls this.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1"))]
fn row_cells(o: &RowOrigin, (sv, cv): (&[f32], &[f32]), (cols, rows): (&mut [i32], &mut [i32])) {
    const MAGIC: f32 = 12_582_912.0;
    const MAGIC_BITS: i32 = 0x4b40_0000;
    for (((c, r), &s), &k) in cols.iter_mut().zip(rows.iter_mut()).zip(sv).zip(cv) {
        let px = o.cu - s + o.x;
        let py = o.su + k + o.y;
        *c = (px * o.ppm + MAGIC).to_bits() as i32 - MAGIC_BITS + o.sdc.0;
        *r = (-py * o.ppm + MAGIC).to_bits() as i32 - MAGIC_BITS + o.sdc.1;
    }
}

/// The unit lattice of a config and its products with one box's axes (reused box after box).
struct Lattice {
    /// Along the length, `points_length` values.
    u: Vec<f32>,
    /// Across the width, `points_width` values.
    v: Vec<f32>,
    /// `cos(yaw) * length * u`.
    cu: Vec<f32>,
    /// `sin(yaw) * length * u`.
    su: Vec<f32>,
    /// `sin(yaw) * width * v`.
    sv: Vec<f32>,
    /// `cos(yaw) * width * v`.
    cv: Vec<f32>,
    /// Scratch: the cells of one lattice row.
    cols: Vec<i32>,
    /// Scratch: the cells of one lattice row.
    rows: Vec<i32>,
}

impl Lattice {
    fn new(cfg: &GridConfig) -> Lattice {
        let (nl, nw) = (cfg.points_length, cfg.points_width);
        Lattice {
            u: (0..nl).map(|i| lattice(i, nl)).collect(),
            v: (0..nw).map(|j| lattice(j, nw)).collect(),
            cu: vec![0.0; nl],
            su: vec![0.0; nl],
            sv: vec![0.0; nw],
            cv: vec![0.0; nw],
            cols: vec![0; nw],
            rows: vec![0; nw],
        }
    }
    /// The products for a box whose axes are `(cl, sl)` along its length and `(sw, cw)` across.
    fn scale(&mut self, cl: f32, sl: f32, sw: f32, cw: f32) {
        for (i, &u) in self.u.iter().enumerate() {
            (self.cu[i], self.su[i]) = (cl * u, sl * u);
        }
        for (j, &v) in self.v.iter().enumerate() {
            (self.sv[j], self.cv[j]) = (sw * v, cw * v);
        }
    }
}

/// Waypoint grids of one agent type: `[K, H, W]` occupancies, `[K, H, W, 2]` flow.
#[derive(Clone, Debug)]
pub struct WaypointGrids {
    /// Observed agents (valid in the history) at the end of each waypoint, `[K,H,W]` 0/1.
    pub observed_occupancy: Vec<u8>,
    /// Occluded agents (never valid in the history) at the end of each waypoint, `[K,H,W]` 0/1.
    pub occluded_occupancy: Vec<u8>,
    /// All agents at the start of each waypoint (where the backward flow points), `[K,H,W]` 0/1.
    pub flow_origin_occupancy: Vec<u8>,
    /// Backward flow `(dx, dy)` in cells at the end of each waypoint, `[K,H,W,2]`.
    pub flow: Vec<f32>,
    /// Number of waypoints `K`.
    pub waypoints: usize,
    /// Grid height `H` in cells.
    pub height: usize,
    /// Grid width `W` in cells.
    pub width: usize,
}

/// `vis/roadgraph` (`render_roadgraph_from_inputs`): 1 where a road-graph point lands, `[H, W]`.
pub fn roadgraph(map: &MapPoints, sdc: &SdcFrame, cfg: &GridConfig) -> Vec<u8> {
    let mut grid = vec![0u8; cfg.height * cfg.width];
    for i in 0..map.len() {
        let (x, y) = sdc.to_frame(map.x[i], map.y[i]);
        let cell = cfg.cell(x, y);
        if cfg.in_fov(cell) {
            grid[cell.1 as usize * cfg.width + cell.0 as usize] = 1;
        }
    }
    grid
}

impl AgentBoxes {
    /// `vis/agent_trails` (`_create_agent_trails`, gamma 0.8): past and current occupancy of all
    /// three types, older steps decayed, `[H, W]`.
    pub fn agent_trails(&self, cfg: &GridConfig) -> Vec<f32> {
        const GAMMA: f32 = 0.8;
        let steps: Vec<usize> = (0..=cfg.num_past_steps).collect();
        let n = steps.len();
        let per_type: Vec<Vec<u8>> = AgentType::ALL.iter().map(|&t| self.occupancy(cfg, t, &steps, Who::All)).collect();
        let mut trails = vec![0f32; cfg.height * cfg.width];
        for (p, v) in trails.iter_mut().enumerate() {
            let new = |s: usize| per_type.iter().map(|g| g[p * n + s] as f32).sum::<f32>();
            for s in 0..n - 1 {
                *v = (*v * GAMMA + new(s)).clamp(0.0, 1.0);
            }
            *v = (*v * GAMMA * GAMMA + new(n - 1)).clamp(0.0, 1.0);
        }
        trails
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `row_cells` rounds as `GridConfig::cell` does, ties included, wherever it is used.
    #[test]
    fn row_cells_equal_the_scalar_cells() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        for cfg in [GridConfig::DEFAULT, GridConfig::LARGE] {
            let mut lat = Lattice::new(&cfg);
            for case in 0..2000 {
                // Box centres near and far (up to 1e6 m), some on exact half-cell boundaries.
                let scale = [10.0, 100.0, 1e4, 1e6][case % 4];
                let (mut x, mut y) = ((uniform() - 0.5) * scale, (uniform() - 0.5) * scale);
                if case % 3 == 0 {
                    x = ((x * 3.2).round() + 0.5) / 3.2;
                    y = ((y * 3.2).round() - 0.5) / 3.2;
                }
                let yaw = (uniform() - 0.5) * 14.0;
                let (cos, sin) = (super::super::trig::tf_cos(yaw), super::super::trig::tf_sin(yaw));
                let (length, width) = (uniform() * 12.0, uniform() * 3.0);
                lat.scale(cos * length, sin * length, sin * width, cos * width);
                let nw = lat.v.len();
                for i in 0..lat.u.len() {
                    let row =
                        RowOrigin { cu: lat.cu[i], su: lat.su[i], x, y, ppm: cfg.pixels_per_meter, sdc: (cfg.sdc_x, cfg.sdc_y) };
                    row_cells(&row, (&lat.sv, &lat.cv), (&mut lat.cols[..nw], &mut lat.rows[..nw]));
                    for j in 0..nw {
                        let want = cfg.cell(lat.cu[i] - lat.sv[j] + x, lat.su[i] + lat.cv[j] + y);
                        assert_eq!((lat.cols[j], lat.rows[j]), want, "case {case} point ({i}, {j})");
                    }
                }
            }
        }
    }
}
