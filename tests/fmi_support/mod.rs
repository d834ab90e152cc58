//! The importer side shared by the tests that drive the built
//! `libflexplant.so` through `dlopen` (`fmi_hostile`, `fmi_robust`,
//! `fmi_fuzz`): the C types, all 34 functions, a capturing logger, the
//! library path.
//!
//! The logger: C's `fmi2CallbackLogger` is variadic. Stable Rust cannot
//! define variadic functions, so [`capture`] declares the fixed arguments
//! plus one explicit `const char*` — the FMU always logs with format `"%s"`
//! and exactly one string vararg, and on x86_64 SysV a variadic call with one
//! pointer vararg passes it in the same register as a 6th fixed argument.
#![allow(dead_code)]

use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::path::PathBuf;
use std::ptr::null;
use std::sync::{Mutex, OnceLock};

pub type Comp = *mut c_void;
pub type Status = c_int;
pub const OK: Status = 0;
pub const DISCARD: Status = 2;
pub const ERROR: Status = 3;
pub const FATAL: Status = 4;
pub const CO_SIMULATION: c_int = 1;

pub type Logger =
    unsafe extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char, ...);

#[repr(C)]
pub struct Callbacks {
    pub logger: Option<Logger>,
    pub allocate: *const c_void,
    pub free: *const c_void,
    pub step_finished: *const c_void,
    pub env: *mut c_void,
}

pub type Lines = Mutex<Vec<(c_int, String, String)>>;

pub unsafe extern "C" fn capture(
    env: *mut c_void,
    _name: *const c_char,
    status: c_int,
    category: *const c_char,
    fmt: *const c_char,
    msg: *const c_char,
) {
    let lines = &*(env as *const Lines);
    let s = |p: *const c_char| {
        if p.is_null() {
            "(null)".to_string()
        } else {
            CStr::from_ptr(p).to_string_lossy().into_owned()
        }
    };
    // the FMU must never pass its text as the format
    let fmt = s(fmt);
    let text = if fmt == "%s" {
        s(msg)
    } else {
        format!("BAD FORMAT {fmt:?}")
    };
    lines.lock().unwrap().push((status, s(category), text));
}

macro_rules! api {
    ($($name:ident : $ty:ty;)*) => {
        #[allow(non_snake_case, dead_code)] // every symbol is resolved; not all are called
        pub struct Api { $(pub $name: $ty,)* }
        impl Api {
            pub unsafe fn load(h: *mut c_void) -> Api {
                Api { $($name: {
                    let sym = CString::new(stringify!($name)).unwrap();
                    let p = libc::dlsym(h, sym.as_ptr());
                    assert!(!p.is_null(), "{} is not exported", stringify!($name));
                    std::mem::transmute::<*mut c_void, $ty>(p)
                },)* }
            }
            pub fn count() -> usize { [$(stringify!($name)),*].len() }
        }
    };
}

pub type Vr = c_uint;
api! {
    fmi2GetTypesPlatform: unsafe extern "C" fn() -> *const c_char;
    fmi2GetVersion: unsafe extern "C" fn() -> *const c_char;
    fmi2SetDebugLogging: unsafe extern "C" fn(Comp, c_int, usize, *const *const c_char) -> Status;
    fmi2Instantiate: unsafe extern "C" fn(*const c_char, c_int, *const c_char, *const c_char, *const Callbacks, c_int, c_int) -> Comp;
    fmi2FreeInstance: unsafe extern "C" fn(Comp);
    fmi2SetupExperiment: unsafe extern "C" fn(Comp, c_int, f64, f64, c_int, f64) -> Status;
    fmi2EnterInitializationMode: unsafe extern "C" fn(Comp) -> Status;
    fmi2ExitInitializationMode: unsafe extern "C" fn(Comp) -> Status;
    fmi2Terminate: unsafe extern "C" fn(Comp) -> Status;
    fmi2Reset: unsafe extern "C" fn(Comp) -> Status;
    fmi2GetReal: unsafe extern "C" fn(Comp, *const Vr, usize, *mut f64) -> Status;
    fmi2GetInteger: unsafe extern "C" fn(Comp, *const Vr, usize, *mut c_int) -> Status;
    fmi2GetBoolean: unsafe extern "C" fn(Comp, *const Vr, usize, *mut c_int) -> Status;
    fmi2GetString: unsafe extern "C" fn(Comp, *const Vr, usize, *mut *const c_char) -> Status;
    fmi2SetReal: unsafe extern "C" fn(Comp, *const Vr, usize, *const f64) -> Status;
    fmi2SetInteger: unsafe extern "C" fn(Comp, *const Vr, usize, *const c_int) -> Status;
    fmi2SetBoolean: unsafe extern "C" fn(Comp, *const Vr, usize, *const c_int) -> Status;
    fmi2SetString: unsafe extern "C" fn(Comp, *const Vr, usize, *const *const c_char) -> Status;
    fmi2GetFMUstate: unsafe extern "C" fn(Comp, *mut *mut c_void) -> Status;
    fmi2SetFMUstate: unsafe extern "C" fn(Comp, *mut c_void) -> Status;
    fmi2FreeFMUstate: unsafe extern "C" fn(Comp, *mut *mut c_void) -> Status;
    fmi2SerializedFMUstateSize: unsafe extern "C" fn(Comp, *mut c_void, *mut usize) -> Status;
    fmi2SerializeFMUstate: unsafe extern "C" fn(Comp, *mut c_void, *mut c_char, usize) -> Status;
    fmi2DeSerializeFMUstate: unsafe extern "C" fn(Comp, *const c_char, usize, *mut *mut c_void) -> Status;
    fmi2GetDirectionalDerivative: unsafe extern "C" fn(Comp, *const Vr, usize, *const Vr, usize, *const f64, *mut f64) -> Status;
    fmi2SetRealInputDerivatives: unsafe extern "C" fn(Comp, *const Vr, usize, *const c_int, *const f64) -> Status;
    fmi2GetRealOutputDerivatives: unsafe extern "C" fn(Comp, *const Vr, usize, *const c_int, *mut f64) -> Status;
    fmi2DoStep: unsafe extern "C" fn(Comp, f64, f64, c_int) -> Status;
    fmi2CancelStep: unsafe extern "C" fn(Comp) -> Status;
    fmi2GetStatus: unsafe extern "C" fn(Comp, c_int, *mut Status) -> Status;
    fmi2GetRealStatus: unsafe extern "C" fn(Comp, c_int, *mut f64) -> Status;
    fmi2GetIntegerStatus: unsafe extern "C" fn(Comp, c_int, *mut c_int) -> Status;
    fmi2GetBooleanStatus: unsafe extern "C" fn(Comp, c_int, *mut c_int) -> Status;
    fmi2GetStringStatus: unsafe extern "C" fn(Comp, c_int, *mut *const c_char) -> Status;
}

/// The cdylib of this build (`target/<profile>/deps/libflexplant.so`, else
/// `target/<profile>/libflexplant.so`).
pub fn lib_path() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap();
    // deps/ first: it comes out of the same rustc run as the rlib this test
    // links; the uplifted target/<profile>/ copy is refreshed only by a
    // `cargo build` of the library itself and may be stale.
    for p in [
        deps.join("libflexplant.so"),
        deps.parent().unwrap().join("libflexplant.so"),
    ] {
        if p.is_file() {
            return p;
        }
    }
    panic!(
        "libflexplant.so not found next to {} (build the flexplant cdylib)",
        exe.display()
    );
}

/// The binary, opened once per process.
pub fn api() -> &'static Api {
    static A: OnceLock<Api> = OnceLock::new();
    A.get_or_init(|| {
        let lib = lib_path();
        let h = unsafe {
            libc::dlopen(
                CString::new(lib.to_str().unwrap()).unwrap().as_ptr(),
                libc::RTLD_NOW | libc::RTLD_LOCAL,
            )
        };
        assert!(!h.is_null(), "dlopen {} failed", lib.display());
        unsafe { Api::load(h) }
    })
}

unsafe impl Sync for Api {}
unsafe impl Send for Api {}

/// Callbacks whose logger appends to `lines` ([`capture`]).
pub fn callbacks(lines: &Lines) -> Callbacks {
    Callbacks {
        // SAFETY: see the module doc (one pointer vararg = 6th argument)
        logger: Some(unsafe {
            std::mem::transmute::<unsafe extern "C" fn(_, _, _, _, _, _), Logger>(capture)
        }),
        allocate: null(),
        free: null(),
        step_finished: null(),
        env: lines as *const Lines as *mut c_void,
    }
}

/// `file://` URI of a resources directory, percent-encoding spaces (as
/// fmpy passes it).
pub fn file_uri(res: &std::path::Path) -> CString {
    CString::new(format!(
        "file://{}",
        res.to_str().unwrap().replace(' ', "%20")
    ))
    .unwrap()
}
