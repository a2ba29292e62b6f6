//! A TensorBundle (TensorFlow's checkpoint format): `PREFIX.index` + `PREFIX.data-NNNNN-of-MMMMM`.
//!
//! The index is a [`super::table`] whose empty key holds a `BundleHeaderProto` (number
//! of shards, endianness) and whose other keys are tensor names with a `BundleEntryProto` each:
//! dtype, shape, shard, byte range and the masked CRC32C of the bytes. Tensor data are stored
//! raw (little-endian, row-major) in the shards. [`Bundle::read`] seeks to one tensor and reads
//! only its bytes, so a checkpoint of any size is processed one tensor at a time.

use super::proto::{BundleEntryProto, BundleHeaderProto, DataType, Dim, TensorShapeProto, VersionDef};
use super::table::{self, mask_crc, unmask_crc};
use crate::error::{Error, Result};
use prost::Message;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// The key of the one tensor that is not a variable: the serialized object graph.
pub const OBJECT_GRAPH_KEY: &str = "_CHECKPOINTABLE_OBJECT_GRAPH";

/// One tensor's entry, decoded from its `BundleEntryProto`.
#[derive(Clone, Debug)]
pub struct Entry {
    /// The tensor's key in the index.
    pub key: String,
    /// The stored element type (`dtype`).
    pub dtype: DataType,
    /// The dimensions (`shape`; empty for a scalar or an entry without a shape).
    pub shape: Vec<usize>,
    /// The data shard holding the bytes (`shard_id`, 0-based).
    pub shard: usize,
    /// Byte offset of the tensor in that shard (`offset`).
    pub offset: u64,
    /// Byte length of the tensor (`size`); for a fixed-size dtype, checked at open to be the
    /// element size times the number of elements.
    pub size: u64,
    /// Unmasked CRC32C of the bytes.
    pub crc32c: u32,
}

/// An open checkpoint: its header and entries; shards are opened when first read.
pub struct Bundle {
    /// The checkpoint prefix (`model_10.tf`), without `.index` or a shard suffix.
    pub prefix: PathBuf,
    /// Number of data shards, from the header (at least 1).
    pub num_shards: usize,
    /// Entries by key (sorted, as in the index). Partitioned variables are refused at open.
    pub entries: BTreeMap<String, Entry>,
    shards: BTreeMap<usize, File>,
}

/// The prefix named by `path`: `model.tf.index` -> `model.tf`; a data shard -> its prefix;
/// anything else is taken as the prefix itself.
pub fn prefix_of(path: &Path) -> PathBuf {
    let s = path.to_string_lossy();
    if let Some(p) = s.strip_suffix(".index") {
        return PathBuf::from(p);
    }
    if let Some(i) = s.rfind(".data-") {
        let tail = &s[i + 6..];
        if tail.len() == 14 && tail.as_bytes()[5..9] == *b"-of-" {
            return PathBuf::from(&s[..i]);
        }
    }
    path.to_path_buf()
}

/// `PREFIX.index`, the index file of the checkpoint with prefix `prefix`.
pub fn index_path(prefix: &Path) -> PathBuf {
    PathBuf::from(format!("{}.index", prefix.display()))
}

/// `PREFIX.data-00003-of-00010`, as TensorFlow's `DataFilename` names shards.
pub fn shard_path(prefix: &Path, shard: usize, num_shards: usize) -> PathBuf {
    PathBuf::from(format!("{}.data-{shard:05}-of-{num_shards:05}", prefix.display()))
}

fn entry_shape(key: &str, shape: Option<&TensorShapeProto>) -> std::result::Result<Vec<usize>, String> {
    let Some(shape) = shape else { return Ok(vec![]) };
    if shape.unknown_rank {
        return Err(format!("`{key}`: shape of unknown rank"));
    }
    shape.dim.iter().map(|d| usize::try_from(d.size).map_err(|_| format!("`{key}`: negative dimension {}", d.size))).collect()
}

impl Bundle {
    /// Open `PREFIX.index` (pass the prefix, the `.index` file or a data shard). Every malformed
    /// entry is reported, each with its key, in one error.
    ///
    /// Returns [`Error::Io`] when the index cannot be read; [`Error::Format`] when it is not a
    /// valid table, has no or an undecodable header, is big-endian or gives no positive shard
    /// count; and [`Error::Other`] listing every malformed entry (undecodable, partitioned,
    /// negative fields, a shard out of range, a size that does not match dtype and shape). Data
    /// shards are not opened here.
    pub fn open(path: &Path) -> Result<Bundle> {
        let prefix = prefix_of(path);
        let index = index_path(&prefix);
        let origin = index.display().to_string();
        let size = std::fs::metadata(&index).map_err(|e| Error::io(&origin, e))?.len();
        // An index holds one small entry per tensor (20 KB for this model); one of gigabytes is
        // not an index, and is refused before it is read into memory.
        if size > MAX_INDEX_BYTES {
            return Err(Error::format(
                &origin,
                format!("{size} bytes: larger than any checkpoint index ({MAX_INDEX_BYTES} at most); not an .index file?"),
            ));
        }
        let bytes = std::fs::read(&index).map_err(|e| Error::io(&origin, e))?;
        Self::from_index(&bytes, prefix, &origin)
    }

    /// Parse the bytes of an index file (`origin` names it in errors) for the checkpoint at
    /// `prefix`; the checks and errors of [`open`](Self::open).
    pub fn from_index(bytes: &[u8], prefix: PathBuf, origin: &str) -> Result<Bundle> {
        let origin = origin.to_string();
        let mut header: Option<BundleHeaderProto> = None;
        let mut entries = BTreeMap::new();
        let mut problems = Vec::new();
        for (key, value) in table::read_table(bytes, &origin)? {
            if key.is_empty() {
                header = Some(
                    BundleHeaderProto::decode(&value[..])
                        .map_err(|e| Error::format(&origin, format!("the bundle header does not decode: {e}")))?,
                );
                continue;
            }
            let key = match String::from_utf8(key) {
                Ok(k) => k,
                Err(e) => {
                    problems.push(format!("a key is not UTF-8: {:?}", String::from_utf8_lossy(e.as_bytes())));
                    continue;
                }
            };
            let e = match BundleEntryProto::decode(&value[..]) {
                Ok(e) => e,
                Err(err) => {
                    problems.push(format!("`{key}`: its entry does not decode ({err})"));
                    continue;
                }
            };
            if !e.slices.is_empty() {
                problems.push(format!("`{key}`: partitioned variables ({} slices) are not supported", e.slices.len()));
                continue;
            }
            let shape = match entry_shape(&key, e.shape.as_ref()) {
                Ok(s) => s,
                Err(p) => {
                    problems.push(p);
                    continue;
                }
            };
            let (Ok(shard), Ok(offset), Ok(size)) = (usize::try_from(e.shard_id), u64::try_from(e.offset), u64::try_from(e.size))
            else {
                problems.push(format!("`{key}`: negative shard, offset or size in its entry"));
                continue;
            };
            let entry = Entry {
                key: key.clone(),
                dtype: DataType::from_proto(e.dtype),
                shape,
                shard,
                offset,
                size,
                crc32c: unmask_crc(e.crc32c),
            };
            entries.insert(key, entry);
        }
        let header =
            header.ok_or_else(|| Error::format(&origin, "no bundle header (empty key): not a TensorFlow checkpoint index"))?;
        if header.endianness != 0 {
            return Err(Error::format(
                &origin,
                "the checkpoint was written big-endian; only little-endian bundles are supported",
            ));
        }
        let num_shards = usize::try_from(header.num_shards)
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| Error::format(&origin, format!("the header says {} data shards", header.num_shards)))?;
        for e in entries.values() {
            if e.shard >= num_shards {
                problems.push(format!("`{}`: in shard {}, but the bundle has {num_shards} shard(s)", e.key, e.shard));
            }
            if let Some(elem) = e.dtype.size() {
                let expect = e.shape.iter().try_fold(elem as u64, |acc, &d| acc.checked_mul(d as u64));
                if expect != Some(e.size) {
                    problems.push(format!(
                        "`{}`: {} bytes stored for {} of shape {:?} ({} bytes)",
                        e.key,
                        e.size,
                        e.dtype.name(),
                        e.shape,
                        expect.map_or("too many".to_string(), |b| b.to_string())
                    ));
                }
            }
        }
        if !problems.is_empty() {
            return Err(Error::other(
                origin,
                format!("{} malformed entr(y/ies):\n  - {}", problems.len(), problems.join("\n  - ")),
            ));
        }
        Ok(Bundle { prefix, num_shards, entries, shards: BTreeMap::new() })
    }

    /// The file of data shard `shard` of this bundle (see the free function [`shard_path`]).
    pub fn shard_path(&self, shard: usize) -> PathBuf {
        shard_path(&self.prefix, shard, self.num_shards)
    }

    /// Check that the shards holding `keys` exist and are long enough for their byte ranges;
    /// one `(shard, problem)` per bad shard, naming the file and the key it fails.
    pub fn check_shards<'a>(&self, keys: impl IntoIterator<Item = &'a str>) -> Vec<(usize, String)> {
        let mut need: BTreeMap<usize, (u64, &str)> = BTreeMap::new();
        for k in keys {
            if let Some(e) = self.entries.get(k) {
                let end = e.offset.saturating_add(e.size);
                let slot = need.entry(e.shard).or_insert((0, &e.key));
                if end > slot.0 {
                    *slot = (end, &e.key);
                }
            }
        }
        let mut problems = Vec::new();
        for (shard, (end, key)) in need {
            let path = self.shard_path(shard);
            match std::fs::metadata(&path) {
                Err(e) => problems.push((shard, format!("data shard {} is missing or unreadable ({e})", path.display()))),
                Ok(m) if m.len() < end => problems.push((
                    shard,
                    format!(
                        "data shard {} is too short: {} bytes, but `{key}` ends at byte {end} (truncated copy?)",
                        path.display(),
                        m.len()
                    ),
                )),
                Ok(_) => {}
            }
        }
        problems
    }

    /// Read one tensor's bytes (seeking within its shard) and verify its CRC32C. The shard is
    /// opened on first use and kept open.
    ///
    /// Returns [`Error::Tensor`] naming `key` when it is not in the index, the shard ends early
    /// or the CRC32C differs (corrupt data), and [`Error::Io`] when the shard cannot be opened
    /// or read.
    pub fn read(&mut self, key: &str) -> Result<Vec<u8>> {
        let e = self.entries.get(key).ok_or_else(|| Error::tensor(key, "not in the checkpoint"))?.clone();
        let path = self.shard_path(e.shard);
        let file = match self.shards.entry(e.shard) {
            std::collections::btree_map::Entry::Occupied(o) => o.into_mut(),
            std::collections::btree_map::Entry::Vacant(v) => {
                v.insert(File::open(&path).map_err(|err| Error::io(path.display(), err))?)
            }
        };
        read_entry(file, &e, &path.display().to_string())
    }
}

/// An index larger than this is refused unread (a real one holds ~100 bytes per tensor).
pub const MAX_INDEX_BYTES: u64 = 256 << 20;

/// Read entry `e`'s bytes from its data shard `shard` (named `origin` in errors) and verify
/// their CRC32C. The byte range must lie inside the shard, which is checked before anything is
/// allocated for it.
///
/// Returns [`Error::Tensor`] naming the key when the range is outside the shard (truncated?) or
/// the CRC32C differs (corrupt data), and [`Error::Io`] when the shard cannot be read.
pub fn read_entry<R: Read + Seek>(shard: &mut R, e: &Entry, origin: &str) -> Result<Vec<u8>> {
    let io = |err| Error::io(origin, err);
    let key = &e.key;
    let shard_len = shard.seek(SeekFrom::End(0)).map_err(io)?;
    let end = e.offset.checked_add(e.size).filter(|&end| end <= shard_len).ok_or_else(|| {
        Error::tensor(
            key,
            format!(
                "data shard {origin} holds {shard_len} bytes, but the tensor's {} bytes at offset {} end past it (truncated?)",
                e.size, e.offset
            ),
        )
    })?;
    let len = usize::try_from(end - e.offset).map_err(|_| Error::tensor(key, "too large for this machine"))?;
    shard.seek(SeekFrom::Start(e.offset)).map_err(io)?;
    let mut buf = Vec::new();
    buf.try_reserve_exact(len).map_err(|_| Error::tensor(key, format!("cannot allocate {len} bytes")))?;
    shard.take(e.size).read_to_end(&mut buf).map_err(io)?;
    if buf.len() != len {
        return Err(Error::tensor(key, format!("data shard {origin} ends after {} of its {len} bytes (truncated?)", buf.len())));
    }
    let actual = crc32c::crc32c(&buf);
    if actual != e.crc32c {
        return Err(Error::tensor(
            key,
            format!("CRC32C mismatch in {origin}: stored {:#010x}, computed {actual:#010x} (corrupt data)", e.crc32c),
        ));
    }
    Ok(buf)
}

/// One tensor to write with [`write_bundle`].
pub struct NewTensor<'a> {
    /// The tensor's key in the index.
    pub key: &'a str,
    /// The element type recorded in its entry.
    pub dtype: DataType,
    /// The dimensions recorded in its entry.
    pub shape: &'a [usize],
    /// Little-endian bytes (for `DT_STRING`, any bytes: the writer does not check them).
    pub bytes: &'a [u8],
}

/// Write a bundle of `num_shards` shards (tensors dealt round-robin in key order), as
/// TensorFlow's `BundleWriter` lays it out. Used by the tests to make checkpoints with known
/// defects and by anyone who wants to hand weights back to TensorFlow.
///
/// Writes `PREFIX.index` and `PREFIX.data-NNNNN-of-MMMMM`; returns [`Error::Io`] when a file
/// cannot be written. The bytes are not checked against dtype and shape.
///
/// # Panics
/// If `num_shards` is 0.
///
/// ```
/// use strajnet::weights::tf_import::bundle::{write_bundle, Bundle, NewTensor};
/// use strajnet::weights::tf_import::proto::DataType;
/// let dir = std::env::temp_dir().join(format!("strajnet-doc-bundle-{}", std::process::id()));
/// std::fs::create_dir_all(&dir)?;
/// let prefix = dir.join("model.tf");
/// let bytes: Vec<u8> = [1.0f32, 2.0, 3.0].iter().flat_map(|v| v.to_le_bytes()).collect();
/// let t = NewTensor { key: "dense/kernel/.ATTRIBUTES/VARIABLE_VALUE", dtype: DataType::Float, shape: &[3], bytes: &bytes };
/// write_bundle(&prefix, &[t], 1)?;
/// let mut b = Bundle::open(&dir.join("model.tf.index"))?;
/// assert_eq!(b.entries["dense/kernel/.ATTRIBUTES/VARIABLE_VALUE"].shape, vec![3]);
/// assert_eq!(b.read("dense/kernel/.ATTRIBUTES/VARIABLE_VALUE")?, bytes);
/// std::fs::remove_dir_all(&dir)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn write_bundle(prefix: &Path, tensors: &[NewTensor], num_shards: usize) -> Result<()> {
    assert!(num_shards > 0, "write_bundle: at least one shard");
    let mut sorted: Vec<&NewTensor> = tensors.iter().collect();
    sorted.sort_by_key(|t| t.key);
    let mut shards: Vec<Vec<u8>> = vec![Vec::new(); num_shards];
    let header = BundleHeaderProto {
        num_shards: num_shards as i32,
        endianness: 0,
        version: Some(VersionDef { producer: 1, min_consumer: 0, bad_consumers: vec![] }),
    };
    let mut index = vec![(Vec::new(), header.encode_to_vec())];
    for (i, t) in sorted.iter().enumerate() {
        let shard = i % num_shards;
        let data = &mut shards[shard];
        let entry = BundleEntryProto {
            dtype: t.dtype.to_proto(),
            shape: Some(TensorShapeProto {
                dim: t.shape.iter().map(|&d| Dim { size: d as i64, name: String::new() }).collect(),
                unknown_rank: false,
            }),
            shard_id: shard as i32,
            offset: data.len() as i64,
            size: t.bytes.len() as i64,
            crc32c: mask_crc(crc32c::crc32c(t.bytes)),
            slices: vec![],
        };
        data.extend_from_slice(t.bytes);
        index.push((t.key.as_bytes().to_vec(), entry.encode_to_vec()));
    }
    let index_file = index_path(prefix);
    // The shards first, the index last: a checkpoint whose index exists is complete.
    for (s, data) in shards.iter().enumerate() {
        crate::atomic::write(shard_path(prefix, s, num_shards), data)?;
    }
    crate::atomic::write(&index_file, table::write_table(&index))
}
