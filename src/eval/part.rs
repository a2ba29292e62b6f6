//! The part file of one shard (`eval --shard K/N --out-part FILE`) and the exact merge of all N.
//!
//! A part is JSON: `format` ([`PART_FORMAT`]), `shard`, `shards`, `run` ([`RunInfo`]: the record
//! files, their sizes, the limit, preset and weights, which must be the same in every part),
//! `shares` (this shard's part of each file it read), `records` (scenes evaluated),
//! `bytes_read`, and `aggregate` (the metric sums of `metrics::Aggregate`, exact, so the merge
//! equals one process bit for bit whatever the grouping).

use super::source::FileShare;
use crate::error::{Error, Result};
use crate::metrics::Aggregate;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `format` tag of a part file; parts of another format are refused.
pub const PART_FORMAT: &str = "strajnet-eval-part/2";

/// What a part records about the run, so that only parts of one run are merged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// The record files, as given.
    pub records: Vec<String>,
    /// Their sizes in bytes (the shard assignment is a function of these and N).
    pub sizes: Vec<u64>,
    /// `--limit`: only the first N records across all files, if given.
    pub limit: Option<usize>,
    /// The model preset's name (`paper`, `challenge`).
    pub preset: String,
    /// The weights file as given, or `deterministic seed S`.
    pub weights: String,
}

/// One shard's result, as `eval --shard K/N --out-part FILE` writes it (JSON).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Part {
    /// Always [`PART_FORMAT`].
    pub format: String,
    /// This shard's index `K` (`0 <= K < shards`).
    pub shard: usize,
    /// The shard count `N`.
    pub shards: usize,
    /// The run the part belongs to; must be equal in every part merged.
    pub run: RunInfo,
    /// This shard's share of each file it read.
    pub shares: Vec<FileShare>,
    /// Number of scenes (records) this shard evaluated.
    pub records: usize,
    /// Bytes this shard read from the record files (compressed bytes for gzip).
    pub bytes_read: u64,
    /// The exact metric sums of this shard's scenes.
    pub aggregate: Aggregate,
}

impl Part {
    /// Write as pretty-printed JSON to `path`, atomically (see [`crate::atomic`]).
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::other(path.display(), e))?;
        crate::atomic::write(path, text)
    }

    /// Read and check one part file.
    pub fn read(path: &Path) -> Result<Part> {
        let text = std::fs::read(path).map_err(|e| Error::io(path.display(), e))?;
        Part::from_json(&text, &path.display().to_string())
    }

    /// Parse and check a part file's bytes; `origin` names it in errors ([`Error::Format`]).
    pub fn from_json(text: &[u8], origin: &str) -> Result<Part> {
        let part: Part =
            serde_json::from_slice(text).map_err(|e| Error::format(origin, format!("not an eval part file ({e})")))?;
        if part.format != PART_FORMAT {
            return Err(Error::format(origin, format!("format `{}`, expected `{PART_FORMAT}`", part.format)));
        }
        if part.shard >= part.shards {
            return Err(Error::format(origin, format!("shard {} of {}", part.shard, part.shards)));
        }
        part.aggregate.validate(origin)?;
        Ok(part)
    }
}

/// Merge the parts of one sharded run (`(origin, part)`, any order): every shard exactly
/// once, all from the same run. The result equals what one process computes.
pub fn merge(parts: &[(String, Part)]) -> Result<Aggregate> {
    let Some((first_origin, first)) = parts.first() else { return Err(Error::other("merge", "no part files")) };
    let n = first.shards;
    let mut seen: Vec<Option<&str>> = vec![None; n];
    for (origin, part) in parts {
        if part.shards != n {
            return Err(Error::other("merge", format!("{origin} is a part of {} shards, {first_origin} of {n}", part.shards)));
        }
        if part.run != first.run {
            return Err(Error::other(
                "merge",
                format!("{origin} and {first_origin} come from different runs:\n  {:?}\n  {:?}", part.run, first.run),
            ));
        }
        if let Some(other) = seen[part.shard].replace(origin) {
            return Err(Error::other("merge", format!("shard {}/{n} is given twice: {other} and {origin}", part.shard)));
        }
    }
    let missing: Vec<String> = (0..n).filter(|&i| seen[i].is_none()).map(|i| format!("{i}/{n}")).collect();
    if !missing.is_empty() {
        return Err(Error::other("merge", format!("missing part(s) {} (a merge needs all {n})", missing.join(", "))));
    }
    let mut agg = Aggregate::new(first.aggregate.waypoints);
    for (_, part) in parts {
        agg.merge(&part.aggregate)?;
    }
    Ok(agg)
}
