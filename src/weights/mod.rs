//! Weights: the schema ([`manifest`]), loading and validation, deterministic init ([`detinit`]),
//! TensorFlow checkpoint import ([`tf_import`]) and the weights prepared for the ops, which both
//! backends read (`prepared`).

pub mod detinit;
pub mod manifest;
mod prepared;
#[cfg(feature = "tf-import")]
pub mod tf_import;

use crate::config::Preset;
use crate::error::{Error, Result, WeightProblems};
use crate::tensors::{Array, DType, TensorFile, TensorWriter};
use std::collections::BTreeMap;
use std::path::Path;

pub(crate) use prepared::PreparedWeights;

/// The metadata key that records a weights file's preset (`paper` or `challenge`).
pub const PRESET_KEY: &str = "strajnet.preset";

/// A validated set of weights for one preset, all upcast to f32, keyed by engine name.
///
/// ```
/// use strajnet::{Preset, Weights};
/// let w = Weights::deterministic(Preset::Challenge, 1);
/// assert_eq!(w.tensors.len(), 283);
/// assert_eq!(w.parameter_count(), 12_510_452);
/// assert_eq!(w.get("decoder.skip0.weight").shape, vec![8, 1, 1, 192, 192]);
/// assert!(!w.tensors.contains_key("fgmsa.rpe_table")); // FG-MSA is paper only
/// ```
#[derive(Clone, Debug)]
pub struct Weights {
    /// The preset the tensors were validated against.
    pub preset: Preset,
    /// Every tensor of the preset (the rows of `weights.tsv` that list it), by engine name, with
    /// the Keras layout shape of its [`manifest::WeightSpec`].
    pub tensors: BTreeMap<String, Array>,
    /// Tensors present in the source but not used by the preset (reported as a warning).
    pub unused: Vec<String>,
    /// Where the weights came from, for messages (`deterministic seed 1`, a path, ...).
    pub origin: String,
}

/// What a weights file holds relative to one preset (for `strajnet info` and validation).
#[derive(Clone, Debug)]
pub struct Fit {
    /// The preset the file was checked against.
    pub preset: Preset,
    /// Missing tensors, wrong shapes, unsupported dtypes: one line each.
    pub problems: Vec<String>,
    /// Names of the file's tensors the preset does not use (unknown names, or weights of the
    /// other preset), in name order.
    pub unused: Vec<String>,
}

impl Fit {
    /// Whether the file can be loaded as the preset (no problem found; unused tensors are
    /// allowed).
    pub fn fits(&self) -> bool {
        self.problems.is_empty()
    }
}

const WEIGHT_DTYPES: [DType; 3] = [DType::F32, DType::F16, DType::BF16];

/// Check every tensor the preset needs (present, dtype F32 / F16 / BF16, shape as in
/// `weights.tsv`); collect all problems at once. Values are not read (see
/// [`Weights::from_file`] for the finiteness check).
pub fn check_fit(file: &TensorFile, preset: Preset) -> Fit {
    let mut problems = Vec::new();
    for spec in manifest::for_preset(preset) {
        match file.tensors.get(&spec.name) {
            None => problems.push(format!("`{}`: missing (expected shape {:?})", spec.name, spec.shape)),
            Some(t) => {
                if !WEIGHT_DTYPES.contains(&t.dtype) {
                    problems.push(format!("`{}`: dtype {:?} is not supported (expected F32, F16 or BF16)", spec.name, t.dtype));
                }
                if t.shape != spec.shape {
                    problems.push(format!("`{}`: shape {:?}, expected {:?}", spec.name, t.shape, spec.shape));
                }
            }
        }
    }
    let unused = file.tensors.keys().filter(|n| manifest::find(n).is_none_or(|s| !s.in_preset(preset))).cloned().collect();
    Fit { preset, problems, unused }
}

/// The preset named in a file's [`PRESET_KEY`] metadata, if any; [`Error::Format`] when the
/// value is not `paper` or `challenge`.
pub fn preset_of(file: &TensorFile) -> Result<Option<Preset>> {
    file.meta(PRESET_KEY)
        .map(|s| s.parse().map_err(|e| Error::format(&file.origin, format!("metadata `{PRESET_KEY}`: {e}"))))
        .transpose()
}

/// Whether `path` names a TensorFlow checkpoint (a `.index` file or a prefix with one).
fn is_checkpoint(path: &Path) -> bool {
    #[cfg(feature = "tf-import")]
    return tf_import::is_checkpoint(path);
    #[cfg(not(feature = "tf-import"))]
    return path.to_string_lossy().ends_with(".index");
}

impl Weights {
    /// The deterministic weights of MODEL.md section 13 for `preset` and `seed` (the weights of
    /// the golden cases; see [`detinit`]).
    pub fn deterministic(preset: Preset, seed: u64) -> Weights {
        let tensors = manifest::for_preset(preset)
            .map(|s| (s.name.clone(), Array::new(&s.shape, detinit::tensor(&s.name, &s.shape, seed))))
            .collect();
        Weights { preset, tensors, unused: vec![], origin: format!("deterministic weights, seed {seed}") }
    }

    /// Validate `file` against `preset` (or the preset in its metadata) and upcast to f32.
    ///
    /// Returns [`Error::Config`] when no preset is given and the metadata names none,
    /// [`Error::Format`] when the metadata names an unknown one, [`Error::Weights`] with every
    /// problem of [`check_fit`] at once, and [`Error::Weight`] for a tensor holding a non-finite
    /// value.
    pub fn from_file(file: &TensorFile, preset: Option<Preset>) -> Result<Weights> {
        let preset = match preset {
            Some(p) => p,
            None => preset_of(file)?.ok_or_else(|| {
                Error::Config(format!(
                    "{}: the weights carry no `{PRESET_KEY}` metadata; pass --preset paper|challenge",
                    file.origin
                ))
            })?,
        };
        let fit = check_fit(file, preset);
        if !fit.fits() {
            return Err(Error::Weights(WeightProblems {
                origin: file.origin.clone(),
                preset: preset.name().into(),
                problems: fit.problems,
            }));
        }
        let mut tensors = BTreeMap::new();
        for spec in manifest::for_preset(preset) {
            let a = file.f32_of(&spec.name, &WEIGHT_DTYPES).map_err(Error::into_weight)?;
            crate::tensors::check_finite(&spec.name, &a).map_err(Error::into_weight)?;
            tensors.insert(spec.name.clone(), a);
        }
        Ok(Weights { preset, tensors, unused: fit.unused, origin: file.origin.clone() })
    }

    /// Load a safetensors file (plain or .gz) or a TensorFlow checkpoint (prefix or `.index`).
    ///
    /// A checkpoint's preset, unless given, is detected from its keys; a safetensors file's
    /// comes from its metadata. Errors: those of [`TensorFile::open`] and
    /// [`from_file`](Self::from_file); for a checkpoint, those of the import
    /// (`tf_import::load_checkpoint`: an unreadable or malformed index, or every problem with its
    /// tensors in one [`Error::Weights`]), or [`Error::Config`] in a build without the
    /// `tf-import` feature.
    pub fn load(path: &Path, preset: Option<Preset>) -> Result<Weights> {
        if is_checkpoint(path) {
            #[cfg(feature = "tf-import")]
            {
                let (detected, file) = tf_import::load_checkpoint(path, preset)?;
                return Weights::from_file(&file, Some(preset.unwrap_or(detected)));
            }
            #[cfg(not(feature = "tf-import"))]
            return Err(Error::Config(format!(
                "{}: a TensorFlow checkpoint, and this build has no checkpoint reader (cargo feature `tf-import`)",
                path.display()
            )));
        }
        let file = TensorFile::open(path)?;
        Weights::from_file(&file, preset)
    }

    /// The preset a file would load as without `--preset`, if it says: the metadata of a
    /// safetensors file (which is read whole); always `None` for a TensorFlow checkpoint.
    pub fn peek_preset(path: &Path) -> Result<Option<Preset>> {
        if is_checkpoint(path) {
            return Ok(None);
        }
        preset_of(&TensorFile::open(path)?)
    }

    /// The weights a command or binding asks for, with the preset rules of `strajnet run`: a
    /// file (safetensors or TF checkpoint) under `preset`, else the preset in its metadata,
    /// else the one the input grid implies; without a file the deterministic weights of `seed`
    /// for `preset` (or the input grid's, or paper). A preset that does not fit the input grid
    /// is an [`Error::Config`]. The CLI, the Python package and the C interface all load
    /// weights through this one function.
    pub fn resolve(path: Option<&Path>, preset: Option<Preset>, seed: u64, input_grid: Option<usize>) -> Result<Weights> {
        use crate::config::resolve_preset;
        let Some(p) = path else {
            return Ok(Weights::deterministic(resolve_preset(preset, None, input_grid)?, seed));
        };
        let chosen = match preset.or(Weights::peek_preset(p)?) {
            Some(x) => Some(resolve_preset(Some(x), None, input_grid)?),
            None => input_grid.map(|g| resolve_preset(None, None, Some(g))).transpose()?,
        };
        let w = Weights::load(p, chosen)?;
        resolve_preset(Some(w.preset), None, input_grid)?;
        Ok(w)
    }

    /// The warning about tensors of the source that the preset does not use (the first eight
    /// named), or `None` when every tensor is used.
    pub fn unused_warning(&self) -> Option<String> {
        if self.unused.is_empty() {
            return None;
        }
        let names = self.unused.iter().take(8).cloned().collect::<Vec<_>>().join(", ");
        let more = if self.unused.len() > 8 { ", ..." } else { "" };
        Some(format!(
            "{} tensor(s) in {} are not used by preset `{}`: {names}{more}",
            self.unused.len(),
            self.origin,
            self.preset
        ))
    }

    /// The tensor with engine name `name`.
    ///
    /// # Panics
    /// If `name` is not a weight of this preset.
    pub fn get(&self, name: &str) -> &Array {
        self.tensors.get(name).unwrap_or_else(|| panic!("weight `{name}` is not part of preset {}", self.preset))
    }

    /// Write as safetensors (F32) with the preset in the [`PRESET_KEY`] metadata, plus the
    /// `extra_meta` pairs; a path ending in `.gz` is gzip-compressed (see
    /// [`TensorWriter::write`], whose errors it returns).
    pub fn write(&self, path: impl AsRef<Path>, extra_meta: &[(&str, String)]) -> Result<()> {
        let mut w = TensorWriter::new();
        w.meta(PRESET_KEY, self.preset.name());
        for (k, v) in extra_meta {
            w.meta(k, v.clone());
        }
        for (name, a) in &self.tensors {
            w.array(name, a);
        }
        w.write(path)
    }

    /// The number of parameters: elements summed over every tensor.
    pub fn parameter_count(&self) -> usize {
        self.tensors.values().map(|a| a.len()).sum()
    }
}
