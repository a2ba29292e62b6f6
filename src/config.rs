//! Presets (MODEL.md section 2).

use crate::error::{Error, Result};
use std::fmt;
use std::str::FromStr;

/// The two released configurations of STrajNet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Preset {
    /// Grid 256, FG-MSA on (modules.py `test_SwinT()`, `large_ogm=False`).
    Paper,
    /// Grid 512, no FG-MSA (the 2022 challenge entry, train.py / inference.py).
    Challenge,
}

impl Preset {
    pub const ALL: [Preset; 2] = [Preset::Paper, Preset::Challenge];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Challenge => "challenge",
        }
    }
    /// Occupancy / flow input grid size G.
    pub fn grid(self) -> usize {
        match self {
            Preset::Paper => 256,
            Preset::Challenge => 512,
        }
    }
    /// Whether the FG-MSA block (section 7) is part of the model.
    pub fn fg_msa(self) -> bool {
        matches!(self, Preset::Paper)
    }
    /// Token grid of stage 1, T = G/4.
    pub fn tokens(self) -> usize {
        self.grid() / 4
    }
    /// The preset whose input grid is `g`, if any.
    pub fn from_grid(g: usize) -> Option<Preset> {
        Preset::ALL.into_iter().find(|p| p.grid() == g)
    }
}

/// Fixed model constants shared by both presets (MODEL.md sections 2-12).
pub mod dims {
    /// Map raster side (both presets).
    pub const MAP: usize = 256;
    /// Output grid side.
    pub const OUT: usize = 256;
    /// History time steps in `ogm` and the actor tensors.
    pub const STEPS: usize = 11;
    /// Future waypoints.
    pub const WAYPOINTS: usize = 8;
    /// Observed / occluded actor rows.
    pub const ACTORS: usize = 48;
    pub const OCCL_ACTORS: usize = 16;
    pub const ALL_ACTORS: usize = ACTORS + OCCL_ACTORS;
    /// Actor features per step.
    pub const FEATURES: usize = 8;
    /// Swin window side and embedding width.
    pub const WINDOW: usize = 8;
    pub const EMBED: usize = 96;
    /// Logit channels: 4 per waypoint.
    pub const LOGITS: usize = 4 * WAYPOINTS;
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "paper" => Ok(Preset::Paper),
            "challenge" => Ok(Preset::Challenge),
            other => Err(Error::Config(format!("unknown preset `{other}` (expected `paper` or `challenge`)"))),
        }
    }
}

/// Decide the preset from an explicit choice, the weights file's metadata and the input grid.
/// `--preset` overrides the weights file; with neither, the input grid decides; a conflict
/// between the effective preset and the input's grid is an error.
pub fn resolve_preset(explicit: Option<Preset>, from_weights: Option<Preset>, input_grid: Option<usize>) -> Result<Preset> {
    let chosen = explicit.or(from_weights);
    match (chosen, input_grid) {
        (Some(p), Some(g)) if p.grid() != g => Err(Error::Config(format!(
            "preset `{p}` needs a {0}x{0} input grid, but the input is {g}x{g}{1}",
            p.grid(),
            match Preset::from_grid(g) {
                Some(q) => format!(" (that is preset `{q}`)"),
                None => String::new(),
            }
        ))),
        (Some(p), _) => Ok(p),
        (None, Some(g)) => Preset::from_grid(g)
            .ok_or_else(|| Error::Config(format!("input grid {g}x{g} matches no preset (256: paper, 512: challenge)"))),
        (None, None) => Ok(Preset::Paper),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn resolve() {
        assert_eq!(resolve_preset(None, None, Some(512)).unwrap(), Preset::Challenge);
        assert_eq!(resolve_preset(Some(Preset::Paper), Some(Preset::Challenge), Some(256)).unwrap(), Preset::Paper);
        assert!(resolve_preset(None, Some(Preset::Challenge), Some(256)).is_err());
        assert!(resolve_preset(None, None, Some(300)).is_err());
    }
}
