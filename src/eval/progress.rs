//! Resumable evaluation: the progress file of a run (`eval --resume`).
//!
//! A run records, every few scenes and when it stops, a [`ProgressFile`]: what run it belongs
//! to ([`RunKey`]: the record files with their sizes and modification times, the limit,
//! preset, shard, a digest of the weights, the submission being written), how many of the
//! shard's records are done (always the first ones, in shard order) and their exact sums, and
//! where the submission shard's partial file stood. Sums and submission are cut at the same
//! scene, the submission's bytes are on disk before the progress file names them, and the
//! file itself is replaced atomically, so a process killed at any moment leaves a progress
//! file that a resumed run continues exactly: it reads over the records done, starts from the
//! sums, cuts the partial submission back to the recorded length, and ends with exactly what
//! an uninterrupted run gives. Anything else that differs (another input file, a changed file,
//! other weights or preset) is refused, naming the difference.

use super::part::RunInfo;
use super::source::Shard;
use crate::error::{Error, Result};
use crate::metrics::Aggregate;
use crate::submit::SubmissionProgress;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The `format` tag of a progress file.
pub const PROGRESS_FORMAT: &str = "strajnet-eval-progress/1";

/// What a progress file belongs to; a run resumes only a progress file of an equal key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunKey {
    /// The record files (with their sizes), limit, preset and weights as a part file names them.
    pub run: RunInfo,
    /// The shard this process evaluates.
    pub shard: Shard,
    /// Each record file's modification time, in nanoseconds since the Unix epoch (0 where the
    /// file system has none): a file rewritten in place at the same size is another input.
    pub modified: Vec<u64>,
    /// [`weights_digest`] of the weights: a weights file replaced under the same name is
    /// another model.
    pub weights_digest: String,
    /// The submission shard written alongside, if any (directory, shard, header), in words.
    pub submission: Option<String>,
}

impl RunKey {
    /// The key's differences from `other`, one phrase each (empty: the same run).
    pub fn differences(&self, other: &RunKey) -> Vec<String> {
        let (a, b) = (&self.run, &other.run);
        let mut out = Vec::new();
        if a.records != b.records {
            out.push(format!("the record files: {:?}, not {:?}", b.records, a.records));
        } else {
            for (i, name) in a.records.iter().enumerate() {
                if a.sizes.get(i) != b.sizes.get(i) {
                    out.push(format!("{name} now holds {:?} bytes, not {:?}", b.sizes.get(i), a.sizes.get(i)));
                } else if self.modified.get(i) != other.modified.get(i) {
                    out.push(format!("{name} was modified since (its modification time differs)"));
                }
            }
        }
        let same = |what: &str, x: String, y: String, out: &mut Vec<String>| {
            if x != y {
                out.push(format!("{what}: {y}, not {x}"));
            }
        };
        same("--limit", format!("{:?}", a.limit), format!("{:?}", b.limit), &mut out);
        same("the preset", a.preset.clone(), b.preset.clone(), &mut out);
        same("the weights", a.weights.clone(), b.weights.clone(), &mut out);
        if a.weights == b.weights && self.weights_digest != other.weights_digest {
            out.push(format!(
                "the weights {} changed since (digest {}, not {})",
                a.weights, other.weights_digest, self.weights_digest
            ));
        }
        same("the shard", self.shard.to_string(), other.shard.to_string(), &mut out);
        same("the submission", format!("{:?}", self.submission), format!("{:?}", other.submission), &mut out);
        out
    }

    /// The default progress file name of this run, `strajnet-eval-progress-XXXXXXXX.json`:
    /// `XXXXXXXX` digests what the command line names (files, limit, preset, weights, shard,
    /// submission), so that runs of other arguments in the same directory never meet, and a
    /// run of the same arguments finds its progress (and then checks the rest of the key).
    pub fn default_file_name(&self) -> String {
        let named =
            serde_json::json!([self.run.records, self.run.limit, self.run.preset, self.run.weights, self.shard, self.submission]);
        format!("strajnet-eval-progress-{:08x}.json", crc32c::crc32c(named.to_string().as_bytes()))
    }
}

/// The progress of an interrupted run (JSON, written atomically).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProgressFile {
    /// Always [`PROGRESS_FORMAT`].
    pub format: String,
    /// The run it belongs to.
    pub key: RunKey,
    /// This shard's records done: the first ones in shard order.
    pub records: usize,
    /// The exact sums of those records.
    pub aggregate: Aggregate,
    /// Where the submission's partial file stood, when there is one.
    pub submission: Option<SubmissionProgress>,
}

impl ProgressFile {
    /// Write to `path` atomically (a kill leaves the previous progress or this one).
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_vec(self).map_err(|e| Error::other(path.display(), e))?;
        crate::atomic::write(path, text)
    }

    /// Read and check a progress file.
    pub fn read(path: &Path) -> Result<ProgressFile> {
        let text = std::fs::read(path).map_err(|e| Error::io(path.display(), e))?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// Parse and check a progress file's bytes (`origin` names it in errors, [`Error::Format`]).
    pub fn from_json(text: &[u8], origin: &str) -> Result<ProgressFile> {
        let p: ProgressFile =
            serde_json::from_slice(text).map_err(|e| Error::format(origin, format!("not an eval progress file ({e})")))?;
        if p.format != PROGRESS_FORMAT {
            return Err(Error::format(origin, format!("format `{}`, expected `{PROGRESS_FORMAT}`", p.format)));
        }
        p.aggregate.validate(origin)?;
        if p.aggregate.scenes != p.records as u64 {
            return Err(Error::format(origin, format!("{} records done, but sums of {} scenes", p.records, p.aggregate.scenes)));
        }
        if let Some(s) = &p.submission {
            if s.scenario_ids.len() != p.records {
                return Err(Error::format(
                    origin,
                    format!("{} records done, but {} scenarios in the submission", p.records, s.scenario_ids.len()),
                ));
            }
        }
        Ok(p)
    }

    /// Check that this progress belongs to the run `key`: [`Error::Config`] naming the file
    /// and every difference otherwise.
    pub fn check_key(&self, key: &RunKey, path: &Path) -> Result<()> {
        let diffs = self.key.differences(key);
        if diffs.is_empty() {
            return Ok(());
        }
        Err(Error::Config(format!(
            "{} is the progress of another run, so it cannot be resumed: this run has {} (delete the file to start again)",
            path.display(),
            diffs.join("; ")
        )))
    }
}

/// Each file's modification time in nanoseconds since the Unix epoch (0 where unknown).
pub fn modification_times(files: &[PathBuf]) -> Result<Vec<u64>> {
    files
        .iter()
        .map(|p| {
            let m = std::fs::metadata(p).map_err(|e| Error::io(p.display(), e))?;
            Ok(m.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos() as u64))
        })
        .collect()
}

/// A digest of weights (CRC32C over every tensor's name, shape and values, in name order, as
/// 8 hex digits): equal weights give equal digests whatever file they came from.
pub fn weights_digest(w: &crate::weights::Weights) -> String {
    let mut crc = 0u32;
    for (name, a) in &w.tensors {
        crc = crc32c::crc32c_append(crc, name.as_bytes());
        for d in &a.shape {
            crc = crc32c::crc32c_append(crc, &(*d as u64).to_le_bytes());
        }
        crc = crc32c::crc32c_append(crc, bytemuck::cast_slice(&a.data));
    }
    format!("{crc:08x}")
}
