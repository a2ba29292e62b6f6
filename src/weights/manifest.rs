//! The weight schema: every trainable tensor of both presets (`weights/weights.tsv`, embedded).

use crate::config::Preset;
use std::sync::OnceLock;

/// The table as shipped in the repository (header `name shape keras_name presets`).
pub const WEIGHTS_TSV: &str = include_str!("../../weights/weights.tsv");

/// One row of `weights.tsv`.
#[derive(Clone, Debug)]
pub struct WeightSpec {
    /// 0-based data row in the file (both presets' rows counted).
    pub row: usize,
    /// Engine name, e.g. `encoder.stage2.block1.attn.qkv.weight`.
    pub name: String,
    /// Keras layout shape (MODEL.md section 14: Dense `[in,out]`, Conv2D `[kh,kw,in,out]`, ...),
    /// the `shape` column with its `x`-joined dimensions split.
    pub shape: Vec<usize>,
    /// TF object-based checkpoint key, without `/.ATTRIBUTES/VARIABLE_VALUE`.
    pub keras_name: String,
    /// Whether the `presets` column lists `paper`.
    pub paper: bool,
    /// Whether the `presets` column lists `challenge` (false only for the 16 `fgmsa.*` rows).
    pub challenge: bool,
}

impl WeightSpec {
    /// The number of elements (the product of the shape).
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
    /// Whether the preset uses this tensor.
    pub fn in_preset(&self, p: Preset) -> bool {
        match p {
            Preset::Paper => self.paper,
            Preset::Challenge => self.challenge,
        }
    }
    /// The model part this tensor belongs to, for `strajnet info`: one of [`PARTS`], from the
    /// first component of the engine name (`"other"` for an unknown one).
    pub fn part(&self) -> &'static str {
        let head = self.name.split('.').next().unwrap_or("");
        match head {
            "encoder" => "encoder",
            "fgmsa" => "FG-MSA",
            "traj" => "trajectory branch",
            "cross" => "cross-attention",
            "decoder" => "decoder",
            _ => "other",
        }
    }
}

/// Model parts in data-flow order (the keys of [`WeightSpec::part`]).
pub const PARTS: [&str; 5] = ["encoder", "FG-MSA", "trajectory branch", "cross-attention", "decoder"];

/// All rows of the table (both presets), in file order, parsed once.
pub fn all() -> &'static [WeightSpec] {
    static TABLE: OnceLock<Vec<WeightSpec>> = OnceLock::new();
    TABLE.get_or_init(|| {
        WEIGHTS_TSV
            .lines()
            .skip(1)
            .filter(|l| !l.trim().is_empty())
            .enumerate()
            .map(|(row, line)| {
                let cols: Vec<&str> = line.split('\t').collect();
                assert_eq!(cols.len(), 4, "weights.tsv row {row}: expected 4 columns");
                WeightSpec {
                    row,
                    name: cols[0].to_string(),
                    shape: cols[1].split('x').map(|d| d.parse().expect("weights.tsv: bad shape")).collect(),
                    keras_name: cols[2].to_string(),
                    paper: cols[3].split(',').any(|p| p == "paper"),
                    challenge: cols[3].split(',').any(|p| p == "challenge"),
                }
            })
            .collect()
    })
}

/// The rows of one preset, in data-flow order (299 for `paper`, 283 for `challenge`).
pub fn for_preset(p: Preset) -> impl Iterator<Item = &'static WeightSpec> {
    all().iter().filter(move |w| w.in_preset(p))
}

/// The row with engine name `name`, if any (of either preset).
///
/// ```
/// use strajnet::weights::manifest;
/// let spec = manifest::find("fgmsa.rpe_table").unwrap();
/// assert_eq!(spec.shape, vec![31, 31, 8]);
/// assert!(spec.paper && !spec.challenge);
/// assert_eq!(spec.part(), "FG-MSA");
/// assert!(manifest::find("no.such.weight").is_none());
/// ```
pub fn find(name: &str) -> Option<&'static WeightSpec> {
    all().iter().find(|w| w.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn counts_match_model_md() {
        let count = |p| for_preset(p).count();
        let params = |p| for_preset(p).map(|w| w.numel()).sum::<usize>();
        assert_eq!(count(Preset::Paper), 299);
        assert_eq!(count(Preset::Challenge), 283);
        assert_eq!(params(Preset::Paper), 13_277_788);
        assert_eq!(params(Preset::Challenge), 12_510_452);
        let fg: usize = all().iter().filter(|w| w.name.starts_with("fgmsa.")).map(|w| w.numel()).sum();
        assert_eq!(fg, 767_336);
    }
}
