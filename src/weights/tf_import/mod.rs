//! TensorFlow object-based checkpoint (TensorBundle) import.
//!
//! The authors' `train.py` saves `model.save_weights('model_<epoch>.tf')`: a [`bundle`] whose
//! index is a LevelDB [`table`] of [`proto`] entries. Every trainable tensor is stored under
//! `<keras_name>/.ATTRIBUTES/VARIABLE_VALUE`, with `keras_name` the third column of
//! `weights.tsv`, so the schema maps checkpoint keys onto engine names. An import:
//!
//! 1. opens the index and classifies every key (weight, Swin constant, ignorable, unknown);
//! 2. detects the preset (FG-MSA tensors exist only in `paper`) unless one is given;
//! 3. checks what the index says — every weight of the preset present, dtype, shape, every
//!    needed data shard present and long enough — collecting all problems;
//! 4. reads the tensors one at a time (seeking in the shards), checking each CRC32C and the
//!    stored Swin [`constants`] against MODEL.md section 5, handing each weight to a sink
//!    (a streaming safetensors writer for `import-tf`, memory for `run --weights`).
//!
//! Every problem names its key; all are reported together as one [`Error::Weights`].

pub mod bundle;
pub mod constants;
pub mod proto;
pub mod stream_out;
pub mod table;

use crate::config::Preset;
use crate::error::{Error, Result, WeightProblems};
use crate::tensors::{DType, RawTensor, TensorFile};
use crate::weights::manifest::{self, WeightSpec};
use crate::weights::PRESET_KEY;
use bundle::{Bundle, OBJECT_GRAPH_KEY};
use proto::DataType;
use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The suffix TF's object-based saver appends to a variable's object path.
pub const VARIABLE_SUFFIX: &str = "/.ATTRIBUTES/VARIABLE_VALUE";

/// What one checkpoint key is to us.
#[derive(Clone, Debug)]
enum Role {
    Weight(&'static WeightSpec),
    /// `.../attn/relative_position_index` of the Swin block of engine stage `stage`.
    RelativeIndex {
        stage: String,
    },
    /// `.../attn_mask` of the shifted Swin block of engine stage `stage`.
    ShiftMask {
        stage: String,
    },
    /// The object graph, optimizer state: not part of a model's weights.
    Ignored,
    /// Anything else (reported as a warning: the missing-weight checks catch real mismatches).
    Unknown,
}

fn by_keras_name() -> &'static HashMap<&'static str, &'static WeightSpec> {
    static MAP: OnceLock<HashMap<&'static str, &'static WeightSpec>> = OnceLock::new();
    MAP.get_or_init(|| manifest::all().iter().map(|s| (s.keras_name.as_str(), s)).collect())
}

/// The engine stage (`encoder.stage2`) of the Swin block at keras path `block`
/// (`encoder/basic_layers/1/blocks/0`), found through that block's `rpe_table` row.
fn stage_of_block(block: &str) -> Option<String> {
    let attn = format!("{block}/attn/");
    manifest::all()
        .iter()
        .find(|s| s.keras_name.starts_with(&attn) && s.name.ends_with(".attn.rpe_table"))
        .map(|s| s.name.split('.').take(2).collect::<Vec<_>>().join("."))
}

fn role(key: &str) -> Role {
    if key == OBJECT_GRAPH_KEY
        || key.contains("/.OPTIMIZER_SLOT/")
        || key.starts_with("optimizer/")
        || key.starts_with("save_counter/")
    {
        return Role::Ignored;
    }
    let Some(path) = key.strip_suffix(VARIABLE_SUFFIX) else { return Role::Unknown };
    if let Some(spec) = by_keras_name().get(path) {
        return Role::Weight(spec);
    }
    if let Some(block) = path.strip_suffix("/attn/relative_position_index") {
        if let Some(stage) = stage_of_block(block) {
            return Role::RelativeIndex { stage };
        }
    }
    if let Some(block) = path.strip_suffix("/attn_mask") {
        if let Some(stage) = stage_of_block(block) {
            return Role::ShiftMask { stage };
        }
    }
    Role::Unknown
}

/// The checkpoint key of a weight.
pub fn checkpoint_key(spec: &WeightSpec) -> String {
    format!("{}{VARIABLE_SUFFIX}", spec.keras_name)
}

fn weight_dtype(d: DataType) -> Option<DType> {
    match d {
        DataType::Float => Some(DType::F32),
        DataType::Half => Some(DType::F16),
        DataType::Bfloat16 => Some(DType::BF16),
        _ => None,
    }
}

/// One weight the import will read.
#[derive(Clone, Debug)]
pub struct Planned {
    /// Its row of `weights.tsv` (engine name, shape).
    pub spec: &'static WeightSpec,
    /// Its checkpoint key, [`checkpoint_key`] of `spec`.
    pub key: String,
    /// The safetensors dtype of the stored bytes (F32, F16 or BF16 for `DT_FLOAT`, `DT_HALF`,
    /// `DT_BFLOAT16`); the bytes are passed on unconverted.
    pub dtype: DType,
}

/// One stored constant the import will check.
#[derive(Clone, Debug)]
struct Constant {
    key: String,
    role: Role,
}

/// An opened checkpoint with its import plan and the problems found in its index.
pub struct Checkpoint {
    bundle: Bundle,
    /// The preset the import is planned for (given, or detected from the keys: `paper` when any
    /// paper-only `fgmsa.*` weight is present, else `challenge`).
    pub preset: Preset,
    /// Whether the preset was detected from the keys (not given).
    pub detected: bool,
    /// The preset's weights, sorted by engine name.
    pub weights: Vec<Planned>,
    constants: Vec<Constant>,
    /// Keys skipped on purpose (object graph, optimizer state).
    pub ignored: Vec<String>,
    /// Keys that are none of the above (a warning, not an error).
    pub unknown: Vec<String>,
    problems: Vec<String>,
    bad_shards: BTreeSet<usize>,
}

impl Checkpoint {
    /// Open a checkpoint (its prefix, `.index` file or a data shard) and plan the import for
    /// `preset` (detected from the keys when `None`). Problems with individual keys are kept
    /// for [`read_all`](Self::read_all) so they are all reported together; only an unreadable
    /// index fails here.
    pub fn open(path: &Path, preset: Option<Preset>) -> Result<Checkpoint> {
        let bundle = Bundle::open(path)?;
        let roles: Vec<(String, Role)> = bundle.entries.keys().map(|k| (k.clone(), role(k))).collect();

        let holds_paper_only = roles.iter().any(|(_, r)| matches!(r, Role::Weight(s) if !s.challenge));
        let detected_preset = if holds_paper_only { Preset::Paper } else { Preset::Challenge };
        let chosen = preset.unwrap_or(detected_preset);

        let mut problems = Vec::new();
        let mut constants = Vec::new();
        let mut ignored = Vec::new();
        let mut unknown = Vec::new();
        let mut present: HashMap<&str, &str> = HashMap::new();
        for (key, r) in &roles {
            match r {
                Role::Weight(spec) => {
                    if spec.in_preset(chosen) {
                        present.insert(spec.name.as_str(), key.as_str());
                    } else {
                        problems.push(format!(
                            "`{key}` (engine `{}`): a weight of another preset, not of `{chosen}` (the checkpoint was saved from another configuration{})",
                            spec.name,
                            if preset.is_some() { format!("; its keys say `{detected_preset}`") } else { String::new() }
                        ));
                    }
                }
                Role::RelativeIndex { .. } | Role::ShiftMask { .. } => {
                    constants.push(Constant { key: key.clone(), role: r.clone() })
                }
                Role::Ignored => ignored.push(key.clone()),
                Role::Unknown => unknown.push(key.clone()),
            }
        }

        let mut weights = Vec::new();
        for spec in manifest::for_preset(chosen) {
            let key = checkpoint_key(spec);
            let Some(found) = present.get(spec.name.as_str()) else {
                problems.push(format!(
                    "`{key}` (engine `{}`): missing from the checkpoint (expected shape {:?})",
                    spec.name, spec.shape
                ));
                continue;
            };
            let e = &bundle.entries[*found];
            let dtype = weight_dtype(e.dtype);
            if dtype.is_none() {
                problems.push(format!(
                    "`{key}` (engine `{}`): dtype {}, expected DT_FLOAT (or DT_HALF / DT_BFLOAT16)",
                    spec.name,
                    e.dtype.name()
                ));
            }
            if e.shape != spec.shape {
                problems.push(format!("`{key}` (engine `{}`): shape {:?}, expected {:?}", spec.name, e.shape, spec.shape));
            }
            if let Some(dtype) = dtype.filter(|_| e.shape == spec.shape) {
                weights.push(Planned { spec, key, dtype });
            }
        }
        weights.sort_by(|a, b| a.spec.name.cmp(&b.spec.name));

        let mut bad_shards = BTreeSet::new();
        let needed: Vec<&str> = weights.iter().map(|w| w.key.as_str()).chain(constants.iter().map(|c| c.key.as_str())).collect();
        for (shard, p) in bundle.check_shards(needed) {
            bad_shards.insert(shard);
            problems.push(p);
        }

        Ok(Checkpoint {
            bundle,
            preset: chosen,
            detected: preset.is_none(),
            weights,
            constants,
            ignored,
            unknown,
            problems,
            bad_shards,
        })
    }

    /// The checkpoint's `PREFIX.index` file.
    pub fn index_path(&self) -> PathBuf {
        bundle::index_path(&self.bundle.prefix)
    }

    /// Total bytes of the weights to read (as stored, so 2 per element for F16 / BF16).
    pub fn weight_bytes(&self) -> u64 {
        self.weights.iter().map(|w| self.bundle.entries[&w.key].size).sum()
    }

    /// Number of tensors [`read_all`](Self::read_all) reads (weights and constants).
    pub fn tensors_to_read(&self) -> usize {
        self.weights.len() + self.constants.len()
    }

    /// Read every planned weight and stored constant, one at a time, checking CRC32Cs and the
    /// constants. Weights go to `sink` while no problem has been found (after the first, the
    /// pass continues to find the rest but stops feeding the sink). `progress(done, total)`
    /// is called after each tensor. Returns every problem at once.
    pub fn read_all(
        &mut self,
        sink: &mut dyn FnMut(&Planned, Vec<u8>) -> Result<()>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<()> {
        let total = self.tensors_to_read();
        let mut problems = std::mem::take(&mut self.problems);
        let mut done = 0;
        for c in self.constants.clone() {
            if !self.bad_shards.contains(&self.bundle.entries[&c.key].shard) {
                if let Err(p) = self.check_constant(&c) {
                    problems.push(p);
                }
            }
            done += 1;
            progress(done, total);
        }
        for w in self.weights.clone() {
            if !self.bad_shards.contains(&self.bundle.entries[&w.key].shard) {
                match self.bundle.read(&w.key) {
                    Ok(bytes) if problems.is_empty() => sink(&w, bytes)?,
                    Ok(_) => {}
                    Err(Error::Tensor { name, problem }) => {
                        problems.push(format!("`{name}` (engine `{}`): {problem}", w.spec.name))
                    }
                    Err(e) => problems.push(format!("`{}` (engine `{}`): {e}", w.key, w.spec.name)),
                }
            }
            done += 1;
            progress(done, total);
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(Error::Weights(WeightProblems {
                origin: self.index_path().display().to_string(),
                preset: self.preset.name().into(),
                problems,
            }))
        }
    }

    /// Compare one stored Swin constant with MODEL.md section 5; `Err` is the problem line.
    fn check_constant(&mut self, c: &Constant) -> std::result::Result<(), String> {
        let e = self.bundle.entries[&c.key].clone();
        let bytes = self.bundle.read(&c.key).map_err(|err| err.to_string())?;
        let other = "the checkpoint was trained with another configuration";
        match &c.role {
            Role::RelativeIndex { stage } => {
                let values: Vec<i64> = match e.dtype {
                    DataType::Int64 => bytes.chunks_exact(8).map(|b| i64::from_le_bytes(b.try_into().unwrap())).collect(),
                    DataType::Int32 => bytes.chunks_exact(4).map(|b| i32::from_le_bytes(b.try_into().unwrap()) as i64).collect(),
                    d => return Err(format!("`{}`: dtype {}, expected an integer relative position index", c.key, d.name())),
                };
                let expected = constants::relative_position_index();
                if values.len() != expected.len() {
                    return Err(format!(
                        "`{}` ({stage}): relative position index of shape {:?}, expected [64, 64] (8x8 windows): {other}",
                        c.key, e.shape
                    ));
                }
                if let Some(i) = (0..values.len()).find(|&i| values[i] != expected[i]) {
                    return Err(format!(
                        "`{}` ({stage}): relative position index differs from MODEL.md section 5 at ({}, {}): stored {}, expected {}: {other}",
                        c.key,
                        i / 64,
                        i % 64,
                        values[i],
                        expected[i]
                    ));
                }
                Ok(())
            }
            Role::ShiftMask { stage } => {
                // The authors build the mask with numpy, so TF stores it as DT_DOUBLE.
                let stored: Vec<f64> = match e.dtype {
                    DataType::Double => bytes.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap())).collect(),
                    DataType::Float => bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap()) as f64).collect(),
                    d => return Err(format!("`{}`: dtype {}, expected a floating attention mask", c.key, d.name())),
                };
                let want_side = constants::stage_side(stage, self.preset).unwrap_or(0);
                let windows = stored.len() / (64 * 64);
                let side = (windows as f64).sqrt().round() as usize * 8;
                if (side / 8) * (side / 8) * 4096 != stored.len() || side != want_side {
                    return Err(format!(
                        "`{}` ({stage}): attention mask of shape {:?} is not for a {want_side}x{want_side} map as preset `{}` needs: {other}",
                        c.key, e.shape, self.preset
                    ));
                }
                let expected = constants::shift_mask(side);
                if let Some((i, (s, x))) = stored.iter().zip(expected.iter()).enumerate().find(|(_, (s, x))| **s != **x as f64) {
                    let per = 64 * 64;
                    return Err(format!(
                        "`{}` ({stage}): shift mask differs from MODEL.md section 5 in window {}, tokens ({}, {}): stored {s}, expected {x}: {other}",
                        c.key,
                        i / per,
                        i % per / 64,
                        i % 64
                    ));
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}

/// Read a checkpoint given its prefix (`model_10.tf`) or its `.index` file, map its keys onto
/// engine names through `weights.tsv`, and return the weights (engine names, F32) with the
/// detected preset. Used by `strajnet import-tf` and by `strajnet run --weights PREFIX.index`.
///
/// The returned file's tensors keep the checkpoint's float dtype (F32, F16 or BF16) and its
/// metadata holds the preset under [`PRESET_KEY`]; the origin is the `.index` path. Errors:
/// those of [`Checkpoint::open`] (an unreadable or malformed index) and of
/// [`Checkpoint::read_all`] (every other problem, in one [`Error::Weights`]).
pub fn load_checkpoint(prefix: &Path, preset: Option<Preset>) -> Result<(Preset, TensorFile)> {
    let mut ck = Checkpoint::open(prefix, preset)?;
    let mut file = TensorFile { origin: ck.index_path().display().to_string(), ..Default::default() };
    file.metadata.insert(PRESET_KEY.into(), ck.preset.name().into());
    let mut sink = |w: &Planned, bytes: Vec<u8>| {
        file.tensors.insert(w.spec.name.clone(), RawTensor { dtype: w.dtype, shape: w.spec.shape.clone(), bytes });
        Ok(())
    };
    ck.read_all(&mut sink, &mut |_, _| {})?;
    Ok((ck.preset, file))
}

/// Whether `path` names a TF checkpoint (an `.index` file, a prefix with one beside it, or
/// one of its data shards `PREFIX.data-NNNNN-of-MMMMM`).
pub fn is_checkpoint(path: &Path) -> bool {
    let s = path.to_string_lossy();
    let prefix = bundle::prefix_of(path);
    s.ends_with(".index") || bundle::index_path(&prefix).exists()
}

/// What [`import`] did.
#[derive(Clone, Debug)]
pub struct ImportSummary {
    /// The preset written to the file's metadata.
    pub preset: Preset,
    /// Whether the preset was detected from the keys (not given).
    pub detected: bool,
    /// Weight tensors written.
    pub tensors: usize,
    /// Their elements, summed.
    pub parameters: usize,
    /// Stored Swin constants checked against MODEL.md section 5 ([`constants`]).
    pub constants_checked: usize,
    /// Keys skipped on purpose (object graph, optimizer state, save counter).
    pub ignored: Vec<String>,
    /// Keys that are neither weights, constants nor ignorable (a warning, not an error).
    pub unknown: Vec<String>,
    /// The safetensors file written.
    pub output: PathBuf,
}

/// Convert a checkpoint to a safetensors weights file (engine names, the checkpoint's float
/// dtype, the preset in the `strajnet.preset` metadata), streaming one tensor at a time. On
/// any problem nothing is left at `out`.
///
/// `prefix` may also be the `.index` file or a data shard; `out` ending in `.gz` is
/// gzip-compressed. `progress(done, total)` is called after each tensor read. Errors: those of
/// [`Checkpoint::open`] and [`Checkpoint::read_all`], and [`Error::Io`] when `out` cannot be
/// written.
pub fn import(
    prefix: &Path,
    preset: Option<Preset>,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ImportSummary> {
    let mut ck = Checkpoint::open(prefix, preset)?;
    let header: Vec<(String, DType, Vec<usize>)> =
        ck.weights.iter().map(|w| (w.spec.name.clone(), w.dtype, w.spec.shape.clone())).collect();
    let mut meta = HashMap::new();
    meta.insert(PRESET_KEY.to_string(), ck.preset.name().to_string());
    meta.insert("strajnet.source".to_string(), format!("TensorFlow checkpoint {}", ck.bundle.prefix.display()));
    let mut writer = Some(stream_out::StreamWriter::create(out, &header, meta)?);
    let mut sink = |w: &Planned, bytes: Vec<u8>| writer.as_mut().expect("writer open").write(&w.spec.name, &bytes);
    let result = ck.read_all(&mut sink, progress);
    let writer = writer.take().expect("writer open");
    if let Err(e) = result {
        writer.abandon();
        return Err(e);
    }
    let output = writer.finish()?;
    Ok(ImportSummary {
        preset: ck.preset,
        detected: ck.detected,
        tensors: ck.weights.len(),
        parameters: ck.weights.iter().map(|w| w.spec.numel()).sum(),
        constants_checked: ck.constants.len(),
        ignored: ck.ignored.clone(),
        unknown: ck.unknown.clone(),
        output,
    })
}

/// One entry of a checkpoint's index.
#[derive(Clone, Debug)]
pub struct ListedEntry {
    /// The tensor's checkpoint key.
    pub key: String,
    /// Its TensorFlow dtype name (`DT_FLOAT`, ...; see [`DataType::name`]).
    pub dtype: String,
    /// Its dimensions (empty for a scalar).
    pub shape: Vec<usize>,
    /// The data shard holding its bytes (0-based).
    pub shard: usize,
    /// The size of its bytes in that shard.
    pub bytes: u64,
}

/// Every entry of a checkpoint's index (for `import-tf --list`), in key order. `path` is the
/// prefix, the `.index` file or a data shard; errors are those of [`Bundle::open`].
pub fn list(path: &Path) -> Result<Vec<ListedEntry>> {
    let b = Bundle::open(path)?;
    Ok(b.entries
        .values()
        .map(|e| ListedEntry { key: e.key.clone(), dtype: e.dtype.name(), shape: e.shape.clone(), shard: e.shard, bytes: e.size })
        .collect())
}
