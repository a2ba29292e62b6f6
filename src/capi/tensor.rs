//! Tensors across the boundary: [`StrajnetTensor`] (a plain description of one tensor: name,
//! dtype, shape, a pointer to its bytes and their length) and [`StrajnetTensors`] (an owned set
//! of named tensors with metadata: a safetensors file in memory, read and written by the
//! library's `TensorFile` / `TensorWriter`).

use super::error::{borrow, borrow_mut, c_str, c_string, guard, guard_free, write_out, Failure, StrajnetStatus};
use crate::error::Error;
use crate::tensors::{DType, RawTensor, TensorFile, TensorWriter};
use std::collections::{BTreeMap, HashMap};
use std::ffi::{c_char, c_void, CStr, CString};

/// An element type (the safetensors dtypes with whole-byte elements).
pub type StrajnetDtype = u32;

/// A dtype of a file that this interface has no code for (8-bit floats, ...): the tensor's bytes
/// are still readable as they are stored.
pub const STRAJNET_DTYPE_OTHER: StrajnetDtype = 0;
/// 32-bit float.
pub const STRAJNET_DTYPE_F32: StrajnetDtype = 1;
/// 16-bit IEEE float.
pub const STRAJNET_DTYPE_F16: StrajnetDtype = 2;
/// bfloat16.
pub const STRAJNET_DTYPE_BF16: StrajnetDtype = 3;
/// 64-bit float.
pub const STRAJNET_DTYPE_F64: StrajnetDtype = 4;
/// Unsigned byte.
pub const STRAJNET_DTYPE_U8: StrajnetDtype = 5;
/// Boolean, one byte (0 or 1).
pub const STRAJNET_DTYPE_BOOL: StrajnetDtype = 6;
/// Signed byte.
pub const STRAJNET_DTYPE_I8: StrajnetDtype = 7;
/// Signed 16-bit integer.
pub const STRAJNET_DTYPE_I16: StrajnetDtype = 8;
/// Unsigned 16-bit integer.
pub const STRAJNET_DTYPE_U16: StrajnetDtype = 9;
/// Signed 32-bit integer.
pub const STRAJNET_DTYPE_I32: StrajnetDtype = 10;
/// Unsigned 32-bit integer.
pub const STRAJNET_DTYPE_U32: StrajnetDtype = 11;
/// Signed 64-bit integer.
pub const STRAJNET_DTYPE_I64: StrajnetDtype = 12;
/// Unsigned 64-bit integer.
pub const STRAJNET_DTYPE_U64: StrajnetDtype = 13;

/// The most dimensions a `StrajnetTensor` describes.
pub const STRAJNET_MAX_RANK: usize = 8;

/// One tensor: a description, not an owner. Row-major (last index fastest), little-endian.
///
/// Passed in (inputs, metrics, `strajnet_tensors_set`): every field is the caller's, read during
/// the call and never kept; `byte_len` must equal the product of `shape[0..rank]` times the
/// dtype's size, so that a buffer too short for its shape is an error, not a read past its end.
/// Filled in by the library (outputs, `strajnet_tensors_get`): `name` and `data` point into
/// the library's memory, for as long as the function that filled it says.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct StrajnetTensor {
    /// The name (`"input.ogm"`, `"output.logits"`, ...), NUL-terminated UTF-8.
    pub name: *const c_char,
    /// A `STRAJNET_DTYPE_*` code.
    pub dtype: StrajnetDtype,
    /// Number of dimensions, at most `STRAJNET_MAX_RANK`.
    pub rank: usize,
    /// The dimensions, outermost first; entries past `rank` are ignored (and 0 when filled in).
    pub shape: [usize; STRAJNET_MAX_RANK],
    /// The elements (may be NULL when `byte_len` is 0).
    pub data: *const c_void,
    /// Bytes at `data`.
    pub byte_len: usize,
}

/// The safetensors dtype of a code (`None` for `STRAJNET_DTYPE_OTHER` and unknown codes).
pub(crate) fn dtype_of_code(code: StrajnetDtype) -> Option<DType> {
    Some(match code {
        STRAJNET_DTYPE_F32 => DType::F32,
        STRAJNET_DTYPE_F16 => DType::F16,
        STRAJNET_DTYPE_BF16 => DType::BF16,
        STRAJNET_DTYPE_F64 => DType::F64,
        STRAJNET_DTYPE_U8 => DType::U8,
        STRAJNET_DTYPE_BOOL => DType::BOOL,
        STRAJNET_DTYPE_I8 => DType::I8,
        STRAJNET_DTYPE_I16 => DType::I16,
        STRAJNET_DTYPE_U16 => DType::U16,
        STRAJNET_DTYPE_I32 => DType::I32,
        STRAJNET_DTYPE_U32 => DType::U32,
        STRAJNET_DTYPE_I64 => DType::I64,
        STRAJNET_DTYPE_U64 => DType::U64,
        _ => return None,
    })
}

/// The code of a safetensors dtype.
pub(crate) fn code_of_dtype(d: DType) -> StrajnetDtype {
    (1..=STRAJNET_DTYPE_U64).find(|&c| dtype_of_code(c) == Some(d)).unwrap_or(STRAJNET_DTYPE_OTHER)
}

/// How a tensor's own problem is reported: as a model input (`Error::Input`, for runs) or as
/// a named tensor (`Error::Tensor`, everywhere else).
#[derive(Clone, Copy)]
pub(crate) enum Role {
    Input,
    Tensor,
}

impl Role {
    fn error(self, name: &str, problem: String) -> Failure {
        Failure::Lib(match self {
            Role::Input => Error::input(name, problem),
            Role::Tensor => Error::tensor(name, problem),
        })
    }
}

/// The caller's tensor `t` (called `what` in NULL errors: `inputs[2]`), checked — a name, a
/// known dtype, a rank within `STRAJNET_MAX_RANK`, `byte_len` equal to what the shape needs —
/// and copied (the caller's buffer is not kept).
///
/// # Safety
/// `t.name` is NULL or a NUL-terminated string; `t.data` is NULL or valid for `t.byte_len` bytes.
pub(crate) unsafe fn copy_tensor(t: &StrajnetTensor, what: &str, role: Role) -> Result<(String, RawTensor), Failure> {
    // SAFETY: the caller's contract for `t.name`.
    let name = unsafe { c_str(t.name, &format!("{what}.name")) }?.to_string();
    let dtype = dtype_of_code(t.dtype)
        .ok_or_else(|| role.error(&name, format!("dtype code {} is not a STRAJNET_DTYPE_* code", t.dtype)))?;
    if t.rank > STRAJNET_MAX_RANK {
        return Err(role.error(&name, format!("rank {} is more than STRAJNET_MAX_RANK ({STRAJNET_MAX_RANK})", t.rank)));
    }
    let shape = t.shape[..t.rank].to_vec();
    let needed = shape
        .iter()
        .try_fold(dtype.bitsize() / 8, |n, &d| n.checked_mul(d))
        .ok_or_else(|| role.error(&name, format!("shape {shape:?} overflows the address space")))?;
    if t.byte_len != needed {
        return Err(role.error(
            &name,
            format!(
                "buffer of {} bytes, but shape {shape:?} of {dtype:?} needs {needed} (byte_len must match the shape)",
                t.byte_len
            ),
        ));
    }
    let bytes = if needed == 0 {
        Vec::new()
    } else if t.data.is_null() {
        return Err(Failure::Null(format!("{what}.data"), format!("tensor `{name}`, {needed} bytes")));
    } else {
        // SAFETY: non-NULL, and valid for `byte_len` bytes by the caller's contract.
        unsafe { std::slice::from_raw_parts(t.data.cast::<u8>(), t.byte_len) }.to_vec()
    };
    Ok((name, RawTensor { dtype, shape, bytes }))
}

/// The tensor file of `count` caller tensors at `tensors` (named `what[i]` in NULL errors);
/// a name given twice is an error.
///
/// # Safety
/// `tensors` is NULL or valid for `count` tensors, each as [`copy_tensor`] needs.
pub(crate) unsafe fn file_of_tensors(
    tensors: *const StrajnetTensor,
    count: usize,
    what: &str,
    role: Role,
) -> Result<TensorFile, Failure> {
    let list: &[StrajnetTensor] = if count == 0 {
        &[]
    } else {
        if tensors.is_null() {
            return Err(Failure::null(what));
        }
        // SAFETY: non-NULL and valid for `count` elements by the caller's contract.
        unsafe { std::slice::from_raw_parts(tensors, count) }
    };
    let mut file = TensorFile { origin: format!("the caller's `{what}`"), ..Default::default() };
    for (i, t) in list.iter().enumerate() {
        // SAFETY: each element as the caller's contract says.
        let (name, raw) = unsafe { copy_tensor(t, &format!("{what}[{i}]"), role) }?;
        if file.tensors.insert(name.clone(), raw).is_some() {
            return Err(role.error(&name, format!("given twice in `{what}`")));
        }
    }
    Ok(file)
}

/// A view of `t` (named by `name`, which must outlive the view as `t` must).
pub(crate) fn view(name: &CStr, t: &RawTensor) -> Result<StrajnetTensor, Failure> {
    let display = name.to_string_lossy();
    if t.shape.len() > STRAJNET_MAX_RANK {
        return Err(Failure::Argument(format!(
            "tensor `{display}` has rank {}, more than STRAJNET_MAX_RANK ({STRAJNET_MAX_RANK})",
            t.shape.len()
        )));
    }
    Ok(view_of_bytes(name, code_of_dtype(t.dtype), &t.shape, &t.bytes))
}

/// A view of `bytes` as a tensor of `shape` (rank at most `STRAJNET_MAX_RANK`).
pub(crate) fn view_of_bytes(name: &CStr, dtype: StrajnetDtype, shape: &[usize], bytes: &[u8]) -> StrajnetTensor {
    let mut dims = [0usize; STRAJNET_MAX_RANK];
    dims[..shape.len()].copy_from_slice(shape);
    StrajnetTensor {
        name: name.as_ptr(),
        dtype,
        rank: shape.len(),
        shape: dims,
        data: bytes.as_ptr().cast(),
        byte_len: bytes.len(),
    }
}

/// A set of named tensors with string metadata: a safetensors file in memory. Opaque; made by
/// `strajnet_tensors_new` / `_open` (and by the functions that return tensors), freed by
/// `strajnet_tensors_free`.
pub struct StrajnetTensors {
    file: TensorFile,
    /// The C names of the tensors (what views point to).
    names: BTreeMap<String, CString>,
    /// The C values of the metadata.
    meta: HashMap<String, CString>,
}

impl StrajnetTensors {
    pub(crate) fn new(file: TensorFile) -> Box<StrajnetTensors> {
        let names = file.tensors.keys().map(|k| (k.clone(), c_string(k))).collect();
        let meta = file.metadata.iter().map(|(k, v)| (k.clone(), c_string(v))).collect();
        Box::new(StrajnetTensors { file, names, meta })
    }

    /// A set from a file's bytes as the library writes them (`Inputs::write_into`, ...).
    pub(crate) fn from_writer(w: &TensorWriter, origin: &str) -> Result<Box<StrajnetTensors>, Failure> {
        Ok(Self::new(TensorFile::from_bytes(&w.to_bytes()?, origin)?))
    }

    pub(crate) fn file(&self) -> &TensorFile {
        &self.file
    }

    fn view_of(&self, name: &str) -> Result<StrajnetTensor, Failure> {
        let raw = self.file.get(name)?;
        view(&self.names[name], raw)
    }
}

/// Hand a new set to the caller through `out`.
///
/// # Safety
/// `out` is NULL or valid for a write.
pub(crate) unsafe fn give_tensors(out: *mut *mut StrajnetTensors, name: &str, set: Box<StrajnetTensors>) -> Result<(), Failure> {
    // SAFETY: the caller's contract for `out`.
    unsafe { write_out(out, name, Box::into_raw(set)) }
}

/// A new, empty set of tensors.
///
/// Ownership: `*out` is the caller's; free it with `strajnet_tensors_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_new(out: *mut *mut StrajnetTensors) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let file = TensorFile { origin: "a new tensor set".into(), ..Default::default() };
        give_tensors(out, "out", StrajnetTensors::new(file))
    })
}

/// Read a safetensors file, plain or gzip-compressed (detected by its first bytes).
///
/// Ownership: `*out` is the caller's; free it with `strajnet_tensors_free`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_open(path: *const c_char, out: *mut *mut StrajnetTensors) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let path = c_str(path, "path")?;
        give_tensors(out, "out", StrajnetTensors::new(TensorFile::open(path)?))
    })
}

/// Write the set as a safetensors file; a path ending in `.gz` is gzip-compressed. Missing
/// parent directories are created.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_write(tensors: *const StrajnetTensors, path: *const c_char) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let set = borrow(tensors, "tensors")?;
        let path = c_str(path, "path")?;
        let mut w = TensorWriter::new();
        for (name, t) in &set.file.tensors {
            w.raw(name, t.dtype, &t.shape, t.bytes.clone());
        }
        for (k, v) in &set.file.metadata {
            w.meta(k, v.clone());
        }
        Ok(w.write(path)?)
    })
}

/// The number of tensors in the set.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_count(tensors: *const StrajnetTensors, out: *mut usize) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe { write_out(out, "out", borrow(tensors, "tensors")?.file.tensors.len()) })
}

/// The tensor at `index` (0 .. count-1, in name order).
///
/// Ownership: `out->name` and `out->data` point into the set: valid until that tensor is
/// replaced or removed, or the set is freed.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_at(
    tensors: *const StrajnetTensors,
    index: usize,
    out: *mut StrajnetTensor,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let set = borrow(tensors, "tensors")?;
        let n = set.file.tensors.len();
        let name = set
            .file
            .tensors
            .keys()
            .nth(index)
            .ok_or_else(|| Failure::Argument(format!("index {index} out of range: the set holds {n} tensors")))?;
        write_out(out, "out", set.view_of(name)?)
    })
}

/// The tensor called `name`; a missing one is `STRAJNET_ERROR_TENSOR` naming it.
///
/// Ownership: as `strajnet_tensors_at`.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_get(
    tensors: *const StrajnetTensors,
    name: *const c_char,
    out: *mut StrajnetTensor,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let set = borrow(tensors, "tensors")?;
        write_out(out, "out", set.view_of(c_str(name, "name")?)?)
    })
}

/// Add a copy of `tensor` (replacing a tensor of the same name). Checked: a name, a known dtype,
/// `byte_len` equal to what the shape needs.
///
/// Ownership: the caller keeps `tensor` and its buffer; the set holds its own copy.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_set(tensors: *mut StrajnetTensors, tensor: *const StrajnetTensor) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let set = borrow_mut(tensors, "tensors")?;
        let (name, raw) = copy_tensor(borrow(tensor, "tensor")?, "tensor", Role::Tensor)?;
        set.names.insert(name.clone(), c_string(&name));
        set.file.tensors.insert(name, raw);
        Ok(())
    })
}

/// Remove the tensor called `name`; a missing one is `STRAJNET_ERROR_TENSOR` naming it.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_remove(tensors: *mut StrajnetTensors, name: *const c_char) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let set = borrow_mut(tensors, "tensors")?;
        let name = c_str(name, "name")?;
        set.file.get(name)?;
        set.file.tensors.remove(name);
        set.names.remove(name);
        Ok(())
    })
}

/// The metadata value under `key`; `*out` is NULL when the set has none.
///
/// Ownership: `*out` points into the set: valid until that key is set again or the set is freed.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_meta(
    tensors: *const StrajnetTensors,
    key: *const c_char,
    out: *mut *const c_char,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let set = borrow(tensors, "tensors")?;
        let value = set.meta.get(c_str(key, "key")?).map_or(std::ptr::null(), |v| v.as_ptr());
        write_out(out, "out", value)
    })
}

/// Set the metadata string `key` to `value` (written in the file's `__metadata__`).
///
/// Ownership: both strings are copied.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_set_meta(
    tensors: *mut StrajnetTensors,
    key: *const c_char,
    value: *const c_char,
) -> StrajnetStatus {
    // SAFETY: the interface's pointer contract (docs/c.md).
    guard(|| unsafe {
        let set = borrow_mut(tensors, "tensors")?;
        let (key, value) = (c_str(key, "key")?, c_str(value, "value")?);
        set.meta.insert(key.to_string(), c_string(value));
        set.file.metadata.insert(key.to_string(), value.to_string());
        Ok(())
    })
}

/// Free a set (NULL is a no-op). Views into it become invalid.
#[no_mangle]
pub unsafe extern "C" fn strajnet_tensors_free(tensors: *mut StrajnetTensors) {
    if tensors.is_null() {
        return;
    }
    // SAFETY: a pointer this library returned, freed once (the caller's contract).
    guard_free(|| drop(unsafe { Box::from_raw(tensors) }));
}
