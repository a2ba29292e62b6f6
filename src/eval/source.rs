//! Where the records of one shard come from: the deterministic assignment of files (or of
//! every n-th record of a shared file) to shards, and readers that count the bytes they read
//! and skip other shards' payloads without reading them.
//!
//! **The assignment** ([`plan`]) depends only on the files' sizes and the number of shards N:
//! - at least as many files as shards: whole files, balanced by size (largest first, each to
//!   the shard with the fewest bytes so far; ties go to the shard with fewer files, then the
//!   lower index). Every byte of every file is read by exactly one process.
//! - fewer files than shards: every file gets at least one shard and the remaining shards go,
//!   one at a time, to the file with the most bytes per shard (ties: the lower file index);
//!   a file's shards are consecutive. The `n` shards of a file take its records `j, j + n,
//!   j + 2n, ...` (`j` = 0..n); each reads every record's 12-byte header and, in a plain file,
//!   seeks over the payloads of the others. A gzip stream cannot be seeked: each of its
//!   shards decompresses the whole file.

use crate::error::{Error, Result};
use crate::scene::tfrecord::{self, Record, TfRecordError};
use serde::{Deserialize, Serialize};
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Shard `index` of `count` (`0 <= index < count`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard's index `K`.
    pub index: usize,
    /// The shard count `N`.
    pub count: usize,
}

impl Shard {
    /// The whole run in one process.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parse `K/N`.
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = |why: &str| Error::other(format!("--shard `{s}`"), why);
        let (k, n) = s.split_once('/').ok_or_else(|| bad("expected K/N, e.g. 3/16"))?;
        let k: usize = k.trim().parse().map_err(|_| bad("K is not a number"))?;
        let n: usize = n.trim().parse().map_err(|_| bad("N is not a number"))?;
        if n == 0 || k >= n {
            return Err(bad("need 0 <= K < N"));
        }
        Ok(Shard { index: k, count: n })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The part of one file a shard reads: records `slot, slot + sharers, ...` of file `file`
/// (every record when `sharers` is 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileShare {
    /// Index into the run's file list.
    pub file: usize,
    /// How many shards share the file (1: this shard reads all of it).
    pub sharers: usize,
    /// Which of the sharers this is (`0..sharers`): it takes records `slot, slot + sharers, ...`.
    pub slot: usize,
}

impl FileShare {
    /// Whether record `record` (0-based index in the file) belongs to this share.
    pub fn takes(&self, record: usize) -> bool {
        record % self.sharers == self.slot
    }
}

/// Every shard's file shares (in file order), by the rules of the module documentation.
pub fn plan(sizes: &[u64], shards: usize) -> Vec<Vec<FileShare>> {
    let shards = shards.max(1);
    let mut out = vec![Vec::new(); shards];
    if sizes.is_empty() {
        return out;
    }
    if sizes.len() >= shards {
        let mut order: Vec<usize> = (0..sizes.len()).collect();
        order.sort_by(|&a, &b| sizes[b].cmp(&sizes[a]).then(a.cmp(&b)));
        let mut load = vec![(0u64, 0usize); shards];
        for f in order {
            let s = (0..shards).min_by_key(|&s| (load[s].0, load[s].1, s)).expect("shards");
            load[s] = (load[s].0 + sizes[f], load[s].1 + 1);
            out[s].push(FileShare { file: f, sharers: 1, slot: 0 });
        }
        for shares in &mut out {
            shares.sort_by_key(|s| s.file);
        }
    } else {
        let mut n = vec![1u64; sizes.len()];
        for _ in sizes.len()..shards {
            // The file with the most bytes per shard: a / n_a > b / n_b, compared exactly.
            let f = (0..sizes.len())
                .reduce(|a, b| if (sizes[b] as u128) * (n[a] as u128) > (sizes[a] as u128) * (n[b] as u128) { b } else { a })
                .expect("files");
            n[f] += 1;
        }
        let mut s = 0;
        for (f, &k) in n.iter().enumerate() {
            for slot in 0..k as usize {
                out[s].push(FileShare { file: f, sharers: k as usize, slot });
                s += 1;
            }
        }
    }
    out
}

/// A reader that adds the bytes it returns to a shared counter.
pub struct CountingReader<R> {
    inner: R,
    count: Arc<AtomicU64>,
}

impl<R> CountingReader<R> {
    /// Wrap `inner`; every byte read is added to `count`.
    pub fn new(inner: R, count: Arc<AtomicU64>) -> Self {
        CountingReader { inner, count }
    }
}

impl<R: Read> Read for CountingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

impl<R: Seek> Seek for CountingReader<R> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

/// Is the file a gzip stream (rather than a plain TFRecord file)? [`tfrecord::is_gzip`] of its
/// first 12 bytes, the rule [`tfrecord::maybe_gunzip`] decompresses by.
fn is_gzip(path: &Path) -> Result<bool> {
    let f = std::fs::File::open(path).map_err(|e| Error::io(path.display(), e))?;
    let mut head = Vec::with_capacity(12);
    f.take(12).read_to_end(&mut head).map_err(|e| Error::io(path.display(), e))?;
    Ok(tfrecord::is_gzip(&head))
}

enum Kind {
    /// A plain file: other shards' records are seeked over.
    Plain(tfrecord::RecordReader<CountingReader<std::fs::File>>),
    Gzip(tfrecord::RecordReader<Box<dyn Read>>),
}

/// The records of one [`FileShare`], in file order: its own records decoded from the
/// framing, the others' skipped (seeked over in plain files, read through in gzip ones).
pub struct ShareReader {
    kind: Kind,
    share: FileShare,
    /// Bytes read from this file so far (compressed bytes for gzip).
    read: Arc<AtomicU64>,
    gzip: bool,
    done: bool,
    /// Records walked so far (taken or skipped).
    seen: usize,
}

impl ShareReader {
    /// Open `path` (plain or gzip TFRecord) to read the records of `share`.
    pub fn open(path: &Path, share: FileShare) -> Result<ShareReader> {
        let read = Arc::new(AtomicU64::new(0));
        let gzip = is_gzip(path)?;
        let file = std::fs::File::open(path).map_err(|e| Error::io(path.display(), e))?;
        let file = CountingReader::new(file, read.clone());
        let origin = path.display().to_string();
        let kind = if gzip {
            let inner = tfrecord::maybe_gunzip(BufReader::with_capacity(1 << 16, file)).map_err(|e| Error::io(&origin, e))?;
            Kind::Gzip(tfrecord::RecordReader::new(inner, origin))
        } else {
            Kind::Plain(tfrecord::RecordReader::new(file, origin))
        };
        Ok(ShareReader { kind, share, read, gzip, done: false, seen: 0 })
    }

    /// Whether the file is gzip-compressed.
    pub fn is_gzip(&self) -> bool {
        self.gzip
    }

    /// Bytes read from the file so far (compressed bytes for gzip).
    pub fn bytes_read(&self) -> u64 {
        self.read.load(Ordering::Relaxed)
    }

    /// How far into the file the reader is, in file bytes (for progress).
    pub fn position(&self) -> u64 {
        match &self.kind {
            Kind::Plain(p) => p.offset(),
            Kind::Gzip(_) => self.bytes_read(),
        }
    }

    /// One record of the file: `Some(Ok(Some(record)))` when this share takes it,
    /// `Some(Ok(None))` when it is another shard's (skipped), `None` at the end.
    fn step(&mut self, take: bool) -> Option<std::result::Result<Option<Record>, TfRecordError>> {
        if self.done {
            return None;
        }
        let share = self.share;
        let item = match &mut self.kind {
            // Another shard's record: its owner reads and checks it.
            Kind::Plain(p) => p.next_or_skip(|i| take && share.takes(i), |f, n| f.seek(SeekFrom::Current(n as i64)).map(drop)),
            Kind::Gzip(r) => r.next().map(|rec| rec.map(|rec| (take && share.takes(rec.index)).then_some(rec))),
        };
        match item {
            Some(Ok(_)) => self.seen += 1,
            _ => self.done = true,
        }
        item
    }

    /// Records of the file walked so far (this share's and the others').
    pub fn records_seen(&self) -> usize {
        self.seen
    }

    /// Walk over up to `n` of this share's records (and the others' between them) without
    /// reading their payloads where the file can seek; returns how many of this share's were
    /// passed (fewer than `n` only at the end of the file). For a resumed run.
    pub fn skip_own(&mut self, n: usize) -> Result<usize> {
        let mut skipped = 0;
        while skipped < n {
            let index = self.seen;
            match self.step(false) {
                None => break,
                Some(Err(e)) => return Err(e.into()),
                Some(Ok(_)) => skipped += usize::from(self.share.takes(index)),
            }
        }
        Ok(skipped)
    }

    /// The next record of this share, skipping the others'.
    pub fn next_record(&mut self) -> Option<std::result::Result<Record, TfRecordError>> {
        loop {
            match self.step(true)? {
                Err(e) => return Some(Err(e)),
                Ok(None) => continue,
                Ok(Some(rec)) => return Some(Ok(rec)),
            }
        }
    }
}

/// Count the records of a file, stopping at `up_to`, by walking its framing: headers only in a
/// plain file, read through in a gzip one. The bytes read are added to `read`.
pub fn count_records(path: &Path, up_to: usize, read: &AtomicU64) -> Result<usize> {
    let mut r = ShareReader::open(path, FileShare { file: 0, sharers: 1, slot: 0 })?;
    let mut n = 0;
    let result = loop {
        if n >= up_to {
            break Ok(n);
        }
        match r.step(false) {
            None => break Ok(n),
            Some(Err(e)) => break Err(Error::from(e)),
            Some(Ok(_)) => n += 1,
        }
    };
    read.fetch_add(r.bytes_read(), Ordering::Relaxed);
    result
}

/// The sizes of the files, in bytes on disk.
pub fn file_sizes(files: &[PathBuf]) -> Result<Vec<u64>> {
    files.iter().map(|p| std::fs::metadata(p).map(|m| m.len()).map_err(|e| Error::io(p.display(), e))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_files_balanced_by_size() {
        let p = plan(&[10, 50, 20, 30, 40], 2);
        // 50 -> 0, 40 -> 1, 30 -> 1 (40 < 50), 20 -> 0 (50 < 70), 10 -> 0 (70 = 70, fewer files... 0 has 2, 1 has 2 -> lower index)
        let files = |s: usize| p[s].iter().map(|f| f.file).collect::<Vec<_>>();
        assert_eq!(files(0), [0, 1, 2]);
        assert_eq!(files(1), [3, 4]);
        assert!(p.iter().flatten().all(|f| f.sharers == 1 && f.slot == 0));
        // Every file exactly once, whatever N <= M.
        for n in 1..=5 {
            let p = plan(&[10, 50, 20, 30, 40], n);
            let mut all: Vec<usize> = p.iter().flatten().map(|f| f.file).collect();
            all.sort();
            assert_eq!(all, [0, 1, 2, 3, 4], "{n} shards");
            assert!(p.iter().all(|s| !s.is_empty()));
        }
    }

    #[test]
    fn shared_files_split_by_records() {
        let p = plan(&[100, 10, 90], 5);
        // 1 each, then 100/1 -> file 0 (2), then 90/1 > 100/2 -> file 2 (2).
        let shares: Vec<(usize, usize, usize)> = p.iter().map(|s| (s[0].file, s[0].sharers, s[0].slot)).collect();
        assert_eq!(shares, [(0, 2, 0), (0, 2, 1), (1, 1, 0), (2, 2, 0), (2, 2, 1)]);
        // Each record of each file is taken by exactly one shard.
        for f in 0..3 {
            for r in 0..20 {
                let takers = p.iter().flatten().filter(|s| s.file == f && s.takes(r)).count();
                assert_eq!(takers, 1);
            }
        }
    }

    #[test]
    fn shard_parsing() {
        assert_eq!(Shard::parse("3/16").unwrap(), Shard { index: 3, count: 16 });
        assert!(Shard::parse("2/2").unwrap_err().to_string().contains("need 0 <= K < N"));
        assert!(Shard::parse("x").unwrap_err().to_string().contains("expected K/N"));
    }
}
