//! The georeference of a frame's grids: world coordinates to input- and output-grid cells and
//! back, and the model's predictions at world points.
//!
//! The grids are in the ego's frame at the current step: the ego at the origin, heading up the
//! image (towards row 0), 3.2 cells per metre. A world point `p` has SDC-frame coordinates
//! `R(angle) (p - ego)` with `angle = pi/2 - heading` (the f32 angle the scene pipeline rotates
//! by), and lies in cell column `3.2 x + sdc_col`, row `-3.2 y + sdc_row`. Cells are fractional
//! here with their centres at integers: the pipeline rounds a point to the nearest cell, so the
//! integer part of `col + 0.5` is the cell a point is drawn in. The output grid is the 256-cell
//! grid of both presets (ego at column 128, row 192); the input grid is the preset's (the
//! challenge preset's 512 grid has the ego at column 256, row 320).
//!
//! Everything here is f64 (world coordinates are thousands of metres, or hundreds of
//! kilometres in UTM): world → cell → world returns the point to within nanometres.

use super::frame::{Frame, CURRENT};
use super::grids::GridConfig;
use crate::config::{dims, Preset};
use crate::error::{Error, Result};
use crate::io::{sigmoid, Outputs};

/// Which grid a cell coordinate refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Grid {
    /// The model's input grid (`input.ogm`, `input.vec_flow`): 256 or 512 cells.
    Input,
    /// The output grid (logits, truth): 256 cells.
    Output,
}

/// A fractional grid position, centres of cells at integers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    /// Row (image y, down the grid; the ego heads towards row 0).
    pub row: f64,
    /// Column (image x).
    pub col: f64,
}

/// The predicted occupancy probabilities at some world points.
#[derive(Clone, Debug, PartialEq)]
pub struct Occupancy {
    /// Vehicles seen in the history, one probability per point.
    pub observed: Vec<f32>,
    /// Vehicles not seen in the history.
    pub occluded: Vec<f32>,
}

/// The grids of one frame in its world frame.
#[derive(Clone, Copy, Debug)]
pub struct Georef {
    ego_x: f64,
    ego_y: f64,
    cos: f64,
    sin: f64,
    input: GridConfig,
    output: GridConfig,
}

impl Georef {
    /// The georeference of `frame`'s grids for `preset` (validates the frame).
    pub fn new(frame: &Frame, preset: Preset) -> Result<Georef> {
        frame.validate()?;
        let h = &frame.agents.history;
        let i = h.at(frame.ego, CURRENT);
        Ok(Self::from_pose(h.x[i], h.y[i], h.heading[i], preset))
    }

    /// The georeference of an ego at world `(x, y)` with heading `heading` (radians).
    pub fn from_pose(x: f64, y: f64, heading: f32, preset: Preset) -> Georef {
        // The pipeline's rotation angle, computed as it does in f32; its sine and cosine in f64.
        let angle = (std::f32::consts::FRAC_PI_2 - heading) as f64;
        Georef {
            ego_x: x,
            ego_y: y,
            cos: angle.cos(),
            sin: angle.sin(),
            input: GridConfig::for_grid(preset.grid()),
            output: GridConfig::DEFAULT,
        }
    }

    fn config(&self, grid: Grid) -> &GridConfig {
        match grid {
            Grid::Input => &self.input,
            Grid::Output => &self.output,
        }
    }

    /// The cell of world point `(x, y)`, fractional.
    pub fn world_to_cell(&self, grid: Grid, x: f64, y: f64) -> Cell {
        let cfg = self.config(grid);
        let (dx, dy) = (x - self.ego_x, y - self.ego_y);
        let (fx, fy) = (self.cos * dx - self.sin * dy, self.sin * dx + self.cos * dy);
        let ppm = cfg.pixels_per_meter as f64;
        Cell { row: -fy * ppm + cfg.sdc_y as f64, col: fx * ppm + cfg.sdc_x as f64 }
    }

    /// The world point of a (fractional) cell.
    pub fn cell_to_world(&self, grid: Grid, cell: Cell) -> (f64, f64) {
        let cfg = self.config(grid);
        let ppm = cfg.pixels_per_meter as f64;
        let (fx, fy) = ((cell.col - cfg.sdc_x as f64) / ppm, -(cell.row - cfg.sdc_y as f64) / ppm);
        (self.ego_x + self.cos * fx + self.sin * fy, self.ego_y - self.sin * fx + self.cos * fy)
    }

    /// A displacement in cells (`d_col`, `d_row`, as the model's backward flow gives it) as a
    /// world-frame displacement in metres.
    pub fn flow_to_world(&self, d_col: f64, d_row: f64) -> (f64, f64) {
        let ppm = self.output.pixels_per_meter as f64;
        let (fx, fy) = (d_col / ppm, -d_row / ppm);
        (self.cos * fx + self.sin * fy, -self.sin * fx + self.cos * fy)
    }

    /// Observed and occluded vehicle occupancy of `waypoint` (0..8, `waypoint + 1` seconds
    /// ahead) at world `points`, from batch item `item` of `outputs`: the probabilities
    /// (sigmoid of the logits) interpolated bilinearly between cell centres, 0 outside the
    /// grid (a point within one cell of the edge blends with that 0).
    pub fn occupancy_at(&self, outputs: &Outputs, item: usize, waypoint: usize, points: &[[f64; 2]]) -> Result<Occupancy> {
        self.occupancy_in(&outputs.logits.data, item, waypoint, points)
    }

    /// [`Georef::occupancy_at`] on logits held elsewhere: `logits` is `[B,256,256,32]`, row-major.
    pub fn occupancy_in(&self, logits: &[f32], item: usize, waypoint: usize, points: &[[f64; 2]]) -> Result<Occupancy> {
        let at = Sampler::new(logits, item, waypoint)?;
        let (mut observed, mut occluded) = (Vec::with_capacity(points.len()), Vec::with_capacity(points.len()));
        for p in points {
            let cell = self.world_to_cell(Grid::Output, p[0], p[1]);
            observed.push(at.bilinear(cell, 0, sigmoid));
            occluded.push(at.bilinear(cell, 1, sigmoid));
        }
        Ok(Occupancy { observed, occluded })
    }

    /// The backward flow of `waypoint` at world `points` as world-frame displacements in metres
    /// (where what occupies the point came from, one second earlier), interpolated bilinearly
    /// in the output grid, 0 outside it.
    pub fn flow_at(&self, outputs: &Outputs, item: usize, waypoint: usize, points: &[[f64; 2]]) -> Result<Vec<[f64; 2]>> {
        self.flow_in(&outputs.logits.data, item, waypoint, points)
    }

    /// [`Georef::flow_at`] on logits held elsewhere: `logits` is `[B,256,256,32]`, row-major.
    pub fn flow_in(&self, logits: &[f32], item: usize, waypoint: usize, points: &[[f64; 2]]) -> Result<Vec<[f64; 2]>> {
        let at = Sampler::new(logits, item, waypoint)?;
        Ok(points
            .iter()
            .map(|p| {
                let cell = self.world_to_cell(Grid::Output, p[0], p[1]);
                let (dc, dr) = (at.bilinear(cell, 2, |v| v), at.bilinear(cell, 3, |v| v));
                let (wx, wy) = self.flow_to_world(dc as f64, dr as f64);
                [wx, wy]
            })
            .collect())
    }
}

/// One waypoint of one batch item of the logits, read cell by cell.
struct Sampler<'a> {
    logits: &'a [f32],
    waypoint: usize,
}

impl<'a> Sampler<'a> {
    fn new(logits: &'a [f32], item: usize, waypoint: usize) -> Result<Sampler<'a>> {
        let n = dims::OUT * dims::OUT * dims::LOGITS;
        if logits.is_empty() || !logits.len().is_multiple_of(n) {
            return Err(Error::tensor("output.logits", format!("has {} values, not a multiple of 256 x 256 x 32", logits.len())));
        }
        let b = logits.len() / n;
        if item >= b {
            return Err(Error::Config(format!("batch item {item} out of range: the outputs hold {b}")));
        }
        if waypoint >= dims::WAYPOINTS {
            return Err(Error::Config(format!("waypoint {waypoint} out of range 0..{}", dims::WAYPOINTS)));
        }
        Ok(Sampler { logits: &logits[item * n..(item + 1) * n], waypoint })
    }

    /// Channel `c` of the waypoint (through `f`) at integer cell `(r, c)`, 0 outside the grid.
    fn value(&self, r: i64, col: i64, c: usize, f: impl Fn(f32) -> f32) -> f32 {
        let g = dims::OUT as i64;
        if r < 0 || col < 0 || r >= g || col >= g {
            return 0.0;
        }
        f(self.logits[(r * g + col) as usize * dims::LOGITS + 4 * self.waypoint + c])
    }

    fn bilinear(&self, cell: Cell, c: usize, f: impl Fn(f32) -> f32 + Copy) -> f32 {
        if !(cell.row.is_finite() && cell.col.is_finite()) {
            return 0.0;
        }
        let (r0, c0) = (cell.row.floor(), cell.col.floor());
        let (fr, fc) = (cell.row - r0, cell.col - c0);
        let (r0, c0) = (r0.clamp(-2.0, dims::OUT as f64 + 1.0) as i64, c0.clamp(-2.0, dims::OUT as f64 + 1.0) as i64);
        let v = |dr: i64, dc: i64| self.value(r0 + dr, c0 + dc, c, f) as f64;
        let top = v(0, 0) * (1.0 - fc) + v(0, 1) * fc;
        let bottom = v(1, 0) * (1.0 - fc) + v(1, 1) * fc;
        (top * (1.0 - fr) + bottom * fr) as f32
    }
}
