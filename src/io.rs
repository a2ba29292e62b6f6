//! Model inputs and outputs (MODEL.md sections 3 and 12), read from and written to safetensors.

use crate::config::{dims, Preset};
use crate::error::{Error, Result};
use crate::tensors::{check_finite, check_shape, Array, DType, TensorFile, TensorWriter};
use std::collections::BTreeMap;

/// The model's inputs for a batch of B scenes (only what the model uses: `centerlines` is not).
#[derive(Clone, Debug)]
pub struct Inputs {
    /// Vehicle occupancy, `[B,G,G,11]` (channel 0 of the file's `input.ogm [B,G,G,11,2]`; the
    /// pedestrian/cyclist channel is ignored by the model, MODEL.md section 15.5).
    pub ogm: Array,
    /// `[B,256,256,3]`, int8 codes / 256.
    pub map_image: Array,
    /// `[B,G,G,2]` backward flow in cells.
    pub vec_flow: Array,
    /// `[B,48,11,8]`.
    pub actors: Array,
    /// `[B,16,11,8]`.
    pub occl_actors: Array,
}

/// Name of the occupancy input `[B,G,G,11,2]` in a file (see [`Inputs::ogm`]).
pub const OGM: &str = "input.ogm";
/// Name of [`Inputs::map_image`] in a file.
pub const MAP_IMAGE: &str = "input.map_image";
/// Name of [`Inputs::vec_flow`] in a file.
pub const VEC_FLOW: &str = "input.vec_flow";
/// Name of [`Inputs::actors`] in a file.
pub const ACTORS: &str = "input.actors";
/// Name of [`Inputs::occl_actors`] in a file.
pub const OCCL_ACTORS: &str = "input.occl_actors";

impl Inputs {
    /// Batch size `B`.
    pub fn batch(&self) -> usize {
        self.ogm.shape[0]
    }
    /// Input grid side G.
    pub fn grid(&self) -> usize {
        self.ogm.shape[1]
    }

    /// The tensor of graph input `name` (`input.ogm`, ...).
    pub fn by_name(&self, name: &str) -> Option<&Array> {
        match name {
            OGM => Some(&self.ogm),
            MAP_IMAGE => Some(&self.map_image),
            VEC_FLOW => Some(&self.vec_flow),
            ACTORS => Some(&self.actors),
            OCCL_ACTORS => Some(&self.occl_actors),
            _ => None,
        }
    }

    /// Read and check the `input.*` tensors of a file (other tensors are ignored). The grid size
    /// must be that of a preset; whether it fits the chosen preset is checked by the engine.
    pub fn from_file(file: &TensorFile) -> Result<Inputs> {
        Self::read_file(file).map_err(Error::into_input)
    }

    fn read_file(file: &TensorFile) -> Result<Inputs> {
        let float = [DType::F32, DType::F16];
        // ogm: U8 / BOOL / F32, [B,G,G,11,2]
        let raw = file.get(OGM)?;
        let ogm5 = match raw.dtype {
            DType::U8 | DType::BOOL | DType::F32 => file.f32_of(OGM, &[raw.dtype])?,
            d => return Err(Error::tensor(OGM, format!("dtype {d:?} is not supported (expected U8, BOOL or F32)"))),
        };
        check_shape(OGM, &ogm5.shape, &[None, None, None, Some(dims::STEPS), Some(2)])?;
        let (b, g) = (ogm5.shape[0], ogm5.shape[1]);
        if b == 0 {
            return Err(Error::tensor(OGM, "batch size 0"));
        }
        if ogm5.shape[2] != g || Preset::from_grid(g).is_none() {
            return Err(Error::tensor(
                OGM,
                format!("grid {}x{} fits no preset (256x256: paper, 512x512: challenge)", ogm5.shape[1], ogm5.shape[2]),
            ));
        }
        check_finite(OGM, &ogm5)?;
        let ogm = Array::new(&[b, g, g, dims::STEPS], ogm5.data.iter().step_by(2).copied().collect());

        let read = |name: &str, shape: &[usize]| -> Result<Array> {
            let a = file.f32_of(name, &float)?;
            let mut exp = vec![Some(b)];
            exp.extend(shape.iter().map(|&d| Some(d)));
            check_shape(name, &a.shape, &exp).map_err(|e| match a.shape.first() {
                Some(&b2) if b2 != b && a.shape.len() == exp.len() => {
                    Error::tensor(name, format!("batch size {b2} differs from `{OGM}`'s {b}"))
                }
                _ => e,
            })?;
            check_finite(name, &a)?;
            Ok(a)
        };
        Ok(Inputs {
            map_image: read(MAP_IMAGE, &[dims::MAP, dims::MAP, 3])?,
            vec_flow: read(VEC_FLOW, &[g, g, 2])?,
            actors: read(ACTORS, &[dims::ACTORS, dims::STEPS, dims::FEATURES])?,
            occl_actors: read(OCCL_ACTORS, &[dims::OCCL_ACTORS, dims::STEPS, dims::FEATURES])?,
            ogm,
        })
    }

    /// Open and read an input file (see [`Inputs::from_file`]).
    pub fn open(path: impl AsRef<std::path::Path>) -> Result<Inputs> {
        Self::from_file(&TensorFile::open(path)?)
    }

    /// Batch item `i` as a batch of one.
    pub fn item(&self, i: usize) -> Inputs {
        let one = |a: &Array| {
            let it = a.item(i);
            Array::stack(&[it])
        };
        Inputs {
            ogm: one(&self.ogm),
            map_image: one(&self.map_image),
            vec_flow: one(&self.vec_flow),
            actors: one(&self.actors),
            occl_actors: one(&self.occl_actors),
        }
    }

    /// Stack inputs of equal grid along the batch axis.
    pub fn concat(items: &[Inputs]) -> Result<Inputs> {
        let g = items[0].grid();
        if let Some(bad) = items.iter().find(|x| x.grid() != g) {
            return Err(Error::input(OGM, format!("cannot batch grids {g} and {}", bad.grid())));
        }
        let cat = |f: &dyn Fn(&Inputs) -> &Array| {
            let mut shape = f(&items[0]).shape.clone();
            shape[0] = items.iter().map(|x| f(x).shape[0]).sum();
            let data = items.iter().flat_map(|x| f(x).data.iter().copied()).collect();
            Array::new(&shape, data)
        };
        Ok(Inputs {
            ogm: cat(&|x| &x.ogm),
            map_image: cat(&|x| &x.map_image),
            vec_flow: cat(&|x| &x.vec_flow),
            actors: cat(&|x| &x.actors),
            occl_actors: cat(&|x| &x.occl_actors),
        })
    }

    /// Write as a valid `run` input (ogm as U8 `[B,G,G,11,2]` with an empty second channel).
    pub fn write_into(&self, w: &mut TensorWriter) {
        let (b, g) = (self.batch(), self.grid());
        let mut ogm = vec![0u8; self.ogm.len() * 2];
        for (i, &v) in self.ogm.data.iter().enumerate() {
            ogm[2 * i] = (v != 0.0) as u8;
        }
        w.u8(OGM, &[b, g, g, dims::STEPS, 2], &ogm);
        w.array(MAP_IMAGE, &self.map_image);
        w.array(VEC_FLOW, &self.vec_flow);
        w.array(ACTORS, &self.actors);
        w.array(OCCL_ACTORS, &self.occl_actors);
    }

    /// Deterministic synthetic inputs of the right shapes (a few occupied cells, small flows, a map
    /// pattern and some valid actors), so that every branch of the model does real work: what
    /// `strajnet bench`, the benchmarks and the tests run on.
    pub fn synthetic(preset: Preset, batch: usize) -> Inputs {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let g = preset.grid();
        let mut arr = |shape: &[usize], f: &mut dyn FnMut(f64) -> f32| {
            let n = shape.iter().product();
            Array::new(shape, (0..n).map(|_| f(next())).collect())
        };
        Inputs {
            ogm: arr(&[batch, g, g, dims::STEPS], &mut |u| (u < 0.05) as u8 as f32),
            map_image: arr(&[batch, dims::MAP, dims::MAP, 3], &mut |u| ((u * 256.0).floor() as f32 - 128.0) / 256.0),
            vec_flow: arr(&[batch, g, g, 2], &mut |u| ((u * 64.0).floor() as f32 - 32.0) / 16.0),
            actors: arr(&[batch, dims::ACTORS, dims::STEPS, dims::FEATURES], &mut |u| {
                if u < 0.3 {
                    0.0
                } else {
                    (u as f32 - 0.5) * 4.0
                }
            }),
            occl_actors: arr(&[batch, dims::OCCL_ACTORS, dims::STEPS, dims::FEATURES], &mut |u| {
                if u < 0.5 {
                    0.0
                } else {
                    (u as f32 - 0.5) * 4.0
                }
            }),
        }
    }
}

/// The model's outputs.
#[derive(Clone, Debug)]
pub struct Outputs {
    /// `[B,256,256,32]`, channel `4k + c` (MODEL.md section 12).
    pub logits: Array,
    /// `inter.*` tensors (full size, batch axis first) when asked for.
    pub intermediates: BTreeMap<String, Array>,
}

/// The logistic function `1 / (1 + e^-x)`, turning occupancy logits into probabilities.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl Outputs {
    /// Batch size `B`.
    pub fn batch(&self) -> usize {
        self.logits.shape[0]
    }

    /// Channel `c` of every waypoint, `[B,8,256,256]`, through `f`.
    fn per_waypoint(&self, c: usize, f: impl Fn(f32) -> f32) -> Array {
        let (b, n) = (self.batch(), dims::OUT * dims::OUT);
        let mut out = vec![0.0; b * dims::WAYPOINTS * n];
        for bi in 0..b {
            for p in 0..n {
                let src = &self.logits.data[(bi * n + p) * dims::LOGITS..][..dims::LOGITS];
                for k in 0..dims::WAYPOINTS {
                    out[(bi * dims::WAYPOINTS + k) * n + p] = f(src[4 * k + c]);
                }
            }
        }
        Array::new(&[b, dims::WAYPOINTS, dims::OUT, dims::OUT], out)
    }

    /// `sigmoid` of the observed-vehicle logits, `[B,8,256,256]`.
    pub fn observed_occupancy(&self) -> Array {
        self.per_waypoint(0, sigmoid)
    }
    /// `sigmoid` of the occluded-vehicle logits, `[B,8,256,256]`.
    pub fn occluded_occupancy(&self) -> Array {
        self.per_waypoint(1, sigmoid)
    }
    /// Backward flow in cells, `[B,8,256,256,2]` (dx, dy).
    pub fn flow(&self) -> Array {
        let (dx, dy) = (self.per_waypoint(2, |v| v), self.per_waypoint(3, |v| v));
        let mut shape = dx.shape.clone();
        shape.push(2);
        let data = dx.data.iter().zip(&dy.data).flat_map(|(&a, &b)| [a, b]).collect();
        Array::new(&shape, data)
    }

    /// The output file's tensors: `output.logits` and the derived probabilities and flow.
    pub fn write_into(&self, w: &mut TensorWriter) {
        w.array("output.logits", &self.logits);
        w.array("output.observed_occupancy", &self.observed_occupancy());
        w.array("output.occluded_occupancy", &self.occluded_occupancy());
        w.array("output.flow", &self.flow());
        for (name, a) in &self.intermediates {
            w.array(name, a);
        }
    }
}
