//! Scenes for STrajNet: from a driving stack's own frames or Waymo Open Motion records to model
//! inputs and ground truth, and predictions back to world coordinates.
//!
//! - [`frame`]: [`Frame`], the scene as a stack has it (agents' 11-step histories, the ego, map
//!   polylines, traffic lights; world frame), and [`Scene`], a frame plus the recorded future.
//! - [`georef`]: world coordinates to input- and output-grid cells and back; occupancy and flow
//!   of the predictions at world points.
//! - [`tfrecord`]: streaming record reader (plain or gzip), both CRCs checked.
//! - [`example`], [`womd`]: `tf.Example` records into scenes; [`scenario`]: WOMD `Scenario`
//!   protos into the same scenes, by the rules of Waymo's converter ([`cxx_sort`]: libstdc++'s
//!   `std::sort`, whose order of ties the converter's agent rows follow).
//! - [`grids`]: Waymo's occupancy / flow grids for any task config.
//! - [`inputs`]: the authors' input tensors (`ogm`, `vec_flow`, `actors`, `occl_actors`).
//! - [`raster`]: our own rasteriser of the road graph (`map_image`).
//! - [`scenefile`]: a scene file written scene by scene, straight to disk.
//!
//! Every source decodes into a [`Scene`] ([`decode_record`] detects the record kind); the model
//! inputs come from its frame ([`FrameInputs`], [`Frame::inputs`]), the truth from the frame
//! and its future ([`sample`]). [`write_scene_file`] writes what `strajnet scene` writes (a
//! valid `strajnet run` input plus `truth.*`).

pub mod cxx_sort;
pub mod example;
pub mod frame;
pub mod georef;
pub mod grids;
pub mod inputs;
pub mod raster;
pub mod scenario;
pub mod scenefile;
pub mod tfrecord;
pub mod trig;
pub mod womd;

pub use frame::{Frame, Scene};

use crate::config::{dims, Preset};
use crate::error::{Error, Result};
use crate::io::{Inputs, ACTORS, MAP_IMAGE, OCCL_ACTORS, OGM, VEC_FLOW};
use crate::tensors::{check_shape, Array, TensorFile, TensorWriter};
use grids::{AgentBoxes, AgentType, GridConfig};
use std::path::Path;

/// The vehicle ground truth of the 8 waypoints on the 256 grid, batch axis first.
#[derive(Clone, Debug)]
pub struct Truth {
    /// `[B,8,256,256]`, 0.0 / 1.0: vehicles valid in the history, at the end of each waypoint.
    pub observed_occupancy: Array,
    /// `[B,8,256,256]`, 0.0 / 1.0: vehicles never valid in the history, at the end of each waypoint.
    pub occluded_occupancy: Array,
    /// `[B,8,256,256]`, 0.0 / 1.0: all vehicles at the start of each waypoint interval (where the
    /// backward flow points to).
    pub flow_origin_occupancy: Array,
    /// `[B,8,256,256,2]` backward flow (dx, dy) in cells.
    pub flow: Array,
}

/// One scene: model inputs (batch 1) and truth.
#[derive(Clone, Debug)]
pub struct SceneSample {
    /// The record's `scenario/id`.
    pub scenario_id: String,
    /// The model inputs for the preset, batch of one.
    pub inputs: Inputs,
    /// The waypoint ground truth, batch of one.
    pub truth: Truth,
    /// The full occupancy input `[1,G,G,11,2]` as 0/1 bytes (channel 1, pedestrians and
    /// cyclists, is not kept by [`Inputs`]).
    pub ogm_u8: Vec<u8>,
    /// The road map raster as RGB bytes `[1,256,256,3]` (before the int8 reading quirk).
    pub map_rgb: Vec<u8>,
}

/// Name of [`Truth::observed_occupancy`] in a scene file.
pub const TRUTH_OBSERVED: &str = "truth.observed_occupancy";
/// Name of [`Truth::occluded_occupancy`] in a scene file.
pub const TRUTH_OCCLUDED: &str = "truth.occluded_occupancy";
/// Name of [`Truth::flow_origin_occupancy`] in a scene file.
pub const TRUTH_FLOW_ORIGIN: &str = "truth.flow_origin_occupancy";
/// Name of [`Truth::flow`] in a scene file.
pub const TRUTH_FLOW: &str = "truth.flow";
/// The map raster's RGB bytes (for pictures).
pub const MAP_RGB: &str = "scene.map_rgb";

fn u8_to_f32(v: &[u8]) -> Vec<f32> {
    v.iter().map(|&b| b as f32).collect()
}

/// The model inputs of a frame, with the byte forms scene files and pictures keep.
#[derive(Clone, Debug)]
pub struct FrameInputs {
    /// The model inputs, batch of one.
    pub inputs: Inputs,
    /// The full occupancy input `[1,G,G,11,2]` as 0/1 bytes (channel 1, pedestrians and
    /// cyclists, is not kept by [`Inputs`]).
    pub ogm_u8: Vec<u8>,
    /// The road map raster as RGB bytes `[1,256,256,3]` (before the int8 reading quirk).
    pub map_rgb: Vec<u8>,
}

impl FrameInputs {
    /// Validate `frame` and build its inputs for `preset`.
    pub fn new(frame: &Frame, preset: Preset) -> Result<FrameInputs> {
        frame.validate()?;
        Ok(Self::of_valid(frame, preset))
    }

    /// The inputs of a frame that has been validated.
    fn of_valid(frame: &Frame, preset: Preset) -> FrameInputs {
        let g = preset.grid();
        let boxes = AgentBoxes::history(frame);
        let input_cfg = GridConfig::for_grid(g);
        let ogm_u8 = inputs::ogm(&boxes, &input_cfg);
        let vec_flow = inputs::vec_flow(&boxes, &input_cfg);
        let (actors, occl) = inputs::actors(frame, &boxes.sdc);
        let map_rgb = raster::map_image(frame, &boxes.sdc);
        let vehicle_ogm: Vec<f32> = ogm_u8.chunks_exact(2).map(|c| c[0] as f32).collect();
        let inputs = Inputs {
            ogm: Array::new(&[1, g, g, dims::STEPS], vehicle_ogm),
            map_image: Array::new(&[1, dims::MAP, dims::MAP, 3], raster::int8_reading(&map_rgb)),
            vec_flow: Array::new(&[1, g, g, 2], vec_flow),
            actors: Array::new(&[1, dims::ACTORS, dims::STEPS, dims::FEATURES], actors),
            occl_actors: Array::new(&[1, dims::OCCL_ACTORS, dims::STEPS, dims::FEATURES], occl),
        };
        FrameInputs { inputs, ogm_u8, map_rgb }
    }
}

/// The vehicle truth of a recorded scene: the waypoint grids of the 256 config.
pub fn truth(scene: &Scene) -> Truth {
    let boxes = AgentBoxes::recorded(scene);
    let wp = boxes.waypoints(&GridConfig::DEFAULT, AgentType::Vehicle);
    let occ = [1, dims::WAYPOINTS, dims::OUT, dims::OUT];
    Truth {
        observed_occupancy: Array::new(&occ, u8_to_f32(&wp.observed_occupancy)),
        occluded_occupancy: Array::new(&occ, u8_to_f32(&wp.occluded_occupancy)),
        flow_origin_occupancy: Array::new(&occ, u8_to_f32(&wp.flow_origin_occupancy)),
        flow: Array::new(&[1, dims::WAYPOINTS, dims::OUT, dims::OUT, 2], wp.flow),
    }
}

/// Build one sample (inputs and truth) from a recorded scene.
pub fn sample(scene: &Scene, preset: Preset) -> Result<SceneSample> {
    scene.validate()?;
    let FrameInputs { inputs, ogm_u8, map_rgb } = FrameInputs::of_valid(&scene.frame, preset);
    Ok(SceneSample { scenario_id: scene.frame.scenario_id.clone(), inputs, truth: truth(scene), ogm_u8, map_rgb })
}

/// Decode one record's payload, a serialized `tf.Example` or WOMD `Scenario` (told apart by
/// [`womd::scenario_record_id`]), into a scene. `index` is used in error messages.
pub fn decode_record(payload: &[u8], index: usize) -> Result<Scene> {
    if womd::scenario_record_id(payload).is_some() {
        scenario::decode(payload, index)
    } else {
        womd::decode(payload, index)
    }
}

/// The scenario id of one record's payload (`tf.Example` or `Scenario`), without decoding
/// the rest.
pub fn record_scenario_id(payload: &[u8], index: usize) -> Result<String> {
    match womd::scenario_record_id(payload) {
        Some(id) => Ok(id),
        None => womd::scenario_id(payload, index),
    }
}

/// Build one sample from one record's payload (a serialized `tf.Example` or `Scenario`).
/// `index` is used in error messages.
pub fn sample_from_record(payload: &[u8], index: usize, preset: Preset) -> Result<SceneSample> {
    sample(&decode_record(payload, index)?, preset)
}

/// Stream samples from a TFRecord file (plain or gzip), one record at a time.
pub fn samples(path: &Path, preset: Preset) -> Result<impl Iterator<Item = Result<SceneSample>>> {
    let reader = tfrecord::open(path)?;
    let origin = path.display().to_string();
    Ok(reader.map(move |rec| {
        let rec = rec?;
        sample_from_record(&rec.payload, rec.index, preset).map_err(|e| e.with_origin(&origin))
    }))
}

/// Scenes collected for one scene file, already in their on-disk form (so a long batch costs
/// its file size in memory, not the f32 model tensors).
pub struct SceneBatch {
    preset: Preset,
    ids: Vec<String>,
    ogm: Vec<u8>,
    map_image: Vec<u8>,
    map_rgb: Vec<u8>,
    vec_flow: Vec<u8>,
    actors: Vec<u8>,
    occl_actors: Vec<u8>,
    observed: Vec<u8>,
    occluded: Vec<u8>,
    flow_origin: Vec<u8>,
    flow: Vec<u8>,
}

fn f32_bytes(out: &mut Vec<u8>, a: &Array) {
    out.extend_from_slice(bytemuck::cast_slice(&a.data));
}

fn occ_bytes(out: &mut Vec<u8>, a: &Array) {
    out.extend(a.data.iter().map(|&v| (v != 0.0) as u8));
}

impl SceneBatch {
    /// An empty batch of `preset` scenes.
    pub fn new(preset: Preset) -> SceneBatch {
        SceneBatch {
            preset,
            ids: Vec::new(),
            ogm: Vec::new(),
            map_image: Vec::new(),
            map_rgb: Vec::new(),
            vec_flow: Vec::new(),
            actors: Vec::new(),
            occl_actors: Vec::new(),
            observed: Vec::new(),
            occluded: Vec::new(),
            flow_origin: Vec::new(),
            flow: Vec::new(),
        }
    }

    /// Number of scenes pushed.
    pub fn len(&self) -> usize {
        self.ids.len()
    }
    /// Whether no scene has been pushed.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
    /// The scenes' scenario ids, in push order.
    pub fn scenario_ids(&self) -> &[String] {
        &self.ids
    }

    /// Append one scene (its inputs must have the preset's grid).
    pub fn push(&mut self, s: &SceneSample) -> Result<()> {
        let g = self.preset.grid();
        if s.inputs.grid() != g || s.inputs.batch() != 1 || s.ogm_u8.len() != g * g * dims::STEPS * 2 {
            return Err(Error::Config(format!(
                "scene `{}` has a {}-cell input grid, preset `{}` needs {g}",
                s.scenario_id,
                s.inputs.grid(),
                self.preset
            )));
        }
        self.ids.push(s.scenario_id.clone());
        self.ogm.extend_from_slice(&s.ogm_u8);
        f32_bytes(&mut self.map_image, &s.inputs.map_image);
        self.map_rgb.extend_from_slice(&s.map_rgb);
        f32_bytes(&mut self.vec_flow, &s.inputs.vec_flow);
        f32_bytes(&mut self.actors, &s.inputs.actors);
        f32_bytes(&mut self.occl_actors, &s.inputs.occl_actors);
        occ_bytes(&mut self.observed, &s.truth.observed_occupancy);
        occ_bytes(&mut self.occluded, &s.truth.occluded_occupancy);
        occ_bytes(&mut self.flow_origin, &s.truth.flow_origin_occupancy);
        f32_bytes(&mut self.flow, &s.truth.flow);
        Ok(())
    }

    /// Write the scene file: `input.*` with the names and dtypes [`Inputs::from_file`] reads
    /// (both channels of `input.ogm`), `truth.*`, `scene.map_rgb`, metadata `scenario_ids` and
    /// `strajnet.preset`.
    pub fn write(self, path: &Path) -> Result<()> {
        use crate::tensors::DType;
        if self.is_empty() {
            return Err(Error::other(path.display(), "no scenes to write"));
        }
        let (b, g) = (self.len(), self.preset.grid());
        let occ = [b, dims::WAYPOINTS, dims::OUT, dims::OUT];
        let mut w = TensorWriter::new();
        w.raw(OGM, DType::U8, &[b, g, g, dims::STEPS, 2], self.ogm);
        w.raw(MAP_IMAGE, DType::F32, &[b, dims::MAP, dims::MAP, 3], self.map_image);
        w.raw(MAP_RGB, DType::U8, &[b, dims::MAP, dims::MAP, 3], self.map_rgb);
        w.raw(VEC_FLOW, DType::F32, &[b, g, g, 2], self.vec_flow);
        w.raw(ACTORS, DType::F32, &[b, dims::ACTORS, dims::STEPS, dims::FEATURES], self.actors);
        w.raw(OCCL_ACTORS, DType::F32, &[b, dims::OCCL_ACTORS, dims::STEPS, dims::FEATURES], self.occl_actors);
        w.raw(TRUTH_OBSERVED, DType::U8, &occ, self.observed);
        w.raw(TRUTH_OCCLUDED, DType::U8, &occ, self.occluded);
        w.raw(TRUTH_FLOW_ORIGIN, DType::U8, &occ, self.flow_origin);
        w.raw(TRUTH_FLOW, DType::F32, &[b, dims::WAYPOINTS, dims::OUT, dims::OUT, 2], self.flow);
        w.meta("scenario_ids", serde_json::to_string(&self.ids).map_err(|e| Error::other("scenario_ids", e))?);
        w.meta("strajnet.preset", self.preset.name());
        w.write(path)
    }
}

/// Write samples batched along the first axis: `input.*` (as [`Inputs::write_into`] does, but
/// with both channels of `input.ogm`), `truth.*` (U8 occupancies, F32 flow), `scene.map_rgb`,
/// metadata `scenario_ids` = JSON list in batch order, and `strajnet.preset`.
pub fn write_scene_file(samples: &[SceneSample], preset: Preset, path: &Path) -> Result<()> {
    let mut batch = SceneBatch::new(preset);
    for s in samples {
        batch.push(s)?;
    }
    batch.write(path)
}

/// Read back the truth of a scene file (batch axis first).
pub fn read_truth(file: &TensorFile) -> Result<Truth> {
    let occ = |name: &str| -> Result<Array> {
        let a = file.f32_of(name, &[crate::tensors::DType::U8, crate::tensors::DType::BOOL, crate::tensors::DType::F32])?;
        check_shape(name, &a.shape, &[None, Some(dims::WAYPOINTS), Some(dims::OUT), Some(dims::OUT)])?;
        if let Some(v) = a.data.iter().find(|&&v| v != 0.0 && v != 1.0) {
            return Err(Error::tensor(name, format!("value {v} is not 0 or 1")));
        }
        Ok(a)
    };
    let observed_occupancy = occ(TRUTH_OBSERVED)?;
    let b = observed_occupancy.shape[0];
    let same_batch = |name: &str, a: Array| -> Result<Array> {
        if a.shape[0] != b {
            return Err(Error::tensor(name, format!("batch size {} differs from `{TRUTH_OBSERVED}`'s {b}", a.shape[0])));
        }
        Ok(a)
    };
    let occluded_occupancy = same_batch(TRUTH_OCCLUDED, occ(TRUTH_OCCLUDED)?)?;
    let flow_origin_occupancy = same_batch(TRUTH_FLOW_ORIGIN, occ(TRUTH_FLOW_ORIGIN)?)?;
    let flow = file.f32(TRUTH_FLOW)?;
    check_shape(TRUTH_FLOW, &flow.shape, &[None, Some(dims::WAYPOINTS), Some(dims::OUT), Some(dims::OUT), Some(2)])?;
    crate::tensors::check_finite(TRUTH_FLOW, &flow)?;
    let flow = same_batch(TRUTH_FLOW, flow)?;
    Ok(Truth { observed_occupancy, occluded_occupancy, flow_origin_occupancy, flow })
}

/// The scenario ids of a scene file, in batch order.
pub fn scenario_ids(file: &TensorFile) -> Result<Vec<String>> {
    let raw = file.meta("scenario_ids").ok_or_else(|| Error::format(&file.origin, "no `scenario_ids` metadata"))?;
    serde_json::from_str(raw).map_err(|e| Error::format(&file.origin, format!("metadata `scenario_ids`: {e}")))
}
