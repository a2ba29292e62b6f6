//! safetensors files in and out, plain or gzip-compressed, with named, checked access.
//!
//! Every other module reads and writes tensors through this file: [`TensorFile`] holds the raw
//! tensors of one file (dtype, shape, bytes) and its metadata; [`TensorFile::f32`] and friends
//! convert to the engine's dense [`Array`] with dtype and shape checks that name the tensor;
//! [`TensorWriter`] collects tensors and metadata and writes a file.

use crate::error::{Error, Result};
use safetensors::tensor::Metadata;
use safetensors::Dtype;
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

pub use safetensors::Dtype as DType;

/// A dense f32 tensor, row-major (last index fastest).
///
/// The constructors keep `data.len()` equal to the product of `shape`; code that sets the
/// public fields directly must keep it so.
///
/// ```
/// use strajnet::tensors::Array;
/// let a = Array::new(&[2, 3], vec![1., 2., 3., 4., 5., 6.]);
/// assert_eq!(a.item(1).data, vec![4., 5., 6.]);
/// let s = Array::stack(&[a.clone(), Array::zeros(&[2, 3])]);
/// assert_eq!((s.shape.clone(), s.len()), (vec![2, 2, 3], 12));
/// assert_eq!(s.item(0), a);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    /// The dimensions, outermost first (e.g. `[B,256,256,32]`).
    pub shape: Vec<usize>,
    /// The values, row-major: `shape.iter().product()` of them.
    pub data: Vec<f32>,
}

impl Array {
    /// An array of `shape` filled with 0.0.
    pub fn zeros(shape: &[usize]) -> Self {
        Array { shape: shape.to_vec(), data: vec![0.0; shape.iter().product()] }
    }
    /// An array of `shape` holding `data` (row-major).
    ///
    /// # Panics
    /// If `data.len()` is not the product of `shape`.
    pub fn new(shape: &[usize], data: Vec<f32>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "Array::new: shape {shape:?} does not match {} values",
            data.len()
        );
        Array { shape: shape.to_vec(), data }
    }
    /// The number of elements (the product of the shape).
    pub fn len(&self) -> usize {
        self.data.len()
    }
    /// Whether the array has no elements (some dimension is 0).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    /// The `i`-th slice along the first axis (e.g. one batch item), copied; its shape is
    /// `shape[1..]`.
    ///
    /// # Panics
    /// If the array has rank 0 or `i >= shape[0]`.
    pub fn item(&self, i: usize) -> Array {
        let n: usize = self.shape[1..].iter().product();
        Array::new(&self.shape[1..], self.data[i * n..(i + 1) * n].to_vec())
    }
    /// Stack arrays of equal shape along a new first axis: `n` arrays of shape `S` give one of
    /// shape `[n, S...]` (e.g. batch items into a batch).
    ///
    /// # Panics
    /// If `items` is empty or the shapes differ.
    pub fn stack(items: &[Array]) -> Array {
        let mut shape = vec![items.len()];
        shape.extend_from_slice(&items[0].shape);
        let mut data = Vec::with_capacity(shape.iter().product());
        for a in items {
            assert_eq!(a.shape, items[0].shape, "Array::stack: shapes differ");
            data.extend_from_slice(&a.data);
        }
        Array { shape, data }
    }
}

/// One tensor exactly as stored.
#[derive(Clone, Debug)]
pub struct RawTensor {
    /// The stored element type.
    pub dtype: Dtype,
    /// The dimensions, outermost first.
    pub shape: Vec<usize>,
    /// The elements, little-endian and row-major, as in the file.
    pub bytes: Vec<u8>,
}

impl RawTensor {
    /// The number of elements (the product of the shape).
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
}

/// Convert raw little-endian bytes of a floating or integer dtype to f32.
/// Returns `None` for dtypes without a faithful f32 reading.
///
/// Handled: F32, F16, BF16, F64 (rounded to f32), U8 and BOOL (each byte's value), I8 and I32;
/// trailing bytes that do not make a whole element are ignored.
pub fn to_f32(dtype: Dtype, bytes: &[u8]) -> Option<Vec<f32>> {
    Some(match dtype {
        Dtype::F32 => bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
        Dtype::F16 => bytes.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        Dtype::BF16 => bytes.chunks_exact(2).map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        Dtype::F64 => bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap()) as f32).collect(),
        Dtype::U8 | Dtype::BOOL => bytes.iter().map(|&b| b as f32).collect(),
        Dtype::I8 => bytes.iter().map(|&b| b as i8 as f32).collect(),
        Dtype::I32 => bytes.chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().unwrap()) as f32).collect(),
        _ => return None,
    })
}

/// The dtype's safetensors name as its `Debug` form prints it (`F32`, `BF16`, `U8`, ...), for
/// messages.
pub fn dtype_name(d: Dtype) -> String {
    format!("{d:?}")
}

/// The tensors and metadata of one safetensors file.
#[derive(Clone, Debug, Default)]
pub struct TensorFile {
    /// Where it came from (a path), used in every error message.
    pub origin: String,
    /// The header's `__metadata__` string map (empty when the file has none).
    pub metadata: HashMap<String, String>,
    /// Every tensor, by name.
    pub tensors: BTreeMap<String, RawTensor>,
}

const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// The default bound on the bytes a gzip-compressed input may inflate to in memory
/// ([`max_inflated`]): 8 GiB, about three times the largest file strajnet reads whole (a scene
/// file of one WOMD validation file, 300 scenes of 8.7 MB: 2.6 GB; weights are 53 MB), and a
/// third of a 24 GiB machine. A small file that claims or expands to more is refused.
pub const DEFAULT_MAX_INFLATED: u64 = 8 << 30;

/// safetensors' own bound on a header (the crate's `MAX_HEADER_SIZE`).
const MAX_HEADER: u64 = 100_000_000;

static MAX_INFLATED: AtomicU64 = AtomicU64::new(DEFAULT_MAX_INFLATED);

/// The process-wide bound on the bytes one gzip-compressed file may inflate to, used by
/// [`read_maybe_gz`] and [`TensorFile::open`] (default [`DEFAULT_MAX_INFLATED`]; the
/// `--max-inflate` flag of the command-line tool sets it). Plain files need no bound: their
/// size on disk is what they declare.
pub fn max_inflated() -> u64 {
    MAX_INFLATED.load(Ordering::Relaxed)
}

/// Set [`max_inflated`] for this process (e.g. from a command-line flag).
pub fn set_max_inflated(bytes: u64) {
    MAX_INFLATED.store(bytes, Ordering::Relaxed);
}

/// A byte count for messages: whole GiB or MiB where it is one (`8 GiB`), else bytes.
pub fn human_bytes(n: u64) -> String {
    match n {
        n if n >= 1 << 30 && n % (1 << 30) == 0 => format!("{} GiB", n >> 30),
        n if n >= 1 << 20 && n % (1 << 20) == 0 => format!("{} MiB", n >> 20),
        n if n >= 1 << 30 => format!("{:.1} GiB", n as f64 / (1u64 << 30) as f64),
        n => format!("{n} bytes"),
    }
}

/// Parse a size such as `8GiB`, `512MiB`, `100MB` or `123456` (bytes).
pub fn parse_bytes(s: &str) -> Result<u64> {
    let t = s.trim();
    let split = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let mult: u64 = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1,
        "k" | "kib" => 1 << 10,
        "m" | "mib" => 1 << 20,
        "g" | "gib" => 1 << 30,
        "t" | "tib" => 1 << 40,
        "kb" => 1_000,
        "mb" => 1_000_000,
        "gb" => 1_000_000_000,
        "tb" => 1_000_000_000_000,
        u => return Err(Error::Config(format!("size `{s}`: unknown unit `{u}` (use B, KiB, MiB, GiB, TiB, KB, MB, GB or TB)"))),
    };
    num.parse::<u64>()
        .ok()
        .and_then(|n| n.checked_mul(mult))
        .ok_or_else(|| Error::Config(format!("size `{s}` is not a number of bytes (e.g. 8GiB)")))
}

fn expands_past(origin: &str, limit: u64) -> Error {
    Error::format(
        origin,
        format!("gzip stream expands past {} (the limit on inflated inputs; --max-inflate raises it)", human_bytes(limit)),
    )
}

/// A file opened for reading, gunzipped on the fly when it starts with the gzip magic, and
/// the bound on what it may hold: its size when plain, `limit` when compressed.
fn open_maybe_gz(path: &Path, limit: u64) -> Result<(Box<dyn Read>, u64, bool)> {
    let io = |e| Error::io(path.display(), e);
    let file = File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    let mut buf = BufReader::with_capacity(1 << 16, file);
    let gz = buf.fill_buf().map_err(io)?.starts_with(&GZIP_MAGIC);
    Ok(if gz { (Box::new(flate2::bufread::GzDecoder::new(buf)), limit, true) } else { (Box::new(buf), size, false) })
}

/// Read a whole file, transparently gunzipping it when it starts with the gzip magic, up to
/// [`max_inflated`] bytes (see [`read_maybe_gz_limited`]).
pub fn read_maybe_gz(path: &Path) -> Result<Vec<u8>> {
    read_maybe_gz_limited(path, max_inflated())
}

/// Read a whole file, gunzipping it when it starts with the gzip magic; a stream that inflates
/// past `limit` bytes stops there (memory holds at most `limit` bytes of it).
///
/// Returns [`Error::Io`] when the file cannot be read and [`Error::Format`] for a corrupt gzip
/// stream or one that `expands past` the limit.
pub fn read_maybe_gz_limited(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let (r, bound, gz) = open_maybe_gz(path, limit)?;
    let origin = path.display().to_string();
    let mut out = Vec::new();
    out.try_reserve(bound.min(64 << 20) as usize).map_err(|e| Error::format(&origin, e))?;
    r.take(bound.saturating_add(1)).read_to_end(&mut out).map_err(|e| {
        if gz {
            Error::format(&origin, format!("corrupt gzip stream: {e}"))
        } else {
            Error::io(&origin, e)
        }
    })?;
    if gz && out.len() as u64 > limit {
        return Err(expands_past(&origin, limit));
    }
    Ok(out)
}

/// Fill `buf` from `r`, returning how many bytes came (fewer only at the end of the stream).
fn read_up_to(r: &mut dyn Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Where a safetensors stream comes from, for its checks: a bound on the bytes it may hold
/// (the file's size, or the inflation limit of a gzip stream) and whether that is its exact
/// size.
struct StreamBound<'a> {
    origin: &'a str,
    bytes: u64,
    exact: bool,
}

impl StreamBound<'_> {
    fn bad(&self, detail: impl std::fmt::Display) -> Error {
        Error::format(self.origin, format!("not a valid safetensors file ({detail})"))
    }
    /// A read error: the file's, or a gzip stream's (then the stream is corrupt).
    fn read_failed(&self, e: std::io::Error) -> Error {
        if self.exact {
            Error::io(self.origin, e)
        } else {
            Error::format(self.origin, format!("corrupt gzip stream: {e}"))
        }
    }
    /// A declared size past the bound: the file is shorter, or the stream would inflate past
    /// the limit.
    fn past(&self, what: &str, declared: u64) -> Error {
        if self.exact {
            self.bad(format!("{what} declares {declared} bytes, but the file holds {}", self.bytes))
        } else {
            Error::format(
                self.origin,
                format!(
                    "gzip stream expands past {}: {what} declares {declared} bytes (the limit on inflated inputs; --max-inflate raises it)",
                    human_bytes(self.bytes)
                ),
            )
        }
    }
}

/// The header of a safetensors stream: its length and the parsed, validated metadata. Sizes
/// are checked against the bound before anything is allocated for them.
fn read_header(r: &mut dyn Read, bound: &StreamBound) -> Result<(u64, Metadata)> {
    let io = |e: std::io::Error| bound.read_failed(e);
    let mut len = [0u8; 8];
    if read_up_to(r, &mut len).map_err(io)? < 8 {
        return Err(bound.bad("shorter than the 8-byte header length"));
    }
    let n = u64::from_le_bytes(len);
    if n > MAX_HEADER {
        return Err(bound.bad(format!("header of {n} bytes, more than safetensors' {MAX_HEADER}")));
    }
    if 8 + n > bound.bytes {
        return Err(bound.past("the header length", n));
    }
    let mut header = Vec::with_capacity(n as usize);
    r.take(n).read_to_end(&mut header).map_err(io)?;
    if (header.len() as u64) < n {
        return Err(bound.bad(format!("truncated header: {} of {n} bytes", header.len())));
    }
    let meta: Metadata = serde_json::from_slice(&header).map_err(|e| bound.bad(format!("header: {e}")))?;
    Ok((n, meta))
}

/// Read a safetensors stream tensor by tensor: the header first, its declared sizes checked
/// against the bound, then each tensor into a buffer of exactly its size, then the end.
fn read_stream(r: &mut dyn Read, bound: &StreamBound) -> Result<TensorFile> {
    let (n, meta) = read_header(r, bound)?;
    let total = (8 + n).checked_add(meta.data_len() as u64).ok_or_else(|| bound.bad("sizes overflow"))?;
    if total > bound.bytes {
        return Err(bound.past("the header", total));
    }
    if bound.exact && total != bound.bytes {
        return Err(bound.bad(format!("the header declares {total} bytes, but the file holds {}", bound.bytes)));
    }
    let io = |e: std::io::Error| bound.read_failed(e);
    let mut tensors = BTreeMap::new();
    for name in meta.offset_keys() {
        let info = meta.info(&name).expect("a key of the header");
        let len = info.data_offsets.1 - info.data_offsets.0;
        let mut bytes = Vec::new();
        bytes.try_reserve_exact(len).map_err(|_| Error::tensor(&name, format!("cannot allocate {len} bytes")))?;
        r.take(len as u64).read_to_end(&mut bytes).map_err(io)?;
        if bytes.len() < len {
            return Err(bound.bad(format!("truncated: tensor `{name}` has {} of its {len} bytes", bytes.len())));
        }
        tensors.insert(name, RawTensor { dtype: info.dtype, shape: info.shape.clone(), bytes });
    }
    if read_up_to(r, &mut [0u8; 1]).map_err(io)? != 0 {
        return Err(bound.bad("bytes after the last tensor"));
    }
    Ok(TensorFile { origin: bound.origin.to_string(), metadata: meta.metadata().clone().unwrap_or_default(), tensors })
}

/// Only the metadata of a safetensors file (plain or gzip), without reading its tensors (the
/// header's `__metadata__`; empty when it has none).
///
/// Returns [`Error::Io`] when the file cannot be opened and [`Error::Format`] when its header
/// is missing, truncated, larger than the file (or the inflation limit) or not valid.
pub fn read_metadata(path: &Path) -> Result<HashMap<String, String>> {
    let (mut r, bytes, gz) = open_maybe_gz(path, max_inflated())?;
    let origin = path.display().to_string();
    let (_, meta) = read_header(&mut r, &StreamBound { origin: &origin, bytes, exact: !gz })?;
    Ok(meta.metadata().clone().unwrap_or_default())
}

impl TensorFile {
    /// Open a `.safetensors` or `.safetensors.gz` file (gzip is detected by its magic bytes),
    /// inflating at most [`max_inflated`] bytes. The path becomes the [`origin`](Self::origin).
    ///
    /// Returns [`Error::Io`] when the file cannot be read, [`Error::Format`] when it is not
    /// (gzip-compressed) safetensors (see [`TensorFile::open_limited`]).
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_limited(path.as_ref(), max_inflated())
    }

    /// Open a safetensors file, plain or gzip, reading it tensor by tensor: the header's
    /// declared sizes must fit the file (plain) or `limit` (gzip) before anything is allocated
    /// for them, so a corrupt header or a gzip bomb is an [`Error::Format`] that says so
    /// (`... expands past N GiB`), and memory holds the tensors once.
    pub fn open_limited(path: &Path, limit: u64) -> Result<Self> {
        let (mut r, bytes, gz) = open_maybe_gz(path, limit)?;
        let origin = path.display().to_string();
        read_stream(&mut r, &StreamBound { origin: &origin, bytes, exact: !gz })
    }

    /// Parse safetensors bytes; `origin` names the source in errors. The bytes are copied, so
    /// the result does not borrow `bytes`.
    ///
    /// Returns [`Error::Format`] when `bytes` is not a valid safetensors file.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Self> {
        read_stream(&mut &bytes[..], &StreamBound { origin, bytes: bytes.len() as u64, exact: true })
    }

    /// Whether the file holds a tensor called `name`.
    pub fn contains(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// The tensor called `name`, as stored; [`Error::Tensor`] naming it and the file when it
    /// is missing.
    pub fn get(&self, name: &str) -> Result<&RawTensor> {
        self.tensors.get(name).ok_or_else(|| Error::tensor(name, format!("missing from {}", self.origin)))
    }

    /// The metadata value under `key`, if any.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(|s| s.as_str())
    }

    /// Read tensor `name` as f32, accepting only the listed dtypes.
    ///
    /// Returns [`Error::Tensor`] naming the tensor when it is missing, its dtype is not in
    /// `allowed`, or that dtype has no f32 reading (see [`to_f32`]).
    pub fn f32_of(&self, name: &str, allowed: &[Dtype]) -> Result<Array> {
        let t = self.get(name)?;
        if !allowed.contains(&t.dtype) {
            return Err(Error::tensor(
                name,
                format!(
                    "dtype {:?} is not supported here (expected one of {})",
                    t.dtype,
                    allowed.iter().map(|d| format!("{d:?}")).collect::<Vec<_>>().join(", ")
                ),
            ));
        }
        let data =
            to_f32(t.dtype, &t.bytes).ok_or_else(|| Error::tensor(name, format!("dtype {:?} cannot be read as f32", t.dtype)))?;
        Ok(Array { shape: t.shape.clone(), data })
    }

    /// Read a floating tensor (F32, F16, BF16, F64) as f32; errors as [`f32_of`](Self::f32_of).
    pub fn f32(&self, name: &str) -> Result<Array> {
        self.f32_of(name, &[Dtype::F32, Dtype::F16, Dtype::BF16, Dtype::F64])
    }

    /// Read a U8 / BOOL tensor as `(shape, bytes)`; [`Error::Tensor`] when it is missing or of
    /// another dtype.
    pub fn u8(&self, name: &str) -> Result<(Vec<usize>, Vec<u8>)> {
        let t = self.get(name)?;
        match t.dtype {
            Dtype::U8 | Dtype::BOOL => Ok((t.shape.clone(), t.bytes.clone())),
            d => Err(Error::tensor(name, format!("dtype {d:?} is not supported here (expected U8 or BOOL)"))),
        }
    }
}

/// Require an exact shape; `None` entries are wildcards (e.g. the batch axis).
///
/// Returns [`Error::Tensor`] naming `name` when the rank or a fixed dimension differs (the
/// message writes the wildcards as `B`).
///
/// ```
/// use strajnet::tensors::check_shape;
/// assert!(check_shape("input.actors", &[2, 48, 11, 8], &[None, Some(48), Some(11), Some(8)]).is_ok());
/// assert!(check_shape("input.actors", &[2, 16, 11, 8], &[None, Some(48), Some(11), Some(8)]).is_err());
/// ```
pub fn check_shape(name: &str, found: &[usize], expected: &[Option<usize>]) -> Result<()> {
    let ok = found.len() == expected.len() && found.iter().zip(expected).all(|(f, e)| e.is_none_or(|e| e == *f));
    if ok {
        Ok(())
    } else {
        let exp: Vec<String> = expected.iter().map(|e| e.map_or("B".to_string(), |v| v.to_string())).collect();
        Err(Error::tensor(name, format!("shape {found:?} does not match the expected [{}]", exp.join(","))))
    }
}

/// Every value finite, else an [`Error::Tensor`] naming the tensor and the first bad (flat)
/// index.
pub fn check_finite(name: &str, a: &Array) -> Result<()> {
    if let Some(i) = a.data.iter().position(|v| !v.is_finite()) {
        return Err(Error::tensor(name, format!("non-finite value {} at flat index {i} (shape {:?})", a.data[i], a.shape)));
    }
    Ok(())
}

/// A tensor queued for writing.
struct Owned {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl safetensors::View for &Owned {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Collects tensors and metadata, then writes one safetensors file.
///
/// Tensors are kept by name (adding a name again replaces it); nothing is written until
/// [`to_bytes`](Self::to_bytes) or [`write`](Self::write). The setters return `&mut Self`, so
/// calls chain.
///
/// ```
/// use strajnet::tensors::{TensorFile, TensorWriter};
/// let mut w = TensorWriter::new();
/// w.f32("a", &[2, 2], &[1., 2., 3., 4.]).u8("mask", &[3], &[0, 1, 1]).meta("preset", "paper");
/// let file = TensorFile::from_bytes(&w.to_bytes()?, "in memory")?;
/// assert_eq!(file.f32("a")?.data, vec![1., 2., 3., 4.]);
/// assert_eq!(file.u8("mask")?, (vec![3], vec![0, 1, 1]));
/// assert_eq!(file.meta("preset"), Some("paper"));
/// assert!(file.f32("mask").is_err()); // U8 is not a floating dtype
/// # Ok::<(), strajnet::Error>(())
/// ```
#[derive(Default)]
pub struct TensorWriter {
    tensors: BTreeMap<String, Owned>,
    metadata: BTreeMap<String, String>,
}

impl TensorWriter {
    /// An empty writer: no tensors, no metadata.
    pub fn new() -> Self {
        Self::default()
    }
    /// Set the metadata string `key` (written in the header's `__metadata__`).
    pub fn meta(&mut self, key: &str, value: impl Into<String>) -> &mut Self {
        self.metadata.insert(key.to_string(), value.into());
        self
    }
    /// Add an F32 tensor of `shape` (row-major `data`).
    ///
    /// # Panics
    /// If `data.len()` is not the product of `shape`.
    pub fn f32(&mut self, name: &str, shape: &[usize], data: &[f32]) -> &mut Self {
        assert_eq!(shape.iter().product::<usize>(), data.len(), "TensorWriter::f32 `{name}`: shape/data mismatch");
        self.raw(name, Dtype::F32, shape, bytemuck::cast_slice(data).to_vec())
    }
    /// Add an [`Array`] as an F32 tensor.
    pub fn array(&mut self, name: &str, a: &Array) -> &mut Self {
        self.f32(name, &a.shape, &a.data)
    }
    /// Add a U8 tensor of `shape`. The length of `data` is not checked here (a mismatch fails
    /// in [`to_bytes`](Self::to_bytes)).
    pub fn u8(&mut self, name: &str, shape: &[usize], data: &[u8]) -> &mut Self {
        self.raw(name, Dtype::U8, shape, data.to_vec())
    }
    /// Add an I32 tensor of `shape`. The length of `data` is not checked here (a mismatch fails
    /// in [`to_bytes`](Self::to_bytes)).
    pub fn i32(&mut self, name: &str, shape: &[usize], data: &[i32]) -> &mut Self {
        self.raw(name, Dtype::I32, shape, bytemuck::cast_slice(data).to_vec())
    }
    /// Any dtype, bytes already little-endian and row-major. The length of `bytes` is not
    /// checked here (a mismatch fails in [`to_bytes`](Self::to_bytes)).
    pub fn raw(&mut self, name: &str, dtype: Dtype, shape: &[usize], bytes: Vec<u8>) -> &mut Self {
        self.tensors.insert(name.to_string(), Owned { dtype, shape: shape.to_vec(), bytes });
        self
    }
    /// The file's bytes (header, then every tensor).
    ///
    /// Returns [`Error::Format`] when safetensors refuses the tensors (a byte length that does
    /// not match its dtype and shape).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let bytes = safetensors::serialize(self.tensors.iter().map(|(k, v)| (k.as_str(), v)), None)
            .map_err(|e| Error::format("safetensors writer", e))?;
        if self.metadata.is_empty() {
            return Ok(bytes);
        }
        // safetensors writes `__metadata__` from a HashMap, in an order that changes from run to
        // run; the same tensors and metadata should give the same bytes, so the metadata goes
        // into the header here, sorted by key. Data offsets count from the end of the header,
        // so the tensors' entries stay valid.
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8-byte length")) as usize;
        let tensors_json = std::str::from_utf8(&bytes[8..8 + n]).expect("safetensors writes JSON").trim_end();
        let meta_json = serde_json::to_string(&self.metadata).map_err(|e| Error::format("safetensors writer", e))?;
        let rest = &tensors_json[1..]; // after the opening brace: `}` or `"name":{...},...}`
        let sep = if rest == "}" { "" } else { "," };
        let mut header = format!("{{\"__metadata__\":{meta_json}{sep}{rest}").into_bytes();
        header.resize(header.len().next_multiple_of(8), b' ');
        let mut out = Vec::with_capacity(8 + header.len() + bytes.len() - 8 - n);
        out.extend_from_slice(&(header.len() as u64).to_le_bytes());
        out.extend_from_slice(&header);
        out.extend_from_slice(&bytes[8 + n..]);
        Ok(out)
    }
    /// Write to `path` atomically (a temporary file renamed into place, see [`crate::atomic`]);
    /// a name ending in `.gz` is gzip-compressed. Missing parent directories are created.
    ///
    /// Returns the errors of [`to_bytes`](Self::to_bytes), and [`Error::Io`] when the file (or a
    /// directory) cannot be written.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let bytes = self.to_bytes()?;
        if path.extension().is_some_and(|e| e == "gz") {
            crate::atomic::write_gz(path, |w| w.write_all(&bytes))
        } else {
            crate::atomic::write(path, &bytes)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    /// The same tensors and metadata give the same bytes (safetensors alone writes the metadata
    /// in a HashMap's order, which differs between maps), and the file reads back.
    #[test]
    fn metadata_is_written_in_key_order() {
        let write = |with_tensor: bool| {
            let mut w = TensorWriter::new();
            for k in ["preset", "seed", "weights", "backend", "kernels", "batch", "case", "zeta"] {
                w.meta(k, format!("value of {k}"));
            }
            if with_tensor {
                w.f32("a", &[3], &[1., 2., 3.]);
            }
            w.to_bytes().unwrap()
        };
        for with_tensor in [false, true] {
            let first = write(with_tensor);
            for _ in 0..8 {
                assert_eq!(write(with_tensor), first);
            }
            let f = TensorFile::from_bytes(&first, "in memory").unwrap();
            assert_eq!(f.meta("kernels"), Some("value of kernels"));
            assert_eq!(f.metadata.len(), 8);
            if with_tensor {
                assert_eq!(f.f32("a").unwrap().data, vec![1., 2., 3.]);
            }
            let n = u64::from_le_bytes(first[..8].try_into().unwrap()) as usize;
            let header = std::str::from_utf8(&first[8..8 + n]).unwrap();
            assert!(header.starts_with("{\"__metadata__\":{\"backend\":"), "{:?}", &header[..40]);
        }
    }
    #[test]
    fn round_trip_plain_and_gz() {
        let dir = std::env::temp_dir().join(format!("strajnet-tensors-{}", std::process::id()));
        let mut w = TensorWriter::new();
        w.f32("a", &[2, 3], &[1., 2., 3., 4., 5., 6.]).u8("b", &[2], &[0, 1]).meta("k", "v");
        for name in ["x.safetensors", "x.safetensors.gz"] {
            let p = dir.join(name);
            w.write(&p).unwrap();
            let f = TensorFile::open(&p).unwrap();
            assert_eq!(f.f32("a").unwrap().data, vec![1., 2., 3., 4., 5., 6.]);
            assert_eq!(f.u8("b").unwrap().1, vec![0, 1]);
            assert_eq!(f.meta("k"), Some("v"));
            assert!(f.f32("b").is_err());
            assert!(f.f32("zzz").unwrap_err().to_string().contains("zzz"));
        }
        let _ = std::fs::remove_dir_all(dir);
    }
    #[test]
    fn garbage_is_an_error() {
        assert!(TensorFile::from_bytes(b"not a safetensors file at all", "junk").is_err());
        assert!(TensorFile::from_bytes(&[], "empty").is_err());
        assert!(TensorFile::from_bytes(&[0xff; 8], "big header").is_err());
    }
}
