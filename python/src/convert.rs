//! numpy arrays in and out.
//!
//! Inputs: the named arrays of a Python mapping become an in-memory
//! [`strajnet::tensors::TensorFile`], so the library's own readers (`Inputs::from_file`,
//! `PredictionBatch::from_file`, `TruthBatch::from_file`) apply their dtype, shape and value
//! rules to a dict exactly as to a file. Outputs: a `Vec` moves into a numpy array (no copy).

use crate::errors::tensor_error;
use numpy::{Element, PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::collections::BTreeMap;
use strajnet::tensors::{DType, RawTensor, TensorFile};

#[cfg(target_endian = "big")]
compile_error!("the numpy conversion assumes a little-endian target (safetensors byte order)");

/// The arrays of `mapping` named in `names` (absent names are left out: the library's reader
/// reports a missing tensor by name), as a tensor file whose errors say `origin`.
pub fn tensor_file(mapping: &Bound<'_, PyAny>, names: &[&str], origin: &str) -> PyResult<TensorFile> {
    let mut tensors = BTreeMap::new();
    for &name in names {
        if mapping.contains(name)? {
            let value = mapping.get_item(name)?;
            tensors.insert(name.to_string(), raw_tensor(name, &value)?);
        }
    }
    Ok(TensorFile { origin: origin.to_string(), metadata: Default::default(), tensors })
}

/// Whether the mapping has key `name`.
pub fn has(mapping: &Bound<'_, PyAny>, name: &str) -> PyResult<bool> {
    mapping.contains(name)
}

fn bytes_of<T: bytemuck::Pod + Element>(a: &Bound<'_, PyArrayDyn<T>>, name: &str) -> PyResult<Vec<u8>> {
    let ro = a.try_readonly().map_err(|e| tensor_error(name, format!("cannot be read: {e}")))?;
    // `as_slice` also accepts Fortran order (memory order): only C order is read as it lies.
    Ok(match ro.as_slice() {
        Ok(s) if a.is_c_contiguous() => bytemuck::cast_slice(s).to_vec(),
        // Otherwise gather in logical (row-major) order.
        _ => {
            let v: Vec<T> = ro.as_array().iter().copied().collect();
            bytemuck::cast_slice(&v).to_vec()
        }
    })
}

/// One array (anything `numpy.asarray` accepts) as the bytes of a safetensors tensor.
pub fn raw_tensor(name: &str, value: &Bound<'_, PyAny>) -> PyResult<RawTensor> {
    let py = value.py();
    let arr = match value.cast::<PyUntypedArray>() {
        Ok(a) => a.clone(),
        Err(_) => {
            let converted = py
                .import("numpy")?
                .call_method1("asarray", (value,))
                .map_err(|e| tensor_error(name, format!("is not an array ({e})")))?;
            converted.cast_into::<PyUntypedArray>().map_err(|_| tensor_error(name, "is not an array"))?
        }
    };
    let shape = arr.shape().to_vec();
    macro_rules! pod {
        ($t:ty, $d:expr) => {
            if let Ok(a) = arr.cast::<PyArrayDyn<$t>>() {
                return Ok(RawTensor { dtype: $d, shape, bytes: bytes_of(a, name)? });
            }
        };
    }
    pod!(f32, DType::F32);
    pod!(u8, DType::U8);
    pod!(half::f16, DType::F16);
    pod!(f64, DType::F64);
    pod!(i8, DType::I8);
    pod!(i16, DType::I16);
    pod!(i32, DType::I32);
    pod!(i64, DType::I64);
    pod!(u16, DType::U16);
    pod!(u32, DType::U32);
    pod!(u64, DType::U64);
    if let Ok(a) = arr.cast::<PyArrayDyn<bool>>() {
        let ro = a.try_readonly().map_err(|e| tensor_error(name, format!("cannot be read: {e}")))?;
        let bytes = match ro.as_slice() {
            Ok(s) if a.is_c_contiguous() => s.iter().map(|&b| b as u8).collect(),
            _ => ro.as_array().iter().map(|&b| b as u8).collect(),
        };
        return Ok(RawTensor { dtype: DType::BOOL, shape, bytes });
    }
    let dtype = arr.dtype().str().map(|s| s.to_string()).unwrap_or_else(|_| "?".into());
    Err(tensor_error(name, format!("numpy dtype {dtype} is not supported (use uint8, bool, float16 or float32)")))
}

/// A vector moved into a numpy array of `shape` (no copy).
pub fn array<'py, T: Element>(py: Python<'py>, data: Vec<T>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, data).reshape(shape.to_vec())?.into_any())
}

/// A library array (f32) moved into numpy.
pub fn f32_array<'py>(py: Python<'py>, a: strajnet::tensors::Array) -> PyResult<Bound<'py, PyAny>> {
    array(py, a.data, &a.shape)
}

/// 0/1 f32 occupancies as a uint8 numpy array (the dtype of a scene file's `truth.*`).
pub fn occupancy_u8<'py>(py: Python<'py>, a: &strajnet::tensors::Array) -> PyResult<Bound<'py, PyAny>> {
    array(py, a.data.iter().map(|&v| (v != 0.0) as u8).collect(), &a.shape)
}
