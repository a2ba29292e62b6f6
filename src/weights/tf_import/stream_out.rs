//! A safetensors writer that takes one tensor at a time, so an import never holds more than one
//! tensor in memory. (`TensorWriter` collects everything first; fine for outputs, not for a
//! checkpoint larger than memory.)
//!
//! The header (names, dtypes, shapes, byte ranges, metadata) is known before any data is read,
//! so it is written first; the tensors then follow in header order. The file is written under a
//! temporary name and renamed at [`StreamWriter::finish`] ([`crate::atomic`]), so a failed
//! import leaves nothing that looks like a weights file.

use crate::atomic::AtomicFile;
use crate::error::{Error, Result};
use safetensors::tensor::{Metadata, TensorInfo};
use safetensors::Dtype;
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Bytes per element of the dtypes an import writes.
fn dtype_size(d: Dtype) -> usize {
    match d {
        Dtype::F64 | Dtype::I64 | Dtype::U64 => 8,
        Dtype::F32 | Dtype::I32 | Dtype::U32 => 4,
        Dtype::F16 | Dtype::BF16 | Dtype::I16 | Dtype::U16 => 2,
        _ => 1,
    }
}

enum Out {
    Plain(AtomicFile),
    Gz(flate2::write::GzEncoder<AtomicFile>),
}

impl Out {
    fn write_all(&mut self, b: &[u8]) -> std::io::Result<()> {
        match self {
            Out::Plain(w) => w.write_all(b),
            Out::Gz(w) => w.write_all(b),
        }
    }
    /// Finish the stream and move the file into place.
    fn commit(self, path: &Path) -> Result<PathBuf> {
        let file = match self {
            Out::Plain(w) => w,
            Out::Gz(w) => w.finish().map_err(|e| Error::io(path.display(), e))?,
        };
        file.commit()
    }
}

/// A safetensors file being written one tensor at a time, under a temporary name (see
/// [`crate::atomic`]) until [`finish`](Self::finish) moves it to `PATH`.
///
/// Dropping it without `finish` (or [`abandon`](Self::abandon)) removes the temporary file.
pub struct StreamWriter {
    path: PathBuf,
    out: Out,
    /// (name, byte length) in the order the data must come.
    expected: Vec<(String, usize)>,
    next: usize,
}

impl StreamWriter {
    /// Write the header for `tensors` (`(name, dtype, shape)`, in this order) and `metadata`;
    /// `path` ending in `.gz` is gzip-compressed. Missing parent directories are created.
    ///
    /// Returns [`Error::Format`] when the header cannot be built and [`Error::Io`] when the
    /// file cannot be created or written.
    pub fn create(path: &Path, tensors: &[(String, Dtype, Vec<usize>)], metadata: HashMap<String, String>) -> Result<Self> {
        let mut offset = 0;
        let mut infos = Vec::with_capacity(tensors.len());
        let mut expected = Vec::with_capacity(tensors.len());
        for (name, dtype, shape) in tensors {
            let n = shape.iter().product::<usize>() * dtype_size(*dtype);
            infos.push((name.clone(), TensorInfo { dtype: *dtype, shape: shape.clone(), data_offsets: (offset, offset + n) }));
            expected.push((name.clone(), n));
            offset += n;
        }
        let meta = Metadata::new(if metadata.is_empty() { None } else { Some(metadata) }, infos)
            .map_err(|e| Error::format(path.display(), format!("safetensors header: {e}")))?;
        let mut header = serde_json::to_vec(&meta).map_err(|e| Error::format(path.display(), e))?;
        header.resize(header.len().next_multiple_of(8), b' ');

        let file = AtomicFile::create(path)?;
        let mut out = if path.extension().is_some_and(|e| e == "gz") {
            Out::Gz(flate2::write::GzEncoder::new(file, flate2::Compression::new(6)))
        } else {
            Out::Plain(file)
        };
        let io = |e| Error::io(path.display(), e);
        out.write_all(&(header.len() as u64).to_le_bytes()).map_err(io)?;
        out.write_all(&header).map_err(io)?;
        Ok(StreamWriter { path: path.to_path_buf(), out, expected, next: 0 })
    }

    /// The next tensor's bytes; names must come in the order given to [`create`](Self::create).
    ///
    /// Returns [`Error::Tensor`] naming `name` when it is not the next tensor of the header, its
    /// byte length is not the header's, or every tensor has been written already; [`Error::Io`]
    /// when writing fails.
    pub fn write(&mut self, name: &str, bytes: &[u8]) -> Result<()> {
        let (want, len) =
            self.expected.get(self.next).ok_or_else(|| Error::tensor(name, "written after the last tensor of the header"))?;
        if want != name || *len != bytes.len() {
            return Err(Error::tensor(
                name,
                format!("out of order or wrong size for the header (expected `{want}`, {len} bytes; got {} bytes)", bytes.len()),
            ));
        }
        self.out.write_all(bytes).map_err(|e| Error::io(self.path.display(), e))?;
        self.next += 1;
        Ok(())
    }

    /// Flush and move the file into place (all tensors must have been written); returns the
    /// final path.
    ///
    /// Returns [`Error::Tensor`] naming the first tensor never written (the partial file is
    /// removed), and [`Error::Io`] when flushing or renaming fails.
    pub fn finish(self) -> Result<PathBuf> {
        if self.next != self.expected.len() {
            let missing = self.expected[self.next].0.clone();
            self.abandon();
            return Err(Error::tensor(missing, "never written"));
        }
        let StreamWriter { path, out, .. } = self;
        out.commit(&path)
    }

    /// Remove the partial file (after an error).
    pub fn abandon(self) {
        drop(self); // the temporary file goes with it
    }
}
