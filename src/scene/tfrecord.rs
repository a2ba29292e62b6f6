//! Streaming TFRecord reader (and a small writer), plain or gzip-compressed.
//!
//! A TFRecord file is a sequence of records, each framed as
//! `u64 length (LE) | u32 masked CRC32C of those 8 bytes | payload | u32 masked CRC32C of payload`.
//! Both checksums are verified. The reader pulls one record at a time from any [`Read`], so a
//! large file is never held in memory; a gzip stream (TensorFlow's `compression_type="GZIP"`) is
//! recognised by its magic bytes and decompressed on the fly. After an error the framing is lost,
//! so the iterator ends; the records before the bad one have already been handed out intact.

use std::fmt;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;

/// One record's payload and where it was found.
#[derive(Clone, Debug)]
pub struct Record {
    /// 0-based position in the file.
    pub index: usize,
    /// Byte offset of the record's header in the (decompressed) stream.
    pub offset: u64,
    /// The record's data (for WOMD, a serialised `tf.Example`), checksum verified.
    pub payload: Vec<u8>,
}

/// What went wrong with a record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TfRecordErrorKind {
    /// The very first header's checksum does not match: the input is not a TFRecord file.
    NotATfRecord,
    /// The stream ended inside a record (`what` names the part that is incomplete).
    Truncated {
        /// `header`, `payload` or `payload checksum`.
        what: &'static str,
        /// Bytes that part needs.
        expected: u64,
        /// Bytes that were present.
        got: u64,
    },
    /// A later record's length header fails its checksum.
    BadLengthCrc {
        /// The masked CRC32C in the file.
        stored: u32,
        /// The masked CRC32C of the 8 length bytes as read.
        computed: u32,
    },
    /// The payload fails its checksum.
    BadDataCrc {
        /// The masked CRC32C in the file.
        stored: u32,
        /// The masked CRC32C of the payload as read.
        computed: u32,
    },
    /// The underlying reader failed (including a corrupt gzip stream).
    Io(String),
    /// The length header (checksum valid) announces more than the per-record cap.
    TooLong {
        /// The announced payload length.
        len: u64,
        /// The cap ([`MAX_RECORD_BYTES`] unless set with [`RecordReader::with_max_record`]).
        max: u64,
    },
}

/// A TFRecord error with the record's index and byte offset.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TfRecordError {
    /// Names the stream in messages (usually the file path).
    pub origin: String,
    /// 0-based index of the record that failed.
    pub index: usize,
    /// Byte offset of that record's header in the (decompressed) stream.
    pub offset: u64,
    /// What went wrong.
    pub kind: TfRecordErrorKind,
}

impl TfRecordError {
    /// The message without the file name.
    pub fn detail(&self) -> String {
        let at = format!("record {} at byte offset {}", self.index, self.offset);
        match &self.kind {
            TfRecordErrorKind::NotATfRecord => {
                "not a TFRecord file (the first record's length header fails its CRC32C check)".to_string()
            }
            TfRecordErrorKind::Truncated { what, expected, got } => {
                format!("{at}: truncated {what} ({got} of {expected} bytes present)")
            }
            TfRecordErrorKind::BadLengthCrc { stored, computed } => {
                format!("{at}: corrupt length header (CRC32C stored {stored:#010x}, computed {computed:#010x})")
            }
            TfRecordErrorKind::BadDataCrc { stored, computed } => {
                format!("{at}: payload fails its CRC32C check (stored {stored:#010x}, computed {computed:#010x})")
            }
            TfRecordErrorKind::Io(e) => format!("{at}: read error: {e}"),
            TfRecordErrorKind::TooLong { len, max } => {
                format!("{at}: announces a {len}-byte payload, more than the {max}-byte cap on one record (corrupt?)")
            }
        }
    }
}

impl fmt::Display for TfRecordError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.origin, self.detail())
    }
}

impl std::error::Error for TfRecordError {}

impl From<TfRecordError> for crate::error::Error {
    fn from(e: TfRecordError) -> Self {
        crate::error::Error::Format { origin: e.origin.clone(), record: Some(e.index as u64), detail: e.detail() }
    }
}

const MASK_DELTA: u32 = 0xa282_ead8;

/// TFRecord's masked CRC32C (as in LevelDB's log format).
pub fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(MASK_DELTA)
}

/// Payload buffers grow as bytes arrive, at most this much up front, so a corrupt (but
/// checksum-valid) length cannot make us allocate gigabytes before reading anything.
const MAX_PREALLOC: u64 = 16 << 20;

/// The default cap on one record's payload: 64 MiB, fifty times a WOMD `tf.Example` record
/// (1.2 MB) and more than ten times a `Scenario` one. A longer (checksum-valid) length is an
/// error before anything is read or allocated for it.
pub const MAX_RECORD_BYTES: u64 = 64 << 20;

/// Iterator over the records of a TFRecord stream.
pub struct RecordReader<R: Read> {
    inner: R,
    origin: String,
    index: usize,
    offset: u64,
    done: bool,
    max_record: u64,
}

impl<R: Read> RecordReader<R> {
    /// Read records from an uncompressed TFRecord stream; `origin` names it in errors.
    pub fn new(inner: R, origin: impl Into<String>) -> Self {
        RecordReader { inner, origin: origin.into(), index: 0, offset: 0, done: false, max_record: MAX_RECORD_BYTES }
    }

    /// Refuse records whose payload is longer than `bytes` (default [`MAX_RECORD_BYTES`]).
    pub fn with_max_record(mut self, bytes: u64) -> Self {
        self.max_record = bytes;
        self
    }

    fn err(&self, kind: TfRecordErrorKind) -> TfRecordError {
        TfRecordError { origin: self.origin.clone(), index: self.index, offset: self.offset, kind }
    }

    /// Read exactly `buf.len()` bytes or report how many arrived.
    fn fill(&mut self, buf: &mut [u8]) -> Result<usize, TfRecordError> {
        let mut got = 0;
        while got < buf.len() {
            match self.inner.read(&mut buf[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.err(TfRecordErrorKind::Io(e.to_string()))),
            }
        }
        Ok(got)
    }

    /// Where the next record starts, in bytes of the (uncompressed) stream.
    pub fn offset(&self) -> u64 {
        self.offset
    }

    /// The next record if `take(index)`; otherwise its payload and checksum are stepped over by
    /// `skip(stream, bytes)` (a seek, where the stream can) without being read or checked, and
    /// the item is `Ok(None)` (a file cut inside a skipped payload then ends at the next header).
    /// `None` at the end of the stream and after an error.
    pub fn next_or_skip(
        &mut self,
        take: impl FnOnce(usize) -> bool,
        skip: impl FnOnce(&mut R, u64) -> std::io::Result<()>,
    ) -> Option<Result<Option<Record>, TfRecordError>> {
        if self.done {
            return None;
        }
        let item = self.step(take, skip);
        if !matches!(item, Some(Ok(_))) {
            self.done = true;
        }
        item
    }

    fn step(
        &mut self,
        take: impl FnOnce(usize) -> bool,
        skip: impl FnOnce(&mut R, u64) -> std::io::Result<()>,
    ) -> Option<Result<Option<Record>, TfRecordError>> {
        let len = match self.header()? {
            Ok(len) if len > self.max_record => {
                return Some(Err(self.err(TfRecordErrorKind::TooLong { len, max: self.max_record })))
            }
            Ok(len) => len,
            Err(e) => return Some(Err(e)),
        };
        let record = if take(self.index) {
            match self.payload(len) {
                Ok(payload) => Some(Record { index: self.index, offset: self.offset, payload }),
                Err(e) => return Some(Err(e)),
            }
        } else {
            if let Err(e) = skip(&mut self.inner, len + 4) {
                return Some(Err(self.err(TfRecordErrorKind::Io(e.to_string()))));
            }
            None
        };
        self.index += 1;
        self.offset += 16 + len;
        Some(Ok(record))
    }

    /// The next header's payload length, its checksum checked; `None` at a clean end.
    fn header(&mut self) -> Option<Result<u64, TfRecordError>> {
        let mut header = [0u8; 12];
        let got = match self.fill(&mut header) {
            Ok(n) => n,
            Err(e) => return Some(Err(e)),
        };
        if got == 0 {
            return None; // clean end of file
        }
        if got < 12 {
            return Some(Err(self.err(TfRecordErrorKind::Truncated { what: "header", expected: 12, got: got as u64 })));
        }
        let len = u64::from_le_bytes(header[..8].try_into().unwrap());
        let stored = u32::from_le_bytes(header[8..12].try_into().unwrap());
        let computed = masked_crc(&header[..8]);
        if stored != computed {
            let kind = if self.index == 0 {
                TfRecordErrorKind::NotATfRecord
            } else {
                TfRecordErrorKind::BadLengthCrc { stored, computed }
            };
            return Some(Err(self.err(kind)));
        }
        Some(Ok(len))
    }

    /// The payload of `len` bytes after a header, and its checksum checked.
    fn payload(&mut self, len: u64) -> Result<Vec<u8>, TfRecordError> {
        let mut payload = Vec::with_capacity(len.min(MAX_PREALLOC) as usize);
        if let Err(e) = (&mut self.inner).take(len).read_to_end(&mut payload) {
            return Err(self.err(TfRecordErrorKind::Io(e.to_string())));
        }
        if (payload.len() as u64) < len {
            return Err(self.err(TfRecordErrorKind::Truncated { what: "payload", expected: len, got: payload.len() as u64 }));
        }
        let mut footer = [0u8; 4];
        match self.fill(&mut footer)? {
            4 => {}
            n => return Err(self.err(TfRecordErrorKind::Truncated { what: "payload checksum", expected: 4, got: n as u64 })),
        }
        let stored = u32::from_le_bytes(footer);
        let computed = masked_crc(&payload);
        if stored != computed {
            return Err(self.err(TfRecordErrorKind::BadDataCrc { stored, computed }));
        }
        Ok(payload)
    }
}

impl<R: Read> Iterator for RecordReader<R> {
    type Item = Result<Record, TfRecordError>;
    fn next(&mut self) -> Option<Self::Item> {
        let taken = self.next_or_skip(|_| true, |_, _| Ok(()))?;
        Some(taken.map(|record| record.expect("every record is taken")))
    }
}

const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// Whether a stream that starts with `head` (its first 12 bytes or more, or all of a shorter
/// stream) is gzip-compressed: it starts with the gzip magic and deflate's method byte, and is
/// not a plain TFRecord whose first length happens to begin with those bytes (which its valid
/// length checksum tells).
pub fn is_gzip(head: &[u8]) -> bool {
    let plain_header = head.len() >= 12 && masked_crc(&head[..8]).to_le_bytes() == head[8..12];
    !plain_header && head.starts_with(&GZIP_MAGIC) && head.get(2) == Some(&8)
}

/// Wrap a buffered stream, gunzipping it when it is gzip ([`is_gzip`]).
pub fn maybe_gunzip<R: BufRead + 'static>(mut inner: R) -> std::io::Result<Box<dyn Read>> {
    if is_gzip(inner.fill_buf()?) {
        Ok(Box::new(flate2::bufread::MultiGzDecoder::new(inner)))
    } else {
        Ok(Box::new(inner))
    }
}

/// Open a TFRecord file (plain or gzip) for streaming.
pub fn open(path: &Path) -> crate::error::Result<RecordReader<Box<dyn Read>>> {
    let file = std::fs::File::open(path).map_err(|e| crate::error::Error::io(path.display(), e))?;
    let reader = maybe_gunzip(BufReader::with_capacity(1 << 16, file)).map_err(|e| crate::error::Error::io(path.display(), e))?;
    Ok(RecordReader::new(reader, path.display().to_string()))
}

/// Write one record with correct framing and checksums.
pub fn write_record<W: Write>(out: &mut W, payload: &[u8]) -> std::io::Result<()> {
    let len = (payload.len() as u64).to_le_bytes();
    out.write_all(&len)?;
    out.write_all(&masked_crc(&len).to_le_bytes())?;
    out.write_all(payload)?;
    out.write_all(&masked_crc(payload).to_le_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file_of(payloads: &[&[u8]]) -> Vec<u8> {
        let mut out = Vec::new();
        for p in payloads {
            write_record(&mut out, p).unwrap();
        }
        out
    }

    #[test]
    fn round_trip_and_offsets() {
        let bytes = file_of(&[b"abc", b"", b"hello world"]);
        let recs: Vec<_> = RecordReader::new(&bytes[..], "mem").collect::<Result<_, _>>().unwrap();
        assert_eq!(recs.len(), 3);
        assert_eq!(recs[2].payload, b"hello world");
        assert_eq!(recs[1].offset, 16 + 3);
        assert_eq!(recs[2].offset, 16 + 3 + 16);
    }

    #[test]
    fn known_masked_crc() {
        // Values from an independent bitwise CRC32C (polynomial 0x82f63b78) and the mask.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(masked_crc(&[0u8; 8]), 0x0798_0329); // the header CRC of an empty record
        assert_eq!(masked_crc(b"abc"), 0x21f1_576e);
    }

    #[test]
    fn gzip_detection_does_not_mistake_a_plain_file() {
        // A record of 0x088b1f bytes: its length starts with the gzip magic and method byte.
        let payload = vec![7u8; 0x08_8b1f];
        let bytes = file_of(&[&payload]);
        assert_eq!(&bytes[..3], &[0x1f, 0x8b, 0x08]);
        let reader = maybe_gunzip(std::io::Cursor::new(bytes)).unwrap();
        let recs: Vec<_> = RecordReader::new(reader, "mem").collect::<Result<_, _>>().unwrap();
        assert_eq!(recs[0].payload.len(), 0x08_8b1f);
        // And a gzip stream of it is still gunzipped.
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        std::io::Write::write_all(&mut gz, &file_of(&[b"abc"])).unwrap();
        let reader = maybe_gunzip(std::io::Cursor::new(gz.finish().unwrap())).unwrap();
        let recs: Vec<_> = RecordReader::new(reader, "mem").collect::<Result<_, _>>().unwrap();
        assert_eq!(recs[0].payload, b"abc");
    }

    #[test]
    fn a_length_past_the_cap_is_refused_unread() {
        // A valid header announcing 1 TB, and no payload: refused before any allocation.
        let len = (1u64 << 40).to_le_bytes();
        let mut bytes = len.to_vec();
        bytes.extend_from_slice(&masked_crc(&len).to_le_bytes());
        let e = RecordReader::new(&bytes[..], "mem").next().unwrap().unwrap_err();
        assert_eq!(e.kind, TfRecordErrorKind::TooLong { len: 1 << 40, max: MAX_RECORD_BYTES });
        assert!(e.to_string().contains("more than the 67108864-byte cap"), "{e}");
        let small = file_of(&[b"0123456789"]);
        assert!(RecordReader::new(&small[..], "mem").with_max_record(9).next().unwrap().is_err());
        assert!(RecordReader::new(&small[..], "mem").with_max_record(10).next().unwrap().is_ok());
    }

    #[test]
    fn errors_keep_earlier_records() {
        let mut bytes = file_of(&[b"first", b"second"]);
        let n = bytes.len();
        bytes[n - 6] ^= 1; // flip a byte of the second payload
        let items: Vec<_> = RecordReader::new(&bytes[..], "mem").collect();
        assert_eq!(items.len(), 2);
        assert_eq!(items[0].as_ref().unwrap().payload, b"first");
        let e = items[1].as_ref().unwrap_err();
        assert_eq!((e.index, e.offset), (1, 21));
        assert!(matches!(e.kind, TfRecordErrorKind::BadDataCrc { .. }), "{e}");
    }
}
