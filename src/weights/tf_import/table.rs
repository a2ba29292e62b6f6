//! The LevelDB table format, as TensorFlow uses it for a checkpoint's `.index` file.
//!
//! A table is a sorted list of key/value pairs stored as:
//!
//! ```text
//! [data block 0] ... [data block N-1] [meta-index block] [index block] [footer: 48 bytes]
//! ```
//!
//! * The footer holds two block handles (meta-index, index), each `varint64 offset, varint64
//!   size`, zero-padded to 40 bytes, then the magic `0xdb4775248b80fb57` as fixed64 LE.
//! * Every block is followed by a 5-byte trailer: a compression type byte (0 = none; TF bundles
//!   never compress their index) and the *masked* CRC32C of the block contents plus that byte.
//! * A block is a run of prefix-compressed entries `varint32 shared, varint32 non_shared,
//!   varint32 value_len, key[shared..], value`, then `u32 restart[num_restarts]` and
//!   `u32 num_restarts` (restart points store full keys; a reader that scans linearly only needs
//!   them to find where the entries end).
//! * The index block maps a key >= the last key of each data block to that block's handle.
//!
//! The index of a checkpoint is small (one entry per tensor), so [`read_table`] returns every
//! entry at once. [`write_table`] writes the same format; the bundle tests use it to build
//! checkpoints with chosen defects, and it keeps the reader honest.

use crate::error::{Error, Result};

/// `kTableMagicNumber` of LevelDB / TensorFlow tables.
pub const TABLE_MAGIC: u64 = 0xdb47_7524_8b80_fb57;
/// Footer: two handles (at most 10+10 bytes each) padded to 40 bytes, then the 8-byte magic.
pub const FOOTER_LEN: usize = 48;
/// Compression type byte + masked CRC32C.
pub const BLOCK_TRAILER_LEN: usize = 5;

/// CRC32C masking used by LevelDB and TensorFlow (block trailers, bundle entries): stored CRCs
/// are rotated and offset so that a CRC of data that itself holds CRCs stays well distributed.
pub fn mask_crc(crc: u32) -> u32 {
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// The inverse of [`mask_crc`]: the plain CRC32C of a stored (masked) one.
pub fn unmask_crc(masked: u32) -> u32 {
    masked.wrapping_sub(0xa282_ead8).rotate_left(15)
}

/// Where a block lies in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockHandle {
    /// Byte offset of the block's first byte in the file.
    pub offset: u64,
    /// Length of the block's contents in bytes, without its 5-byte trailer.
    pub size: u64,
}

/// A cursor over a byte slice that turns every overrun into a format error.
struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
    origin: &'a str,
    what: &'a str,
}

impl<'a> Cursor<'a> {
    fn new(bytes: &'a [u8], origin: &'a str, what: &'a str) -> Self {
        Cursor { bytes, pos: 0, origin, what }
    }
    fn err(&self, detail: impl std::fmt::Display) -> Error {
        Error::format(self.origin, format!("{}: {detail} (at byte {})", self.what, self.pos))
    }
    fn varint(&mut self, max_bits: u32) -> Result<u64> {
        let mut v: u64 = 0;
        let mut shift = 0;
        loop {
            let b = *self.bytes.get(self.pos).ok_or_else(|| self.err("truncated varint"))?;
            self.pos += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                break;
            }
            shift += 7;
            if shift >= max_bits {
                return Err(self.err("varint too long"));
            }
        }
        if max_bits < 64 && v >> max_bits != 0 {
            return Err(self.err("varint out of range"));
        }
        Ok(v)
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| self.err(format!("needs {n} more bytes, only {} left", self.bytes.len() - self.pos)))?;
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn handle(&mut self) -> Result<BlockHandle> {
        Ok(BlockHandle { offset: self.varint(64)?, size: self.varint(64)? })
    }
}

/// Every key/value pair of a table held in `file` (the whole `.index` file), in key order.
/// `origin` names the file in errors.
///
/// Returns [`Error::Format`] when the file is truncated, its footer magic is wrong, a block
/// lies outside the file, fails its checksum, is compressed, or its entries do not decode, and
/// when keys are out of order.
pub fn read_table(file: &[u8], origin: &str) -> Result<Vec<(Vec<u8>, Vec<u8>)>> {
    if file.len() < FOOTER_LEN {
        return Err(Error::format(
            origin,
            format!("truncated table: {} bytes, shorter than the {FOOTER_LEN}-byte footer", file.len()),
        ));
    }
    let footer = &file[file.len() - FOOTER_LEN..];
    let magic = u64::from_le_bytes(footer[40..48].try_into().expect("8 bytes"));
    if magic != TABLE_MAGIC {
        return Err(Error::format(
            origin,
            format!(
                "not a TensorFlow checkpoint index (LevelDB table): footer magic {magic:#018x}, expected {TABLE_MAGIC:#018x} (truncated or not an .index file?)"
            ),
        ));
    }
    let mut cur = Cursor::new(&footer[..40], origin, "footer");
    let _metaindex = cur.handle()?;
    let index = cur.handle()?;

    let index_block = block(file, index, origin, "index block")?;
    let mut entries = Vec::new();
    let mut previous_last: Option<Vec<u8>> = None;
    for (n, (_, handle_bytes)) in block_entries(index_block, origin, "index block")?.into_iter().enumerate() {
        let what = format!("index entry {n}");
        let mut c = Cursor::new(&handle_bytes, origin, &what);
        let handle = c.handle()?;
        let data = block(file, handle, origin, &format!("data block {n}"))?;
        for (k, v) in block_entries(data, origin, &format!("data block {n}"))? {
            if previous_last.as_ref().is_some_and(|p| *p >= k) {
                return Err(Error::format(origin, format!("data block {n}: keys out of order")));
            }
            previous_last = Some(k.clone());
            entries.push((k, v));
        }
    }
    Ok(entries)
}

/// The contents of one block, its trailer checked.
fn block<'a>(file: &'a [u8], h: BlockHandle, origin: &str, what: &str) -> Result<&'a [u8]> {
    let end = h
        .offset
        .checked_add(h.size)
        .and_then(|e| e.checked_add(BLOCK_TRAILER_LEN as u64))
        .filter(|&e| e <= (file.len() - FOOTER_LEN) as u64)
        .ok_or_else(|| {
            Error::format(
                origin,
                format!("{what} (offset {}, size {}) lies outside the file ({} bytes): truncated?", h.offset, h.size, file.len()),
            )
        })? as usize;
    let start = h.offset as usize;
    let contents = &file[start..end - BLOCK_TRAILER_LEN];
    let kind = file[end - BLOCK_TRAILER_LEN];
    let stored = u32::from_le_bytes(file[end - 4..end].try_into().expect("4 bytes"));
    let actual = crc32c::crc32c_append(crc32c::crc32c(contents), &[kind]);
    if unmask_crc(stored) != actual {
        return Err(Error::format(origin, format!("{what}: checksum mismatch (the index file is corrupt)")));
    }
    match kind {
        0 => Ok(contents),
        1 => Err(Error::format(origin, format!("{what}: snappy-compressed blocks are not supported"))),
        k => Err(Error::format(origin, format!("{what}: unknown compression type {k}"))),
    }
}

/// Decode the prefix-compressed entries of one block.
fn block_entries(b: &[u8], origin: &str, what: &str) -> Result<Vec<(Vec<u8>, Vec<u8>)>> {
    if b.len() < 4 {
        return Err(Error::format(origin, format!("{what}: shorter than its restart count")));
    }
    let num_restarts = u32::from_le_bytes(b[b.len() - 4..].try_into().expect("4 bytes")) as usize;
    let entries_end = num_restarts
        .checked_mul(4)
        .and_then(|r| b.len().checked_sub(4 + r))
        .ok_or_else(|| Error::format(origin, format!("{what}: {num_restarts} restarts do not fit in {} bytes", b.len())))?;
    let mut c = Cursor::new(&b[..entries_end], origin, what);
    let mut out: Vec<(Vec<u8>, Vec<u8>)> = Vec::new();
    let mut key: Vec<u8> = Vec::new();
    while c.pos < entries_end {
        let shared = c.varint(32)? as usize;
        let non_shared = c.varint(32)? as usize;
        let value_len = c.varint(32)? as usize;
        if shared > key.len() {
            return Err(c.err(format!("entry shares {shared} bytes with a {}-byte previous key", key.len())));
        }
        key.truncate(shared);
        key.extend_from_slice(c.take(non_shared)?);
        let value = c.take(value_len)?.to_vec();
        out.push((key.clone(), value));
    }
    Ok(out)
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Append `contents` as a block with an uncompressed trailer; return its handle.
fn put_block(file: &mut Vec<u8>, contents: &[u8]) -> BlockHandle {
    let handle = BlockHandle { offset: file.len() as u64, size: contents.len() as u64 };
    file.extend_from_slice(contents);
    file.push(0);
    let crc = crc32c::crc32c_append(crc32c::crc32c(contents), &[0]);
    file.extend_from_slice(&mask_crc(crc).to_le_bytes());
    handle
}

/// Encode sorted entries as one block (restart every 16 entries, as LevelDB does).
fn encode_block(entries: &[(&[u8], &[u8])]) -> Vec<u8> {
    const RESTART_INTERVAL: usize = 16;
    let mut b = Vec::new();
    let mut restarts = Vec::new();
    let mut prev: &[u8] = &[];
    for (i, (k, v)) in entries.iter().enumerate() {
        let shared = if i % RESTART_INTERVAL == 0 {
            restarts.push(b.len() as u32);
            0
        } else {
            prev.iter().zip(k.iter()).take_while(|(a, b)| a == b).count()
        };
        put_varint(&mut b, shared as u64);
        put_varint(&mut b, (k.len() - shared) as u64);
        put_varint(&mut b, v.len() as u64);
        b.extend_from_slice(&k[shared..]);
        b.extend_from_slice(v);
        prev = k;
    }
    if restarts.is_empty() {
        restarts.push(0);
    }
    for r in &restarts {
        b.extend_from_slice(&r.to_le_bytes());
    }
    b.extend_from_slice(&(restarts.len() as u32).to_le_bytes());
    b
}

/// Write `entries` (sorted by key, keys unique) as a table with uncompressed ~4 KiB data blocks.
/// The index keys are the data blocks' last keys (valid separators, if not the shortest).
pub fn write_table(entries: &[(Vec<u8>, Vec<u8>)]) -> Vec<u8> {
    const BLOCK_SIZE: usize = 4096;
    let mut file = Vec::new();
    let mut index: Vec<(Vec<u8>, Vec<u8>)> = Vec::new();
    let mut start = 0;
    while start < entries.len() {
        let mut end = start;
        let mut size = 0;
        while end < entries.len() && (end == start || size < BLOCK_SIZE) {
            size += entries[end].0.len() + entries[end].1.len() + 8;
            end += 1;
        }
        let refs: Vec<(&[u8], &[u8])> = entries[start..end].iter().map(|(k, v)| (&k[..], &v[..])).collect();
        let h = put_block(&mut file, &encode_block(&refs));
        let mut hv = Vec::new();
        put_varint(&mut hv, h.offset);
        put_varint(&mut hv, h.size);
        index.push((entries[end - 1].0.clone(), hv));
        start = end;
    }
    let metaindex = put_block(&mut file, &encode_block(&[]));
    let refs: Vec<(&[u8], &[u8])> = index.iter().map(|(k, v)| (&k[..], &v[..])).collect();
    let index_handle = put_block(&mut file, &encode_block(&refs));
    let mut footer = Vec::new();
    for h in [metaindex, index_handle] {
        put_varint(&mut footer, h.offset);
        put_varint(&mut footer, h.size);
    }
    footer.resize(40, 0);
    footer.extend_from_slice(&TABLE_MAGIC.to_le_bytes());
    file.extend_from_slice(&footer);
    file
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_round_trips() {
        for c in [0u32, 1, 0xdead_beef, u32::MAX] {
            assert_eq!(unmask_crc(mask_crc(c)), c);
        }
    }

    #[test]
    fn write_then_read() {
        let entries: Vec<(Vec<u8>, Vec<u8>)> =
            (0..500).map(|i| (format!("layer/{i:04}/kernel").into_bytes(), vec![i as u8; i % 37])).collect();
        let file = write_table(&entries);
        assert_eq!(read_table(&file, "t").unwrap(), entries);
        // Truncation and a flipped byte are errors, not panics.
        for cut in [0, 10, 47, file.len() / 2, file.len() - 1] {
            assert!(read_table(&file[..cut], "t").is_err(), "cut at {cut}");
        }
        let mut bad = file.clone();
        bad[100] ^= 0x40;
        assert!(read_table(&bad, "t").unwrap_err().to_string().contains("checksum"));
    }

    /// Garbage block contents with valid checksums and footers: the entry decoder must return
    /// errors (or some entries), never panic.
    #[test]
    fn garbage_blocks_never_panic() {
        let seed = 0x5eed_u64;
        println!("seed {seed}");
        let mut state = seed;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for _ in 0..2000 {
            let len = (next() % 64) as usize;
            let mut contents: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            if next() % 2 == 0 && len >= 4 {
                // A plausible restart count, so decoding goes past the first check.
                let n = contents.len();
                contents[n - 4..].copy_from_slice(&((next() % 3) as u32).to_le_bytes());
            }
            let mut file = Vec::new();
            let data = put_block(&mut file, &contents);
            let mut hv = Vec::new();
            put_varint(&mut hv, data.offset);
            put_varint(&mut hv, if next() % 4 == 0 { next() } else { data.size });
            let index = put_block(&mut file, &encode_block(&[(b"k", &hv)]));
            let mut footer = Vec::new();
            for h in [index, index] {
                put_varint(&mut footer, h.offset);
                put_varint(&mut footer, h.size);
            }
            footer.resize(40, 0);
            footer.extend_from_slice(&TABLE_MAGIC.to_le_bytes());
            file.extend_from_slice(&footer);
            let _ = read_table(&file, "fuzz");
        }
    }
}
