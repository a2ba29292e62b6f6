//! `strajnet.load` / `strajnet.save`: safetensors files (plain or gzip) as dicts of numpy arrays.

use crate::convert::{array, raw_tensor};
use crate::errors::lib;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::collections::HashMap;
use std::path::PathBuf;
use strajnet::tensors::{DType, RawTensor, TensorFile, TensorWriter};

fn to_numpy<'py>(py: Python<'py>, name: &str, t: RawTensor) -> PyResult<Bound<'py, PyAny>> {
    let shape = t.shape.clone();
    macro_rules! pod {
        ($t:ty) => {
            array::<$t>(py, bytemuck::pod_collect_to_vec(&t.bytes), &shape)
        };
    }
    match t.dtype {
        DType::U8 => array(py, t.bytes, &shape),
        DType::BOOL => array(py, t.bytes.iter().map(|&b| b != 0).collect::<Vec<bool>>(), &shape),
        DType::F32 => pod!(f32),
        DType::F16 => pod!(half::f16),
        DType::F64 => pod!(f64),
        DType::I8 => pod!(i8),
        DType::I16 => pod!(i16),
        DType::I32 => pod!(i32),
        DType::I64 => pod!(i64),
        DType::U16 => pod!(u16),
        DType::U32 => pod!(u32),
        DType::U64 => pod!(u64),
        d => Err(crate::errors::tensor_error(name, format!("dtype {d:?} has no numpy equivalent here"))),
    }
}

/// Native `load`: (tensors, metadata).
#[pyfunction]
pub fn load<'py>(py: Python<'py>, path: PathBuf) -> PyResult<(Bound<'py, PyDict>, HashMap<String, String>)> {
    let file: TensorFile = py.detach(|| lib(|| TensorFile::open(&path)))?;
    let d = PyDict::new(py);
    for (name, t) in file.tensors {
        let a = to_numpy(py, &name, t)?;
        d.set_item(name, a)?;
    }
    Ok((d, file.metadata))
}

/// Native `save`: `names` and `arrays` in the same order.
#[pyfunction]
#[pyo3(signature = (path, names, arrays, metadata=None))]
pub fn save(
    py: Python<'_>,
    path: PathBuf,
    names: Vec<String>,
    arrays: &Bound<'_, PyList>,
    metadata: Option<HashMap<String, String>>,
) -> PyResult<()> {
    let mut w = TensorWriter::new();
    for (name, a) in names.iter().zip(arrays.iter()) {
        let t = raw_tensor(name, &a)?;
        w.raw(name, t.dtype, &t.shape, t.bytes);
    }
    for (k, v) in metadata.unwrap_or_default() {
        w.meta(&k, v);
    }
    py.detach(|| lib(|| w.write(&path)))
}
