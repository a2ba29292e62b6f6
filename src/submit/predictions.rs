//! Predictions read one scenario at a time from a `strajnet run` output file.
//!
//! A test shard's predictions are gigabytes (8 MiB of f32 per scenario), so a plain
//! `.safetensors` file is not loaded: its header gives each tensor's byte range, and each
//! scenario's slice is read with a seek. A `.safetensors.gz` cannot seek and is loaded whole.
//!
//! Accepted tensors: `output.observed_occupancy`, `output.occluded_occupancy` `[B,8,256,256]`
//! and `output.flow` `[B,8,256,256,2]`; or `output.logits` `[B,256,256,32]` alone, turned into
//! the same three through [`crate::io::Outputs`].

use crate::config::dims;
use crate::error::{Error, Result};
use crate::io::Outputs;
use crate::tensors::{check_shape, to_f32, Array, DType, TensorFile};
use std::collections::HashMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// Observed-vehicle occupancy probabilities, `[B,8,256,256]`.
pub const OBSERVED: &str = "output.observed_occupancy";
/// Occluded-vehicle occupancy probabilities, `[B,8,256,256]`.
pub const OCCLUDED: &str = "output.occluded_occupancy";
/// Backward flow in cells, `[B,8,256,256,2]` (dx, dy).
pub const FLOW: &str = "output.flow";
/// The model's raw output, `[B,256,256,32]` with channel `4k + c` (MODEL.md section 12).
pub const LOGITS: &str = "output.logits";

/// Where one tensor's bytes lie.
#[derive(Clone, Debug)]
struct Span {
    dtype: DType,
    shape: Vec<usize>,
    /// Absolute file offset of its first byte.
    start: u64,
}

impl Span {
    fn elem(&self) -> usize {
        match self.dtype {
            DType::F64 => 8,
            DType::F32 | DType::I32 => 4,
            DType::F16 | DType::BF16 => 2,
            _ => 1,
        }
    }
}

enum Source {
    /// A plain safetensors file, read by seeking.
    Seek { file: File, spans: HashMap<String, Span> },
    /// A gzip-compressed file, loaded.
    Loaded(TensorFile),
}

/// One scenario's predictions, as [`super::SubmissionWriter::add`] takes them.
pub struct Scenario {
    /// Observed-vehicle occupancy probabilities, `[8*256*256]` (waypoint, row, column).
    pub observed: Vec<f32>,
    /// Occluded-vehicle occupancy probabilities, `[8*256*256]`.
    pub occluded: Vec<f32>,
    /// Backward flow in cells, `[8*256*256*2]` with (dx, dy) interleaved.
    pub flow: Vec<f32>,
}

/// A `strajnet run` output file opened for reading one scenario (batch item) at a time; see the
/// module documentation for the accepted tensors.
pub struct Predictions {
    origin: String,
    source: Source,
    /// The file's safetensors metadata (e.g. `scenario_ids`, `strajnet.preset`).
    pub metadata: HashMap<String, String>,
    batch: usize,
    /// Whether only `output.logits` is present.
    from_logits: bool,
}

fn gzipped(path: &Path) -> Result<bool> {
    let mut magic = [0u8; 2];
    let mut f = File::open(path).map_err(|e| Error::io(path.display(), e))?;
    let n = f.read(&mut magic).map_err(|e| Error::io(path.display(), e))?;
    Ok(n == 2 && magic == [0x1f, 0x8b])
}

impl Predictions {
    /// Open `path` (plain `.safetensors`: only the header is read; gzip-compressed: loaded
    /// whole) and check the prediction tensors' shapes.
    ///
    /// Returns [`Error::Io`] when the file cannot be read, [`Error::Format`] when it is not
    /// valid safetensors or the three tensors disagree on the batch size, and [`Error::Tensor`]
    /// when a needed tensor is missing or has the wrong shape.
    pub fn open(path: &Path) -> Result<Predictions> {
        let origin = path.display().to_string();
        let (source, metadata, shapes) = if gzipped(path)? {
            let tf = TensorFile::open(path)?;
            let shapes: HashMap<String, Vec<usize>> = tf.tensors.iter().map(|(k, t)| (k.clone(), t.shape.clone())).collect();
            let meta = tf.metadata.clone();
            (Source::Loaded(tf), meta, shapes)
        } else {
            let (spans, meta) = read_header(path)?;
            let shapes = spans.iter().map(|(k, s)| (k.clone(), s.shape.clone())).collect();
            let file = File::open(path).map_err(|e| Error::io(&origin, e))?;
            (Source::Seek { file, spans }, meta, shapes)
        };
        let (w, g) = (Some(dims::WAYPOINTS), Some(dims::OUT));
        let from_logits = !shapes.contains_key(OBSERVED) && shapes.contains_key(LOGITS);
        let batch = if from_logits {
            let s = &shapes[LOGITS];
            check_shape(LOGITS, s, &[None, g, g, Some(dims::LOGITS)])?;
            s[0]
        } else {
            let get = |n: &str| {
                shapes.get(n).ok_or_else(|| {
                    Error::tensor(
                        n,
                        format!("missing from {origin} (and no `{LOGITS}` either: is this a `strajnet run` output?)"),
                    )
                })
            };
            let (o, c, f) = (get(OBSERVED)?, get(OCCLUDED)?, get(FLOW)?);
            check_shape(OBSERVED, o, &[None, w, g, g])?;
            check_shape(OCCLUDED, c, &[None, w, g, g])?;
            check_shape(FLOW, f, &[None, w, g, g, Some(2)])?;
            if c[0] != o[0] || f[0] != o[0] {
                return Err(Error::format(&origin, "the prediction tensors disagree on the batch size"));
            }
            o[0]
        };
        Ok(Predictions { origin, source, metadata, batch, from_logits })
    }

    /// The number of scenarios (the batch size B).
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The path the file was opened from, for messages.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// Item `b` of tensor `name` (whose items have `per` elements) as f32.
    fn item(&mut self, name: &str, b: usize, per: usize) -> Result<Vec<f32>> {
        match &mut self.source {
            Source::Loaded(tf) => {
                let t = tf.get(name)?;
                let elem = t.bytes.len() / t.numel().max(1);
                let bytes = &t.bytes[b * per * elem..(b + 1) * per * elem];
                to_f32(t.dtype, bytes).ok_or_else(|| Error::tensor(name, format!("dtype {:?} cannot be read as f32", t.dtype)))
            }
            Source::Seek { file, spans } => {
                let s = spans.get(name).ok_or_else(|| Error::tensor(name, "missing"))?;
                if !matches!(s.dtype, DType::F32 | DType::F16 | DType::BF16 | DType::F64) {
                    return Err(Error::tensor(name, format!("dtype {:?} is not a float", s.dtype)));
                }
                let len = per * s.elem();
                let mut buf = vec![0u8; len];
                let io = |e| Error::io(&self.origin, e);
                file.seek(SeekFrom::Start(s.start + (b * len) as u64)).map_err(io)?;
                file.read_exact(&mut buf)
                    .map_err(|e| Error::format(&self.origin, format!("`{name}` item {b}: {e} (truncated file?)")))?;
                Ok(to_f32(s.dtype, &buf).expect("float dtype"))
            }
        }
    }

    /// The predictions for batch item `b` (`b < batch()`), as f32 whatever the stored float
    /// dtype; from `output.logits`, the sigmoid of the occupancy logits and the flow channels.
    ///
    /// Returns [`Error::Tensor`] for a dtype it cannot read (a plain file: any but F32, F16,
    /// BF16, F64; a loaded one: see [`to_f32`]) and [`Error::Format`] / [`Error::Io`] when
    /// the file cannot be read (e.g. truncated). A `b` past the batch is not checked: it fails
    /// reading a plain file and panics on a loaded one.
    pub fn scenario(&mut self, b: usize) -> Result<Scenario> {
        let per = dims::WAYPOINTS * dims::OUT * dims::OUT;
        if self.from_logits {
            let n = dims::OUT * dims::OUT * dims::LOGITS;
            let logits = Array::new(&[1, dims::OUT, dims::OUT, dims::LOGITS], self.item(LOGITS, b, n)?);
            let o = Outputs { logits, intermediates: Default::default() };
            return Ok(Scenario {
                observed: o.observed_occupancy().data,
                occluded: o.occluded_occupancy().data,
                flow: o.flow().data,
            });
        }
        Ok(Scenario {
            observed: self.item(OBSERVED, b, per)?,
            occluded: self.item(OCCLUDED, b, per)?,
            flow: self.item(FLOW, b, 2 * per)?,
        })
    }
}

/// The tensor spans and metadata of a plain safetensors file, checked against its length.
fn read_header(path: &Path) -> Result<(HashMap<String, Span>, HashMap<String, String>)> {
    let origin = path.display().to_string();
    let mut f = File::open(path).map_err(|e| Error::io(&origin, e))?;
    let file_len = f.metadata().map_err(|e| Error::io(&origin, e))?.len();
    let bad = |d: String| Error::format(&origin, format!("not a valid safetensors file ({d})"));
    let mut n = [0u8; 8];
    f.read_exact(&mut n).map_err(|e| bad(e.to_string()))?;
    let n = u64::from_le_bytes(n);
    if n.saturating_add(8) > file_len {
        return Err(bad(format!("header of {n} bytes in a {file_len}-byte file")));
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header).map_err(|e| bad(e.to_string()))?;
    let json: serde_json::Map<String, serde_json::Value> = serde_json::from_slice(&header).map_err(|e| bad(e.to_string()))?;
    let mut spans = HashMap::new();
    let mut meta = HashMap::new();
    for (k, v) in json {
        if k == "__metadata__" {
            if let Some(m) = v.as_object() {
                meta.extend(m.iter().filter_map(|(a, b)| b.as_str().map(|s| (a.clone(), s.to_string()))));
            }
            continue;
        }
        let info: safetensors::tensor::TensorInfo = serde_json::from_value(v).map_err(|e| bad(format!("`{k}`: {e}")))?;
        let (s, e) = info.data_offsets;
        let span = Span { dtype: info.dtype, shape: info.shape, start: 8 + n + s as u64 };
        let bytes = span.shape.iter().try_fold(span.elem(), |acc, &d| acc.checked_mul(d));
        if e < s || Some(e - s) != bytes || 8 + n + e as u64 > file_len {
            return Err(bad(format!("`{k}`: byte range {s}..{e} does not fit its shape or the file")));
        }
        spans.insert(k, span);
    }
    Ok((spans, meta))
}
