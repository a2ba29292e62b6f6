//! Every file strajnet writes goes through [`AtomicFile`]: the bytes go to a temporary name in
//! the destination's directory, are flushed to disk (`fsync`) and only then renamed over the
//! final name, so a kill, a crash or a full disk at any moment leaves either the old file or
//! the complete new one, never a truncated file under the final name.
//!
//! A failure (a full disk, a directory without write permission, ...) is an [`Error::Io`]
//! naming the final path once, and the temporary file is removed. A process killed with
//! SIGKILL cannot remove it: what it leaves is a hidden `.NAME.tmp-PID-N` file, never `NAME`.
//!
//! ```
//! use std::io::Write;
//! use strajnet::atomic::AtomicFile;
//! let dir = std::env::temp_dir().join(format!("strajnet-doc-atomic-{}", std::process::id()));
//! let path = dir.join("out.txt");
//! let mut f = AtomicFile::create(&path)?;
//! f.write_all(b"hello").map_err(|e| f.error(e))?;
//! assert!(!path.exists()); // nothing under the final name until commit
//! f.commit()?;
//! assert_eq!(std::fs::read(&path).unwrap(), b"hello");
//! strajnet::atomic::write(&path, b"new")?; // replaces it, atomically
//! assert_eq!(std::fs::read(&path).unwrap(), b"new");
//! # std::fs::remove_dir_all(&dir).unwrap();
//! # Ok::<(), strajnet::Error>(())
//! ```

use crate::error::{Error, Result};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Distinguishes the temporary files of one process (several threads may write at once).
static NEXT_TMP: AtomicU64 = AtomicU64::new(0);

/// A file being written under a temporary name beside `path`; [`commit`](Self::commit) moves it
/// into place. Dropped without a commit, it removes its temporary file (unless it was made
/// with [`AtomicFile::resumable`]).
///
/// It writes through a 1 MiB buffer and implements [`Write`] and [`Seek`]; map the I/O errors
/// of those calls with [`error`](Self::error) so that they name the final path.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    out: Option<BufWriter<File>>,
    /// Remove the temporary file when dropped without a commit.
    remove_on_drop: bool,
}

impl std::fmt::Debug for AtomicFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AtomicFile").field("path", &self.path).field("tmp", &self.tmp).finish()
    }
}

/// The parent directory of `path` (`.` for a bare file name), created if missing.
fn ensure_parent(path: &Path) -> Result<PathBuf> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(dir.display(), e))?;
    Ok(dir)
}

fn file_name(path: &Path) -> Result<String> {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| Error::io(path.display(), std::io::Error::other("not a file name")))
}

impl AtomicFile {
    /// Start writing `path` (missing parent directories are created). The temporary file is
    /// `.NAME.tmp-PID-N` in the same directory, so the final rename never crosses file systems.
    ///
    /// Returns [`Error::Io`] naming `path` when the directory cannot be created or written.
    pub fn create(path: impl AsRef<Path>) -> Result<AtomicFile> {
        let path = path.as_ref();
        let dir = ensure_parent(path)?;
        let n = NEXT_TMP.fetch_add(1, Ordering::Relaxed);
        let tmp = dir.join(format!(".{}.tmp-{}-{n}", file_name(path)?, std::process::id()));
        let file = File::create(&tmp).map_err(|e| Error::io(path.display(), e))?;
        Ok(AtomicFile { path: path.to_path_buf(), tmp, out: Some(BufWriter::with_capacity(1 << 20, file)), remove_on_drop: true })
    }

    /// Write `path` through the fixed temporary name `tmp` (in the same directory), kept when
    /// dropped without a commit, so that a later process can continue it: `keep` bytes of an
    /// existing `tmp` are kept (the file is cut there and written on from its end), `None`
    /// starts it anew. For outputs that a resumed run appends to (a submission shard).
    ///
    /// Returns [`Error::Io`] naming `tmp` when it cannot be opened, or is shorter than `keep`.
    pub fn resumable(path: &Path, tmp: &Path, keep: Option<u64>) -> Result<AtomicFile> {
        ensure_parent(path)?;
        let io = |e| Error::io(tmp.display(), e);
        let mut file = match keep {
            None => File::create(tmp).map_err(io)?,
            Some(len) => {
                let file = std::fs::OpenOptions::new().read(true).write(true).open(tmp).map_err(io)?;
                let have = file.metadata().map_err(io)?.len();
                if have < len {
                    return Err(io(std::io::Error::other(format!(
                        "holds {have} bytes, fewer than the {len} recorded as written (not the file of that run?)"
                    ))));
                }
                file.set_len(len).map_err(io)?;
                file
            }
        };
        file.seek(SeekFrom::End(0)).map_err(io)?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp: tmp.to_path_buf(),
            out: Some(BufWriter::with_capacity(1 << 20, file)),
            remove_on_drop: false,
        })
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The temporary path the bytes go to until the commit.
    pub fn temp_path(&self) -> &Path {
        &self.tmp
    }

    /// An I/O error of this file as [`Error::Io`] naming the final path.
    pub fn error(&self, cause: std::io::Error) -> Error {
        Error::io(self.path.display(), cause)
    }

    fn out(&mut self) -> &mut BufWriter<File> {
        self.out.as_mut().expect("the file is open until commit")
    }

    /// The file itself (buffered bytes flushed first), for `set_len` and the like.
    pub fn file_mut(&mut self) -> Result<&mut File> {
        self.out().flush().map_err(|e| Error::io(self.path.display(), e))?;
        Ok(self.out().get_mut())
    }

    /// Flush the buffer and `fsync` the temporary file, without moving it: after this, the
    /// bytes written so far survive a kill or a power cut (for a resumable file's checkpoint).
    /// Returns the temporary file's length.
    pub fn sync(&mut self) -> Result<u64> {
        let file = self.file_mut()?;
        let synced = file.sync_data().and_then(|_| file.stream_position());
        synced.map_err(|e| Error::io(self.path.display(), e))
    }

    /// Flush, `fsync`, rename over the final path and `fsync` the directory (so that the
    /// rename itself is durable). Returns the final path.
    ///
    /// Returns [`Error::Io`] naming the final path (the temporary file is removed then).
    pub fn commit(mut self) -> Result<PathBuf> {
        let out = self.out.take().expect("the file is open until commit");
        let done = out.into_inner().map_err(|e| e.into_error()).and_then(|f| f.sync_all());
        let done = done.and_then(|_| std::fs::rename(&self.tmp, &self.path));
        if let Err(e) = done {
            let _ = std::fs::remove_file(&self.tmp);
            self.remove_on_drop = false;
            return Err(Error::io(self.path.display(), e));
        }
        self.remove_on_drop = false;
        // Best effort: a directory that cannot be opened or synced (some network file systems)
        // still has the renamed file.
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            let _ = File::open(dir).and_then(|d| d.sync_all());
        }
        Ok(std::mem::take(&mut self.path))
    }

    /// Remove the temporary file now (also for a resumable file): nothing is left behind.
    pub fn discard(mut self) {
        self.out = None;
        let _ = std::fs::remove_file(&self.tmp);
        self.remove_on_drop = false;
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out().write(buf)
    }
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.out().write_all(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out().flush()
    }
}

impl Seek for AtomicFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.out().seek(pos)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.remove_on_drop {
            self.out = None;
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Write `bytes` to `path` atomically (see the module documentation); missing parent
/// directories are created. Returns [`Error::Io`] naming `path`.
pub fn write(path: impl AsRef<Path>, bytes: impl AsRef<[u8]>) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes.as_ref()).map_err(|e| f.error(e))?;
    f.commit().map(drop)
}

/// Write `path` atomically through a gzip encoder (level 6): `fill` writes the uncompressed
/// bytes. Returns [`Error::Io`] naming `path` (for `fill`'s I/O errors too).
pub fn write_gz(path: impl AsRef<Path>, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<()> {
    let f = AtomicFile::create(path)?;
    let path = f.path().to_path_buf();
    let mut gz = flate2::write::GzEncoder::new(f, flate2::Compression::new(6));
    fill(&mut gz).map_err(|e| Error::io(path.display(), e))?;
    let f = gz.finish().map_err(|e| Error::io(path.display(), e))?;
    f.commit().map(drop)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("strajnet-atomic-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn listing(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        v.sort();
        v
    }

    #[test]
    fn dropped_without_commit_leaves_the_old_file() {
        let d = dir("drop");
        let p = d.join("x.bin");
        write(&p, b"old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(&[7u8; 3 << 20]).unwrap();
            assert_eq!(listing(&d).len(), 2, "the temporary file sits beside the old one");
        }
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(listing(&d), ["x.bin"]);
        let _ = std::fs::remove_dir_all(d);
    }

    #[test]
    fn resumable_keeps_what_was_synced() {
        let d = dir("resume");
        let (p, tmp) = (d.join("shard.bin"), d.join(".shard.bin.partial"));
        let mut f = AtomicFile::resumable(&p, &tmp, None).unwrap();
        f.write_all(b"abc").unwrap();
        assert_eq!(f.sync().unwrap(), 3);
        f.write_all(b"unsynced tail").unwrap();
        f.flush().unwrap();
        drop(f); // as if killed after the checkpoint: the temporary file stays
        let mut f = AtomicFile::resumable(&p, &tmp, Some(3)).unwrap();
        f.write_all(b"def").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"abcdef");
        assert_eq!(listing(&d), ["shard.bin"]);
        // A temporary file shorter than the checkpoint says is refused, naming it.
        std::fs::write(&tmp, b"ab").unwrap();
        let e = AtomicFile::resumable(&p, &tmp, Some(3)).unwrap_err();
        assert!(matches!(&e, Error::Io { path, .. } if path.ends_with(".shard.bin.partial")), "{e}");
        let _ = std::fs::remove_dir_all(d);
    }

    #[test]
    fn gz_round_trip() {
        let d = dir("gz");
        let p = d.join("t.gz");
        write_gz(&p, |w| w.write_all(b"payload")).unwrap();
        let mut out = Vec::new();
        std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(File::open(&p).unwrap()), &mut out).unwrap();
        assert_eq!(out, b"payload");
        let _ = std::fs::remove_dir_all(d);
    }
}
