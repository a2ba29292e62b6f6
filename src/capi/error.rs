//! Status codes, the thread-local last error, and the guard every exported function runs its
//! body under (no panic crosses the boundary; every failure becomes a status and a message).

use std::cell::RefCell;
use std::ffi::{c_char, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// What a call did: `STRAJNET_OK` (0) or the kind of failure, with the message in
/// `strajnet_last_error()`. The codes are stable; new ones may be added.
pub type StrajnetStatus = i32;

/// Success.
pub const STRAJNET_OK: StrajnetStatus = 0;
/// A required pointer argument (a handle, an out-parameter, an array) is NULL; the message names it.
pub const STRAJNET_ERROR_NULL: StrajnetStatus = 1;
/// An argument is out of range: an unknown enum code, an index past the end, a string that is
/// not UTF-8, a shape of more than `STRAJNET_MAX_RANK` dimensions, a buffer length that does not
/// match a shape.
pub const STRAJNET_ERROR_ARGUMENT: StrajnetStatus = 2;
/// A model input tensor is wrong (missing, wrong dtype or shape, buffer too short, non-finite
/// values); the message names the `input.*` tensor.
pub const STRAJNET_ERROR_INPUT: StrajnetStatus = 3;
/// A frame is malformed; the message names the field (`agents/x`, `ego`, `map/type`, ...).
pub const STRAJNET_ERROR_FRAME: StrajnetStatus = 4;
/// Another named tensor is wrong (a prediction, the truth, a tensor of a file); the message names it.
pub const STRAJNET_ERROR_TENSOR: StrajnetStatus = 5;
/// The weights do not fit the preset (every problem listed in the message) or hold bad values.
pub const STRAJNET_ERROR_WEIGHTS: StrajnetStatus = 6;
/// A file cannot be read or written; the message names it and says what the system said.
pub const STRAJNET_ERROR_IO: StrajnetStatus = 7;
/// A file is not what it claims to be (not safetensors, a corrupt gzip stream or checkpoint).
pub const STRAJNET_ERROR_FORMAT: StrajnetStatus = 8;
/// The preset, batch or options are inconsistent (a preset that does not fit the input grid,
/// precision f16 on the CPU backend, a waypoint out of range, ...).
pub const STRAJNET_ERROR_CONFIG: StrajnetStatus = 9;
/// The GPU failed: no adapter, limits too small, out of memory, device lost, validation.
pub const STRAJNET_ERROR_GPU: StrajnetStatus = 10;
/// The session is running on another thread: a session serves one thread at a time.
pub const STRAJNET_ERROR_BUSY: StrajnetStatus = 11;
/// The call needs a state the handle is not in (reading outputs before any run).
pub const STRAJNET_ERROR_STATE: StrajnetStatus = 12;
/// A bug in the library (a panic caught at the boundary, or an invariant of the engine that
/// failed); the message has its text.
pub const STRAJNET_ERROR_INTERNAL: StrajnetStatus = 13;
/// Any other failure of the library's pipelines, with its context.
pub const STRAJNET_ERROR_OTHER: StrajnetStatus = 14;

/// Why a call failed: a library error, or one the C layer finds itself.
#[derive(Debug)]
pub(crate) enum Failure {
    Lib(crate::Error),
    /// The named argument is NULL; the second string says more (what it should hold), or is empty.
    Null(String, String),
    /// An argument out of range, with the message.
    Argument(String),
    Busy,
    State(String),
}

impl From<crate::Error> for Failure {
    fn from(e: crate::Error) -> Self {
        Failure::Lib(e)
    }
}

/// The status of a library error.
fn lib_status(e: &crate::Error) -> StrajnetStatus {
    use crate::Error as E;
    match e {
        E::Io { .. } => STRAJNET_ERROR_IO,
        E::Format { .. } | E::Record { .. } => STRAJNET_ERROR_FORMAT,
        E::Input { .. } => STRAJNET_ERROR_INPUT,
        E::Frame { .. } => STRAJNET_ERROR_FRAME,
        E::Weight { .. } | E::Weights(_) => STRAJNET_ERROR_WEIGHTS,
        E::Tensor { .. } => STRAJNET_ERROR_TENSOR,
        E::Config(_) => STRAJNET_ERROR_CONFIG,
        E::Internal(_) => STRAJNET_ERROR_INTERNAL,
        E::NoAdapter(_) | E::DeviceLimits(_) | E::OutOfMemory(_) | E::DeviceLost(_) | E::Validation(_) => STRAJNET_ERROR_GPU,
        _ => STRAJNET_ERROR_OTHER,
    }
}

impl Failure {
    /// The argument `name` is NULL.
    pub(crate) fn null(name: impl Into<String>) -> Failure {
        Failure::Null(name.into(), String::new())
    }

    fn status_and_message(self) -> (StrajnetStatus, String) {
        match self {
            Failure::Lib(e) => (lib_status(&e), e.to_string().trim_end().to_string()),
            Failure::Null(name, more) if more.is_empty() => (STRAJNET_ERROR_NULL, format!("`{name}` is NULL")),
            Failure::Null(name, more) => (STRAJNET_ERROR_NULL, format!("`{name}` is NULL ({more})")),
            Failure::Argument(m) => (STRAJNET_ERROR_ARGUMENT, m),
            Failure::Busy => (
                STRAJNET_ERROR_BUSY,
                "the session is running on another thread (a session serves one thread at a time: open one per thread)".into(),
            ),
            Failure::State(m) => (STRAJNET_ERROR_STATE, m),
        }
    }
}

thread_local! {
    /// The message of this thread's last failed call (what `strajnet_last_error` returns).
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_last_error(message: String) {
    // A message never holds a NUL in practice (names and paths come from C strings); drop any.
    let c = CString::new(message.replace('\0', "")).unwrap_or_default();
    LAST_ERROR.with_borrow_mut(|slot| *slot = c);
}

/// The text of a caught panic's payload.
fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Run an exported function's body: its failure (or a panic) becomes a status code and this
/// thread's last error; success is `STRAJNET_OK` and leaves the last error as it was.
pub(crate) fn guard(body: impl FnOnce() -> Result<(), Failure>) -> StrajnetStatus {
    let (status, message) = match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => return STRAJNET_OK,
        Ok(Err(failure)) => failure.status_and_message(),
        Err(payload) => (STRAJNET_ERROR_INTERNAL, format!("internal error (a bug in strajnet): {}", panic_text(&*payload))),
    };
    set_last_error(message);
    status
}

/// Run a `_free` function's body: a panic in a destructor is caught and dropped (there is no
/// status to return it in, and unwinding into C is not an option).
pub(crate) fn guard_free(body: impl FnOnce()) {
    if let Err(payload) = catch_unwind(AssertUnwindSafe(body)) {
        set_last_error(format!("internal error while freeing (a bug in strajnet): {}", panic_text(&*payload)));
    }
}

/// `*ptr` borrowed, or [`Failure::Null`] naming `name`.
///
/// # Safety
/// `ptr` is NULL or points to a live `T` that outlives `'a`.
pub(crate) unsafe fn borrow<'a, T>(ptr: *const T, name: &str) -> Result<&'a T, Failure> {
    // SAFETY: the caller's contract (a live T or NULL, checked here).
    unsafe { ptr.as_ref() }.ok_or_else(|| Failure::null(name))
}

/// `*ptr` borrowed mutably, or [`Failure::Null`] naming `name`.
///
/// # Safety
/// `ptr` is NULL or points to a live `T` that outlives `'a` and that nothing else uses meanwhile.
pub(crate) unsafe fn borrow_mut<'a, T>(ptr: *mut T, name: &str) -> Result<&'a mut T, Failure> {
    // SAFETY: the caller's contract (a live, unshared T or NULL, checked here).
    unsafe { ptr.as_mut() }.ok_or_else(|| Failure::null(name))
}

/// Write `value` through the out-parameter `out` (named `name` in the NULL error).
///
/// # Safety
/// `out` is NULL or valid for a write of a `T`.
pub(crate) unsafe fn write_out<T>(out: *mut T, name: &str, value: T) -> Result<(), Failure> {
    if out.is_null() {
        return Err(Failure::null(name));
    }
    // SAFETY: non-NULL and, by the caller's contract, valid for a write; `write` drops nothing
    // (the caller's memory may be uninitialised).
    unsafe { out.write(value) };
    Ok(())
}

/// The NUL-terminated UTF-8 string at `ptr`, or [`Failure::Null`] / [`Failure::Argument`].
///
/// # Safety
/// `ptr` is NULL or a NUL-terminated string that outlives `'a`.
pub(crate) unsafe fn c_str<'a>(ptr: *const c_char, name: &str) -> Result<&'a str, Failure> {
    // SAFETY: the caller's contract; NULL is checked first.
    unsafe { optional_c_str(ptr, name) }?.ok_or_else(|| Failure::null(name))
}

/// Like [`c_str`], with NULL meaning `None`.
///
/// # Safety
/// As [`c_str`].
pub(crate) unsafe fn optional_c_str<'a>(ptr: *const c_char, name: &str) -> Result<Option<&'a str>, Failure> {
    if ptr.is_null() {
        return Ok(None);
    }
    // SAFETY: non-NULL and NUL-terminated by the caller's contract.
    let s = unsafe { CStr::from_ptr(ptr) };
    s.to_str().map(Some).map_err(|_| Failure::Argument(format!("`{name}` is not UTF-8")))
}

/// A string's C copy (a NUL inside, which library strings never hold, is dropped).
pub(crate) fn c_string(s: &str) -> CString {
    CString::new(s.replace('\0', "")).unwrap_or_default()
}

/// The message of the last call that failed on the calling thread (an empty string before any).
///
/// Ownership: the library's; valid until the next failing call on this thread. Copy it to keep it.
#[no_mangle]
pub extern "C" fn strajnet_last_error() -> *const c_char {
    // A thread-local's buffer outlives this call: the CString is only replaced by the next
    // failure on this thread.
    LAST_ERROR.with_borrow(|c| c.as_ptr())
}

/// The name of a status code (`"STRAJNET_ERROR_INPUT"`, ...), `"STRAJNET_UNKNOWN_STATUS"` for
/// a code not listed here.
///
/// Ownership: a static string; never free it.
#[no_mangle]
pub extern "C" fn strajnet_status_name(status: StrajnetStatus) -> *const c_char {
    let name: &'static CStr = match status {
        STRAJNET_OK => c"STRAJNET_OK",
        STRAJNET_ERROR_NULL => c"STRAJNET_ERROR_NULL",
        STRAJNET_ERROR_ARGUMENT => c"STRAJNET_ERROR_ARGUMENT",
        STRAJNET_ERROR_INPUT => c"STRAJNET_ERROR_INPUT",
        STRAJNET_ERROR_FRAME => c"STRAJNET_ERROR_FRAME",
        STRAJNET_ERROR_TENSOR => c"STRAJNET_ERROR_TENSOR",
        STRAJNET_ERROR_WEIGHTS => c"STRAJNET_ERROR_WEIGHTS",
        STRAJNET_ERROR_IO => c"STRAJNET_ERROR_IO",
        STRAJNET_ERROR_FORMAT => c"STRAJNET_ERROR_FORMAT",
        STRAJNET_ERROR_CONFIG => c"STRAJNET_ERROR_CONFIG",
        STRAJNET_ERROR_GPU => c"STRAJNET_ERROR_GPU",
        STRAJNET_ERROR_BUSY => c"STRAJNET_ERROR_BUSY",
        STRAJNET_ERROR_STATE => c"STRAJNET_ERROR_STATE",
        STRAJNET_ERROR_INTERNAL => c"STRAJNET_ERROR_INTERNAL",
        STRAJNET_ERROR_OTHER => c"STRAJNET_ERROR_OTHER",
        _ => c"STRAJNET_UNKNOWN_STATUS",
    };
    name.as_ptr()
}

/// The library's version (`"0.1.0"`), to check at run time against the header one was built with.
///
/// Ownership: a static string; never free it.
#[no_mangle]
pub extern "C" fn strajnet_version() -> *const c_char {
    const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");
    VERSION.as_ptr().cast()
}
