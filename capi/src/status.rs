//! Status codes, the thread-local error message, and the guard every exported function runs
//! its body in: no panic crosses the C boundary.

use std::cell::RefCell;
use std::ffi::{c_char, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// What an `esvo_*` call returned. `ESVO_OK` is 0; on any other code
/// `esvo_last_error_message()` says what went wrong.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EsvoStatus {
    /// Success.
    EsvoOk = 0,
    /// A required pointer argument was NULL.
    EsvoErrorNullPointer = 1,
    /// An argument is out of range (size, mode, camera, buffer length, string encoding).
    EsvoErrorInvalidArgument = 2,
    /// A file could not be opened or read.
    EsvoErrorIo = 3,
    /// A file or octree breaks the format (docs/SPEC.md).
    EsvoErrorFormat = 4,
    /// A Vulkan call failed, memory ran out, or the device was lost.
    EsvoErrorVulkan = 5,
    /// The device lacks a feature, limit or extension esvo needs.
    EsvoErrorUnsupported = 6,
    /// The validation layer reported messages (`esvo_context_check_validation`).
    EsvoErrorValidation = 7,
    /// An internal error (a bug in esvo): the call was abandoned and had no effect.
    EsvoErrorInternal = 8,
}

/// A failed call: its status and its one-line message.
#[derive(Debug)]
pub struct Failure {
    pub status: EsvoStatus,
    pub message: String,
}

impl Failure {
    pub fn new(status: EsvoStatus, message: impl Into<String>) -> Self {
        Failure { status, message: message.into() }
    }
    pub fn invalid(message: impl Into<String>) -> Self {
        Failure::new(EsvoStatus::EsvoErrorInvalidArgument, message)
    }
    pub fn null(what: &str) -> Self {
        Failure::new(EsvoStatus::EsvoErrorNullPointer, format!("{what} is NULL"))
    }
}

impl From<esvo::gpu::GpuError> for Failure {
    fn from(e: esvo::gpu::GpuError) -> Self {
        use esvo::gpu::GpuError as G;
        let status = match &e {
            G::MissingFeature { .. } | G::NoDevice | G::DeviceNotFound { .. } | G::NoLoader { .. } => {
                EsvoStatus::EsvoErrorUnsupported
            }
            G::InvalidArgument(_) => EsvoStatus::EsvoErrorInvalidArgument,
            _ => EsvoStatus::EsvoErrorVulkan,
        };
        Failure::new(status, e.to_string())
    }
}

impl From<esvo::render::RenderError> for Failure {
    fn from(e: esvo::render::RenderError) -> Self {
        use esvo::render::RenderError as R;
        match e {
            R::Gpu(g) => g.into(),
            R::Unsupported(m) => Failure::new(EsvoStatus::EsvoErrorUnsupported, m),
            R::Camera(c) => Failure::invalid(c.to_string()),
            R::InvalidArgument(m) => Failure::invalid(m),
            other @ R::Output { .. } => Failure::new(EsvoStatus::EsvoErrorIo, other.to_string()),
        }
    }
}

pub type Outcome<T = ()> = Result<T, Failure>;

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_last_error(message: &str) {
    // Interior NULs cannot be represented in a C string: they become spaces.
    let text = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = text);
}

/// Runs `body`, records its failure (or a panic) as this thread's last error, and returns
/// its status. A successful call clears the message.
pub fn guard(body: impl FnOnce() -> Outcome) -> EsvoStatus {
    let result = catch_unwind(AssertUnwindSafe(body));
    let failure = match result {
        Ok(Ok(())) => {
            set_last_error("");
            return EsvoStatus::EsvoOk;
        }
        Ok(Err(f)) => f,
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Failure::new(EsvoStatus::EsvoErrorInternal, format!("internal error in esvo: {what}"))
        }
    };
    set_last_error(&failure.message);
    failure.status
}

/// The message of the last failed `esvo_*` call on the calling thread ("" after a
/// successful call). The string belongs to esvo and stays valid until the next `esvo_*`
/// call on this thread; it is never NULL.
#[no_mangle]
pub extern "C" fn esvo_last_error_message() -> *const c_char {
    // The buffer lives in thread-local storage until the next call replaces it.
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// A static name of the status code `status` ("ESVO_OK", ...; "ESVO_UNKNOWN_STATUS" for a
/// value that is no `EsvoStatus`); never NULL. Takes an integer so that any value is safe.
#[no_mangle]
pub extern "C" fn esvo_status_name(status: i32) -> *const c_char {
    use EsvoStatus as S;
    let names: [(S, &'static std::ffi::CStr); 9] = [
        (S::EsvoOk, c"ESVO_OK"),
        (S::EsvoErrorNullPointer, c"ESVO_ERROR_NULL_POINTER"),
        (S::EsvoErrorInvalidArgument, c"ESVO_ERROR_INVALID_ARGUMENT"),
        (S::EsvoErrorIo, c"ESVO_ERROR_IO"),
        (S::EsvoErrorFormat, c"ESVO_ERROR_FORMAT"),
        (S::EsvoErrorVulkan, c"ESVO_ERROR_VULKAN"),
        (S::EsvoErrorUnsupported, c"ESVO_ERROR_UNSUPPORTED"),
        (S::EsvoErrorValidation, c"ESVO_ERROR_VALIDATION"),
        (S::EsvoErrorInternal, c"ESVO_ERROR_INTERNAL"),
    ];
    let name = names.iter().find(|(s, _)| *s as i32 == status).map_or(c"ESVO_UNKNOWN_STATUS", |(_, n)| n);
    name.as_ptr()
}
