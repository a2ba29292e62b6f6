//! Waymo occupancy-flow challenge submissions.
//!
//! A submission is up to 150 shards `occupancy_flow_submission.binproto-KKKKK-of-00150`, each a
//! serialised [`proto::ChallengeSubmission`]: a header (account, method, authors, ...) and one
//! [`proto::ScenarioPrediction`] per scenario with 8 waypoints of zlib-compressed grids
//! ([`pack`]). The upload is a gzip-compressed tar of the shards ([`pack_archive`]).
//!
//! [`SubmissionWriter`] streams: each scenario is packed and appended to the shard file as it
//! comes (a protobuf message may carry its repeated field's elements anywhere, so the header
//! fields are written first, the predictions one by one, the trailing flags at the end: the
//! same field order Python's serialiser produces).

pub mod pack;
pub mod predictions;
pub mod proto;

use crate::atomic::AtomicFile;
use crate::config::dims;
use crate::error::{Error, Result};
use prost::Message;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Shards in the official test-set split.
pub const NUM_SHARDS: usize = 150;
/// Grid cells of one waypoint (256 x 256).
pub const CELLS: usize = dims::OUT * dims::OUT;

/// `occupancy_flow_submission.binproto-00007-of-00150`.
pub fn shard_file_name(shard: usize) -> String {
    format!("occupancy_flow_submission.binproto-{shard:05}-of-{NUM_SHARDS:05}")
}

/// The submission's header fields (the `uses_*` flags are written as false: this model uses
/// neither lidar, camera nor a pretrained public model).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SubmissionHeader {
    /// The e-mail address registered at waymo.com/open (`account_name`, field 1); must not be
    /// empty.
    pub account_name: String,
    /// The method's name on the leaderboard (`unique_method_name`, field 2); must not be empty.
    pub unique_method_name: String,
    /// The authors (`authors`, field 3).
    pub authors: Vec<String>,
    /// The authors' affiliation (`affiliation`, field 4).
    pub affiliation: String,
    /// A description of the method (`description`, field 5).
    pub description: String,
    /// A link to the method's paper or code (`method_link`, field 6).
    pub method_link: String,
    /// An integer with a multiplier suffix, e.g. `"13M"` (required by the challenge server).
    pub num_model_parameters: String,
}

impl SubmissionHeader {
    /// The header as a submission message with no predictions.
    fn to_proto(&self) -> proto::ChallengeSubmission {
        proto::ChallengeSubmission {
            account_name: Some(self.account_name.clone()),
            unique_method_name: Some(self.unique_method_name.clone()),
            authors: self.authors.clone(),
            affiliation: Some(self.affiliation.clone()),
            description: Some(self.description.clone()),
            method_link: Some(self.method_link.clone()),
            scenario_predictions: vec![],
            uses_lidar_data: Some(false),
            uses_camera_data: Some(false),
            uses_public_model_pretraining: Some(false),
            public_model_names: vec![],
            num_model_parameters: Some(self.num_model_parameters.clone()),
        }
    }
}

/// A parameter count the way the challenge wants it: `12510452` -> `"12.5M"` (one decimal,
/// `K`, `M` or `B`; counts under 1000 as plain digits).
///
/// ```
/// use strajnet::submit::format_parameter_count;
/// assert_eq!(format_parameter_count(12_510_452), "12.5M");
/// assert_eq!(format_parameter_count(13_000_000), "13M");
/// assert_eq!(format_parameter_count(999), "999");
/// ```
pub fn format_parameter_count(n: usize) -> String {
    let (v, s) = match n {
        n if n >= 1_000_000_000 => (n as f64 / 1e9, "B"),
        n if n >= 1_000_000 => (n as f64 / 1e6, "M"),
        n if n >= 1_000 => (n as f64 / 1e3, "K"),
        n => return n.to_string(),
    };
    format!("{}{s}", (v * 10.0).round() / 10.0)
}

/// Pack one scenario's predictions. `observed`/`occluded`: `[8*256*256]`, `flow`: `[8*256*256*2]`.
///
/// Each waypoint's grids are quantised and zlib-compressed as [`pack`] describes (the
/// waypoints in parallel). Returns [`Error::Other`] naming the scenario when a length is wrong,
/// a probability lies outside [0, 1] (or is NaN) or a flow value is NaN, with the waypoint and
/// cell.
pub fn scenario_prediction(
    scenario_id: &str,
    observed: &[f32],
    occluded: &[f32],
    flow: &[f32],
) -> Result<proto::ScenarioPrediction> {
    let n = dims::WAYPOINTS * CELLS;
    for (what, a, len) in [("observed", observed, n), ("occluded", occluded, n), ("flow", flow, 2 * n)] {
        if a.len() != len {
            return Err(Error::other(
                format!("scenario {scenario_id}"),
                format!(
                    "{what} has {} values, expected {len} (8 waypoints x 256 x 256{})",
                    a.len(),
                    if what == "flow" { " x 2" } else { "" }
                ),
            ));
        }
    }
    let bad = |what: &str, k: usize, per_cell: usize, b: pack::BadValue| {
        let cell = b.index / per_cell;
        Error::other(
            format!("scenario {scenario_id}"),
            format!(
                "{what} of waypoint {k}, cell (row {}, col {}): value {} cannot be packed{}",
                cell / dims::OUT,
                cell % dims::OUT,
                b.value,
                if what == "flow" { " (NaN)" } else { " (a probability must lie in [0, 1])" }
            ),
        )
    };
    let waypoints = (0..dims::WAYPOINTS)
        .into_par_iter()
        .map(|k| {
            let obs =
                pack::quantize_occupancy(&observed[k * CELLS..][..CELLS]).map_err(|b| bad("observed occupancy", k, 1, b))?;
            let occ =
                pack::quantize_occupancy(&occluded[k * CELLS..][..CELLS]).map_err(|b| bad("occluded occupancy", k, 1, b))?;
            let fl = pack::quantize_flow(&flow[2 * k * CELLS..][..2 * CELLS]).map_err(|b| bad("flow", k, 2, b))?;
            Ok(proto::Waypoint {
                observed_vehicles_occupancy: Some(pack::zlib(&obs)),
                occluded_vehicles_occupancy: Some(pack::zlib(&occ)),
                all_vehicles_flow: Some(pack::zlib(&fl)),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(proto::ScenarioPrediction { scenario_id: Some(scenario_id.to_string()), waypoints })
}

/// Writes one submission shard, a scenario at a time.
///
/// The shard is written under a hidden `.NAME.partial` name in the same directory and moved
/// into place at [`finish`](Self::finish) (flushed to disk first, see [`crate::atomic`]); a
/// writer dropped without `finish` leaves only that partial file, which
/// [`resume`](Self::resume) continues from a [`checkpoint`](Self::checkpoint).
pub struct SubmissionWriter {
    out: AtomicFile,
    header: SubmissionHeader,
    count: usize,
    ids: std::collections::HashSet<String>,
}

/// Where a shard being written stood at a [`SubmissionWriter::checkpoint`]: the partial file's
/// length then (everything after it is cut off on resuming) and the scenarios it holds.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SubmissionProgress {
    /// Bytes of the partial file that were flushed to disk at the checkpoint.
    pub bytes: u64,
    /// The scenario ids written before the checkpoint, sorted.
    pub scenario_ids: Vec<String>,
}

impl std::fmt::Debug for SubmissionWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SubmissionWriter").field("path", &self.out.path()).field("scenarios", &self.count).finish()
    }
}

fn check_header(header: &SubmissionHeader, shard: usize) -> Result<()> {
    if shard >= NUM_SHARDS {
        return Err(Error::other("submission", format!("shard {shard} is out of range (0..{NUM_SHARDS})")));
    }
    for (field, v) in [("account_name", &header.account_name), ("unique_method_name", &header.unique_method_name)] {
        if v.trim().is_empty() {
            return Err(Error::other("submission header", format!("`{field}` is empty (the challenge server requires it)")));
        }
    }
    Ok(())
}

/// The final and the partial path of shard `shard` in `dir`.
fn shard_paths(dir: &Path, shard: usize) -> (PathBuf, PathBuf) {
    (dir.join(shard_file_name(shard)), dir.join(format!(".{}.partial", shard_file_name(shard))))
}

impl SubmissionWriter {
    /// Start `dir/occupancy_flow_submission.binproto-KKKKK-of-00150` (`shard` < 150), creating
    /// `dir` if missing, and write the header fields 1 to 6.
    ///
    /// Returns [`Error::Other`] when `shard` is out of range or `account_name` or
    /// `unique_method_name` is blank, and [`Error::Io`] when the file cannot be written.
    pub fn new(dir: &Path, header: SubmissionHeader, shard: usize) -> Result<Self> {
        check_header(&header, shard)?;
        let (path, tmp) = shard_paths(dir, shard);
        let mut out = AtomicFile::resumable(&path, &tmp, None)?;
        // Fields 1..6 first; the predictions (7) follow; 8..12 at `finish`.
        let mut head = header.to_proto();
        head.uses_lidar_data = None;
        head.uses_camera_data = None;
        head.uses_public_model_pretraining = None;
        head.num_model_parameters = None;
        out.write_all(&head.encode_to_vec()).map_err(|e| Error::io(tmp.display(), e))?;
        Ok(SubmissionWriter { out, header, count: 0, ids: Default::default() })
    }

    /// Continue the partial shard of an interrupted writer from its checkpoint `progress`:
    /// the partial file is cut to `progress.bytes` (dropping whatever was written after the
    /// checkpoint) and the scenarios it records count as written.
    ///
    /// Returns the errors of [`new`](Self::new), and [`Error::Io`] naming the partial file when
    /// it is missing or shorter than the checkpoint says.
    pub fn resume(dir: &Path, header: SubmissionHeader, shard: usize, progress: &SubmissionProgress) -> Result<Self> {
        check_header(&header, shard)?;
        let (path, tmp) = shard_paths(dir, shard);
        let out = AtomicFile::resumable(&path, &tmp, Some(progress.bytes))?;
        let ids: std::collections::HashSet<String> = progress.scenario_ids.iter().cloned().collect();
        Ok(SubmissionWriter { out, header, count: ids.len(), ids })
    }

    /// Flush the partial file to disk; what it returns lets [`resume`](Self::resume) continue
    /// from here after a kill. Errors are [`Error::Io`].
    pub fn checkpoint(&mut self) -> Result<SubmissionProgress> {
        let bytes = self.out.sync()?;
        let mut scenario_ids: Vec<String> = self.ids.iter().cloned().collect();
        scenario_ids.sort();
        Ok(SubmissionProgress { bytes, scenario_ids })
    }

    /// The partial file being written (moved to the shard's name by `finish`).
    pub fn partial_path(&self) -> &Path {
        self.out.temp_path()
    }

    /// Add one scenario: `observed` / `occluded` are `[8*256*256]` probabilities, `flow` is
    /// `[8*256*256*2]` (dx, dy) in cells, row-major.
    ///
    /// Returns [`Error::Other`] when the id is empty or already in this shard, the errors of
    /// [`scenario_prediction`], and [`Error::Io`] when writing fails.
    pub fn add(&mut self, scenario_id: &str, observed: &[f32], occluded: &[f32], flow: &[f32]) -> Result<()> {
        if scenario_id.is_empty() {
            return Err(Error::other("submission", format!("scenario {} has an empty scenario id", self.count)));
        }
        if !self.ids.insert(scenario_id.to_string()) {
            return Err(Error::other(format!("scenario {scenario_id}"), "appears twice in this shard"));
        }
        let p = scenario_prediction(scenario_id, observed, occluded, flow)?;
        let mut buf = Vec::with_capacity(p.encoded_len() + 8);
        prost::encoding::message::encode(7, &p, &mut buf);
        self.out.write_all(&buf).map_err(|e| self.out.error(e))?;
        self.count += 1;
        Ok(())
    }

    /// Scenarios added so far.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether no scenario has been added yet.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Write the trailing fields (the `uses_*` flags and `num_model_parameters`) and move the
    /// shard into place; returns its path. A shard with no scenario is valid. Errors are
    /// [`Error::Io`].
    pub fn finish(self) -> Result<PathBuf> {
        let SubmissionWriter { mut out, header, .. } = self;
        let full = header.to_proto();
        let tail = proto::ChallengeSubmission {
            uses_lidar_data: full.uses_lidar_data,
            uses_camera_data: full.uses_camera_data,
            uses_public_model_pretraining: full.uses_public_model_pretraining,
            num_model_parameters: full.num_model_parameters,
            ..Default::default()
        };
        out.write_all(&tail.encode_to_vec()).map_err(|e| out.error(e))?;
        out.commit()
    }
}

/// Decode a submission shard (for checks and tests); a gzip-compressed file is inflated first.
/// Returns [`Error::Io`] when it cannot be read and [`Error::Format`] when it does not decode.
pub fn read_submission(path: &Path) -> Result<proto::ChallengeSubmission> {
    decode_submission(&crate::tensors::read_maybe_gz(path)?, &path.display().to_string())
}

/// Decode a submission shard's bytes (uncompressed); [`Error::Format`] naming `origin` when
/// they are not a `ChallengeSubmission`.
pub fn decode_submission(bytes: &[u8], origin: &str) -> Result<proto::ChallengeSubmission> {
    proto::ChallengeSubmission::decode(bytes).map_err(|e| Error::format(origin, format!("not a ChallengeSubmission: {e}")))
}

/// One waypoint unpacked: uint8 occupancies `[256*256]` and int8 flow `[256*256*2]`.
#[derive(Clone, Debug, PartialEq)]
pub struct UnpackedWaypoint {
    /// Observed-vehicle occupancy, `round(p * 255)`, `[256*256]` row-major.
    pub observed: Vec<u8>,
    /// Occluded-vehicle occupancy, `round(p * 255)`, `[256*256]` row-major.
    pub occluded: Vec<u8>,
    /// Backward flow in cells, `[256*256*2]` with (dx, dy) interleaved.
    pub flow: Vec<i8>,
}

/// Inflate one waypoint's arrays, checking their sizes. Returns [`Error::Other`] when a field is
/// unset, is not a zlib stream or inflates to the wrong size.
pub fn unpack_waypoint(w: &proto::Waypoint) -> Result<UnpackedWaypoint> {
    let field = |name: &str, v: &Option<Vec<u8>>, len: usize| {
        let b = v.as_ref().ok_or_else(|| Error::other("waypoint", format!("`{name}` is not set")))?;
        pack::unzlib(b, len).map_err(|e| Error::other("waypoint", format!("`{name}`: {e}")))
    };
    Ok(UnpackedWaypoint {
        observed: field("observed_vehicles_occupancy", &w.observed_vehicles_occupancy, CELLS)?,
        occluded: field("occluded_vehicles_occupancy", &w.occluded_vehicles_occupancy, CELLS)?,
        flow: field("all_vehicles_flow", &w.all_vehicles_flow, 2 * CELLS)?.into_iter().map(|b| b as i8).collect(),
    })
}

/// Read only the metadata of a safetensors file (plain or .gz), without loading its tensors
/// (the header's `__metadata__` string values; empty when it has none).
///
/// Returns [`Error::Io`] when the file cannot be opened and [`Error::Format`] when its header is
/// missing, truncated, over 100 MB, larger than the file or not valid (see
/// [`crate::tensors::read_metadata`]).
pub fn safetensors_metadata(path: &Path) -> Result<std::collections::HashMap<String, String>> {
    crate::tensors::read_metadata(path)
}

/// The `scenario_ids` metadata (a JSON list in batch order) of a safetensors file's metadata;
/// `None` when absent, [`Error::Format`] naming `origin` when it is not a JSON list of strings.
pub fn scenario_ids(meta: &std::collections::HashMap<String, String>, origin: &str) -> Result<Option<Vec<String>>> {
    meta.get("scenario_ids")
        .map(|raw| {
            serde_json::from_str::<Vec<String>>(raw)
                .map_err(|e| Error::format(origin, format!("metadata `scenario_ids` is not a JSON list of strings: {e}")))
        })
        .transpose()
}

/// Pack every file of `dir` whose name starts with `occupancy_flow_submission.binproto` into a
/// gzip-compressed tar at `out` (entries at the archive's top level, as the server expects).
/// Returns the packed file names, sorted.
///
/// Every shard is decoded first; returns [`Error::Other`] when `dir` holds no shard or one does
/// not decode (nothing is written then), and [`Error::Io`] when reading or writing fails.
pub fn pack_archive(dir: &Path, out: &Path) -> Result<Vec<String>> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir.display(), e))?
        .filter_map(|e| e.ok())
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("occupancy_flow_submission.binproto"))
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(Error::other(dir.display(), "no occupancy_flow_submission.binproto-* shards to pack"));
    }
    for n in &names {
        read_submission(&dir.join(n)).map_err(|e| Error::other(dir.join(n).display(), format!("refusing to pack: {e}")))?;
    }
    let file = AtomicFile::create(out)?;
    let io = |e| Error::io(out.display(), e);
    let gz = flate2::write::GzEncoder::new(file, flate2::Compression::default());
    let mut tar = tar::Builder::new(gz);
    for n in &names {
        tar.append_path_with_name(dir.join(n), n).map_err(|e| Error::io(dir.join(n).display(), e))?;
    }
    let gz = tar.into_inner().map_err(io)?;
    gz.finish().map_err(io)?.commit()?;
    Ok(names)
}
