//! STrajNet's model inputs, built by the rules of the authors' preprocessing
//! (`data_preprocessing.py`, `grid_utils.rotate_all_from_inputs`).
//!
//! - `ogm [G,G,11,2]`: past (10) and current occupancy of the input grid's config; channel 0
//!   vehicles, channel 1 `clip(pedestrians + cyclists)`.
//! - `vec_flow [G,G,2]`: vehicle backward flow at the current step (step 10 from step 0).
//! - `actors [48,11,8]`: agents with a box corner inside the 256 grid at some history step,
//!   ordered by the distance of their last valid position from the SDC.
//! - `occl_actors [16,11,8]`: agents whose current centre is in the widened window but no
//!   corner ever in the grid, that move towards the SDC, ordered by last distance.
//!
//! Actor rows are 11 steps of `[x, y, vx, vy, bbox_yaw, vehicle, pedestrian, cyclist]`: x, y in
//! the SDC frame (metres), velocities rotated into it, the yaw raw (world frame, as the authors
//! left it), zero at steps whose `valid` is not 1; the one-hot is on at every step.

use super::frame::{Frame, ObjectType, Tracks, CURRENT};
use super::grids::{AgentBoxes, AgentType, GridConfig, SdcFrame};
use super::trig::{tf_cos, tf_sin};
use crate::config::dims;

/// Occupancy input `[G, G, 11, 2]` (0/1 bytes).
pub fn ogm(boxes: &AgentBoxes, cfg: &GridConfig) -> Vec<u8> {
    boxes.history_occupancy(cfg)
}

/// Vehicle flow at the current step, `[G, G, 2]`.
pub fn vec_flow(boxes: &AgentBoxes, cfg: &GridConfig) -> Vec<f32> {
    boxes.flow(cfg, AgentType::Vehicle, &[CURRENT])
}

const H: usize = CURRENT + 1; // history steps
const F: usize = dims::FEATURES;

/// `[x, y, vx, vy, yaw]` of every agent's history steps, zero where the state is invalid.
fn actor_trajectories(h: &Tracks, sdc: &SdcFrame) -> Vec<[[f32; 5]; H]> {
    (0..h.agents())
        .map(|a| {
            let mut t = [[0f32; 5]; H];
            for (s, row) in t.iter_mut().enumerate() {
                let i = h.at(a, s);
                if h.valid[i] {
                    let (x, y) = sdc.to_frame(h.x[i], h.y[i]);
                    let (vx, vy) = sdc.rotate(h.vx[i], h.vy[i]);
                    *row = [x, y, vx, vy, h.heading[i]];
                }
            }
            t
        })
        .collect()
}

/// Whether some corner of agent `a`'s box lies in the grid at some history step. The authors'
/// `rotate_all_from_inputs` ignores validity here, so an invalid state takes part with the
/// values WOMD pads it with (-1 in every field), whatever the frame holds for it.
fn corner_in_grid(h: &Tracks, sdc: &SdcFrame, cfg: &GridConfig, a: usize) -> bool {
    (0..H).any(|s| {
        let i = h.at(a, s);
        let (x, y, heading, l, wd) =
            if h.valid[i] { (h.x[i], h.y[i], h.heading[i], h.length[i], h.width[i]) } else { (-1.0, -1.0, -1.0, -1.0, -1.0) };
        let (x, y) = sdc.to_frame(x, y);
        let yaw = heading + sdc.angle;
        let (c, sn) = (tf_cos(yaw), tf_sin(yaw));
        [(0.5f32, -0.5f32), (0.5, 0.5), (-0.5, -0.5), (-0.5, 0.5)].iter().any(|&(u, v)| {
            let px = c * l * u - sn * wd * v + x;
            let py = sn * l * u + c * wd * v + y;
            cfg.in_fov(cfg.cell(px, py))
        })
    })
}

/// Whether agent `a`'s current centre lies in the grid widened by 64 cells on every side (an
/// invalid current state counts at WOMD's padding, -1, -1).
fn centre_in_wide_window(h: &Tracks, sdc: &SdcFrame, cfg: &GridConfig, a: usize) -> bool {
    let i = h.at(a, CURRENT);
    let (x, y) = if h.valid[i] { sdc.to_frame(h.x[i], h.y[i]) } else { sdc.to_frame(-1.0, -1.0) };
    let (c, r) = cfg.cell(x, y);
    let m = 64;
    c >= -m && r >= -m && c < cfg.width as i32 + m && r < cfg.height as i32 + m
}

fn one_hot(kind: ObjectType) -> [f32; 3] {
    match kind.class() {
        Some(AgentType::Vehicle) => [1., 0., 0.],
        Some(AgentType::Pedestrian) => [0., 1., 0.],
        Some(AgentType::Cyclist) => [0., 0., 1.],
        None => [0., 0., 0.],
    }
}

fn norm(p: &[f32; 5]) -> f32 {
    (p[0] * p[0] + p[1] * p[1]).sqrt()
}

/// Indices of `d` sorted by value (ties in order of appearance).
fn argsort(d: &[f32]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..d.len()).collect();
    idx.sort_by(|&a, &b| d[a].total_cmp(&d[b]));
    idx
}

fn write_row(out: &mut [f32], row: usize, traj: &[[f32; 5]; H], kind: ObjectType) {
    let hot = one_hot(kind);
    for (s, st) in traj.iter().enumerate() {
        let o = &mut out[(row * H + s) * F..][..F];
        o[..5].copy_from_slice(st);
        o[5..].copy_from_slice(&hot);
    }
}

/// `(actors [48,11,8], occl_actors [16,11,8])`.
pub fn actors(frame: &Frame, sdc: &SdcFrame) -> (Vec<f32>, Vec<f32>) {
    // Actor selection always uses the 256 config (the authors pass `self.config` here).
    let cfg = GridConfig::DEFAULT;
    let h = &frame.agents.history;
    let kind = &frame.agents.kind;
    let traj = actor_trajectories(h, sdc);
    let has_valid = |a: usize| (0..H).any(|s| h.valid[h.at(a, s)]);
    let last_valid = |a: usize| (0..H).rev().find(|&s| h.valid[h.at(a, s)]);
    let first_valid = |a: usize| (0..H).find(|&s| h.valid[h.at(a, s)]);

    let selected: Vec<usize> = (0..h.agents()).filter(|&a| corner_in_grid(h, sdc, &cfg, a)).collect();
    // Distances of the selected agents that have a valid history step. As in the reference,
    // the sorted positions index `selected` itself, so an agent without any valid step would
    // shift the others (it cannot happen with WOMD's padding).
    let dist: Vec<f32> =
        selected.iter().filter(|&&a| has_valid(a)).map(|&a| norm(&traj[a][last_valid(a).unwrap_or(0)])).collect();
    let mut out = vec![0f32; dims::ACTORS * H * F];
    for (row, &d) in argsort(&dist).iter().take(dims::ACTORS).enumerate() {
        let a = selected[d];
        write_row(&mut out, row, &traj[a], kind[a]);
    }

    let candidates = (0..h.agents()).filter(|&a| centre_in_wide_window(h, sdc, &cfg, a) && !selected.contains(&a));
    let mut occl: Vec<(usize, f32)> = Vec::new();
    for a in candidates {
        let (Some(b), Some(e)) = (first_valid(a), last_valid(a)) else { continue };
        let (begin, last) = (norm(&traj[a][b]), norm(&traj[a][e]));
        if begin <= last {
            continue;
        }
        occl.push((a, last));
    }
    let d: Vec<f32> = occl.iter().map(|o| o.1).collect();
    let mut out_occl = vec![0f32; dims::OCCL_ACTORS * H * F];
    for (row, &k) in argsort(&d).iter().take(dims::OCCL_ACTORS).enumerate() {
        let a = occl[k].0;
        write_row(&mut out_occl, row, &traj[a], kind[a]);
    }
    (out, out_occl)
}
