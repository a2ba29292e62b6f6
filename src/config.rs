//! Presets (MODEL.md section 2) and the fixed model dimensions ([`dims`]).
//!
//! A [`Preset`] is one of the two released configurations; [`resolve_preset`] decides which one
//! a run uses from an explicit choice, the weights file's metadata and the input grid.

use crate::error::{Error, Result};
use std::fmt;
use std::str::FromStr;

/// The two released configurations of STrajNet (MODEL.md section 2).
///
/// They differ in the input grid (256 or 512 cells a side) and in whether the FG-MSA block
/// (section 7) is part of the model; the output is `logits [B,256,256,32]` for both. Parsed from
/// and displayed as `paper` / `challenge`.
///
/// ```
/// use strajnet::Preset;
/// let p: Preset = "challenge".parse().unwrap();
/// assert_eq!((p.grid(), p.tokens(), p.fg_msa()), (512, 128, false));
/// assert_eq!(p.to_string(), "challenge");
/// assert!("large".parse::<Preset>().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Preset {
    /// Grid 256, FG-MSA on (modules.py `test_SwinT()`, `large_ogm=False`).
    Paper,
    /// Grid 512, no FG-MSA (the 2022 challenge entry, train.py / inference.py).
    Challenge,
}

impl Preset {
    /// Both presets, `paper` first.
    pub const ALL: [Preset; 2] = [Preset::Paper, Preset::Challenge];

    /// The preset's name, `"paper"` or `"challenge"`: what [`FromStr`] accepts, [`Display`]
    /// prints and the `strajnet.preset` weights metadata holds.
    ///
    /// [`Display`]: fmt::Display
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Challenge => "challenge",
        }
    }
    /// Occupancy / flow input grid side G in cells (`input.ogm` is `[B,G,G,11,2]`): 256 for
    /// `paper`, 512 for `challenge`.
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
    /// Token grid side of encoder stage 1, T = G/4 (64 or 128; MODEL.md section 6).
    pub fn tokens(self) -> usize {
        self.grid() / 4
    }
    /// The preset whose input grid is `g`, if any.
    ///
    /// ```
    /// use strajnet::Preset;
    /// assert_eq!(Preset::from_grid(256), Some(Preset::Paper));
    /// assert_eq!(Preset::from_grid(512), Some(Preset::Challenge));
    /// assert_eq!(Preset::from_grid(300), None);
    /// ```
    pub fn from_grid(g: usize) -> Option<Preset> {
        Preset::ALL.into_iter().find(|p| p.grid() == g)
    }
}

/// Fixed model constants shared by both presets (MODEL.md sections 2-12).
pub mod dims {
    /// Map raster side in cells (`input.map_image` is `[B,256,256,3]` for both presets).
    pub const MAP: usize = 256;
    /// Output grid side in cells (`logits [B,256,256,32]`; 3.2 cells per metre, 80 m a side).
    pub const OUT: usize = 256;
    /// History time steps in `ogm` and the actor tensors: t = 0..9 are the past frames at
    /// -1.0 s .. -0.1 s, t = 10 is the current frame (MODEL.md section 3).
    pub const STEPS: usize = 11;
    /// Future waypoints, k = 0..7 at (k + 1) seconds.
    pub const WAYPOINTS: usize = 8;
    /// Rows of `input.actors` (`[B,48,11,8]`): the observed agents, ego included.
    pub const ACTORS: usize = 48;
    /// Rows of `input.occl_actors` (`[B,16,11,8]`): agents outside the output area during the
    /// past that are approaching it.
    pub const OCCL_ACTORS: usize = 16;
    /// Observed and occluded actor rows together (64), the agents of the trajectory branch
    /// (MODEL.md section 9).
    pub const ALL_ACTORS: usize = ACTORS + OCCL_ACTORS;
    /// Actor features per step: `(x, y, vx, vy, yaw, is_vehicle, is_pedestrian, is_cyclist)`
    /// (MODEL.md section 3).
    pub const FEATURES: usize = 8;
    /// Swin window side w, in tokens (MODEL.md section 5).
    pub const WINDOW: usize = 8;
    /// Swin embedding width C: the channels of the patch embeddings and of encoder stage 1
    /// (MODEL.md sections 4-6).
    pub const EMBED: usize = 96;
    /// Logit channels: 4 per waypoint (channel `4k + c`, MODEL.md section 12).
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
/// `--preset` overrides the weights file; with neither, the input grid decides; with nothing
/// at all, `paper`.
///
/// Returns [`Error::Config`] when the effective preset's grid differs from `input_grid`, or when
/// no preset is chosen and `input_grid` is neither 256 nor 512.
///
/// ```
/// use strajnet::config::resolve_preset;
/// use strajnet::Preset;
/// // The input grid decides when nothing else does.
/// assert_eq!(resolve_preset(None, None, Some(512)).unwrap(), Preset::Challenge);
/// // An explicit choice overrides the weights file's metadata.
/// assert_eq!(resolve_preset(Some(Preset::Paper), Some(Preset::Challenge), Some(256)).unwrap(), Preset::Paper);
/// // A preset that does not fit the input is an error.
/// assert!(resolve_preset(None, Some(Preset::Challenge), Some(256)).is_err());
/// ```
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
