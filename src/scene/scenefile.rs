//! Writing a scene file scene by scene, straight to disk.
//!
//! A safetensors file stores each tensor contiguously, batch axis first, so scene `b`'s part of
//! every tensor sits at a fixed offset once the number of scenes (and the metadata, which holds
//! their ids) is known. [`SceneFileWriter`] lays the file out from that, then writes each scene's
//! slices in place as it arrives, so memory does not grow with the batch. The layout and the
//! tensors are the same as [`super::SceneBatch::write`] produces (only the header's byte order
//! may differ); `TensorFile::open` reads either.

use super::{SceneSample, MAP_RGB, TRUTH_FLOW, TRUTH_FLOW_ORIGIN, TRUTH_OBSERVED, TRUTH_OCCLUDED};
use crate::atomic::AtomicFile;
use crate::config::{dims, Preset};
use crate::error::{Error, Result};
use crate::io::{ACTORS, MAP_IMAGE, OCCL_ACTORS, OGM, VEC_FLOW};
use std::collections::BTreeMap;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// One tensor's place in the file.
struct Slot {
    dtype: &'static str,
    /// Shape of one scene's part (without the batch axis).
    item_shape: Vec<usize>,
    item_bytes: u64,
    /// Absolute file offset of scene 0's part.
    start: u64,
}

/// Writes the scenes of one scene file in order, each straight to its place (under a temporary
/// name until [`SceneFileWriter::finish`] moves the complete file into place).
pub struct SceneFileWriter {
    file: AtomicFile,
    path: PathBuf,
    preset: Preset,
    ids: Vec<String>,
    next: usize,
    slots: BTreeMap<&'static str, Slot>,
}

/// The tensors of a scene file: name, dtype, shape of one scene's part, bytes per element.
fn tensors(g: usize) -> Vec<(&'static str, &'static str, Vec<usize>, usize)> {
    let occ = vec![dims::WAYPOINTS, dims::OUT, dims::OUT];
    vec![
        (OGM, "U8", vec![g, g, dims::STEPS, 2], 1),
        (MAP_IMAGE, "F32", vec![dims::MAP, dims::MAP, 3], 4),
        (MAP_RGB, "U8", vec![dims::MAP, dims::MAP, 3], 1),
        (VEC_FLOW, "F32", vec![g, g, 2], 4),
        (ACTORS, "F32", vec![dims::ACTORS, dims::STEPS, dims::FEATURES], 4),
        (OCCL_ACTORS, "F32", vec![dims::OCCL_ACTORS, dims::STEPS, dims::FEATURES], 4),
        (TRUTH_OBSERVED, "U8", occ.clone(), 1),
        (TRUTH_OCCLUDED, "U8", occ.clone(), 1),
        (TRUTH_FLOW_ORIGIN, "U8", occ, 1),
        (TRUTH_FLOW, "F32", vec![dims::WAYPOINTS, dims::OUT, dims::OUT, 2], 4),
    ]
}

impl SceneFileWriter {
    /// Lay out a file for the scenes `ids` (in batch order) of `preset`. The path must not end
    /// in `.gz` (a compressed stream cannot be written out of order).
    pub fn create(path: &Path, preset: Preset, ids: &[String]) -> Result<SceneFileWriter> {
        if ids.is_empty() {
            return Err(Error::other(path.display(), "no scenes to write"));
        }
        if path.extension().is_some_and(|e| e == "gz") {
            return Err(Error::other(path.display(), "a streamed scene file cannot be gzip-compressed"));
        }
        let b = ids.len();
        let mut slots = BTreeMap::new();
        let mut header = serde_json::Map::new();
        let mut meta = serde_json::Map::new();
        let ids_json = serde_json::to_string(ids).map_err(|e| Error::other("scenario_ids", e))?;
        meta.insert("scenario_ids".into(), ids_json.into());
        meta.insert("strajnet.preset".into(), preset.name().into());
        header.insert("__metadata__".into(), meta.into());
        let mut offset = 0u64;
        let mut list = tensors(preset.grid());
        list.sort_by_key(|t| t.0);
        for (name, dtype, item_shape, elem) in list {
            let item_bytes = (item_shape.iter().product::<usize>() * elem) as u64;
            let mut shape = vec![b];
            shape.extend_from_slice(&item_shape);
            let end = offset + item_bytes * b as u64;
            header.insert(name.into(), serde_json::json!({ "dtype": dtype, "shape": shape, "data_offsets": [offset, end] }));
            slots.insert(name, Slot { dtype, item_shape, item_bytes, start: offset });
            offset = end;
        }
        let mut json = serde_json::to_vec(&serde_json::Value::Object(header)).map_err(|e| Error::other("header", e))?;
        while json.len() % 8 != 0 {
            json.push(b' ');
        }
        let data_start = 8 + json.len() as u64;
        for s in slots.values_mut() {
            s.start += data_start;
        }
        let io = |e| Error::io(path.display(), e);
        let mut file = AtomicFile::create(path)?;
        file.write_all(&(json.len() as u64).to_le_bytes()).map_err(io)?;
        file.write_all(&json).map_err(io)?;
        file.file_mut()?.set_len(data_start + offset).map_err(io)?;
        Ok(SceneFileWriter { file, path: path.to_path_buf(), preset, ids: ids.to_vec(), next: 0, slots })
    }

    fn put(&mut self, name: &'static str, bytes: &[u8]) -> Result<()> {
        let slot = &self.slots[name];
        if bytes.len() as u64 != slot.item_bytes {
            return Err(Error::tensor(
                name,
                format!(
                    "{} bytes for one scene, expected {} ({} {:?})",
                    bytes.len(),
                    slot.item_bytes,
                    slot.dtype,
                    slot.item_shape
                ),
            ));
        }
        let at = slot.start + slot.item_bytes * self.next as u64;
        let io = |e| Error::io(self.path.display(), e);
        self.file.seek(SeekFrom::Start(at)).map_err(io)?;
        self.file.write_all(bytes).map_err(io)
    }

    /// Write the next scene; its id must be the next of those given to [`Self::create`].
    pub fn push(&mut self, s: &SceneSample) -> Result<()> {
        let Some(id) = self.ids.get(self.next) else {
            return Err(Error::other(self.path.display(), format!("more than the {} scenes announced", self.ids.len())));
        };
        if *id != s.scenario_id {
            return Err(Error::other(
                self.path.display(),
                format!("scene {} is `{}`, expected `{id}`", self.next, s.scenario_id),
            ));
        }
        if s.inputs.grid() != self.preset.grid() {
            return Err(Error::Config(format!(
                "scene `{}` has a {}-cell input grid, preset `{}` needs {}",
                s.scenario_id,
                s.inputs.grid(),
                self.preset,
                self.preset.grid()
            )));
        }
        let f32s = |a: &crate::tensors::Array| -> Vec<u8> { bytemuck::cast_slice(&a.data).to_vec() };
        let occ = |a: &crate::tensors::Array| -> Vec<u8> { a.data.iter().map(|&v| (v != 0.0) as u8).collect() };
        self.put(OGM, &s.ogm_u8)?;
        self.put(MAP_IMAGE, &f32s(&s.inputs.map_image))?;
        self.put(MAP_RGB, &s.map_rgb)?;
        self.put(VEC_FLOW, &f32s(&s.inputs.vec_flow))?;
        self.put(ACTORS, &f32s(&s.inputs.actors))?;
        self.put(OCCL_ACTORS, &f32s(&s.inputs.occl_actors))?;
        self.put(TRUTH_OBSERVED, &occ(&s.truth.observed_occupancy))?;
        self.put(TRUTH_OCCLUDED, &occ(&s.truth.occluded_occupancy))?;
        self.put(TRUTH_FLOW_ORIGIN, &occ(&s.truth.flow_origin_occupancy))?;
        self.put(TRUTH_FLOW, &f32s(&s.truth.flow))?;
        self.next += 1;
        Ok(())
    }

    /// Check that every announced scene was written, flush the file and move it into place.
    pub fn finish(self) -> Result<()> {
        if self.next != self.ids.len() {
            return Err(Error::other(
                self.path.display(),
                format!("{} of the {} announced scenes were written", self.next, self.ids.len()),
            ));
        }
        self.file.commit().map(drop)
    }
}
