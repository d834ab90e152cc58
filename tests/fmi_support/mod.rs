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

/// A 1-DOF LTV oscillator scene (data `osc.npz`, [`write_osc_npz`]): M = 1,
/// C = 0, K = ω² = 4, B = 1, Cy = 1, δq(0) = 1, so x = cos 2t + (force
/// response).
pub const LTV_SCENE: &str = r#"[plant]
kind = "ltv"
data = "osc.npz"
name = "hostile_osc"
description = "1-DOF oscillator, omega = 2 rad/s"
[integrator]
max_step = 1e-4
[experiment]
start_time = 0.0
stop_time = 10.0
step_size = 0.01
[[inputs]]
name = "force"
unit = "N"
[[outputs]]
name = "x"
unit = "m"
"#;

/// `examples/one_link/scene.toml` with 2 beam elements instead of 4 and
/// t_end = 1 s instead of 30 s (the horizon of the nominal motion and the
/// linearisation tables every initialisation computes), so that the ~250
/// initialisations of this file stay cheap. Everything else is the example.
pub fn one_link_scene() -> String {
    let mut out = include_str!("../../examples/one_link/scene.toml").to_string();
    for (from, to) in [
        ("\nelements = 4\n", "\nelements = 2\n"),
        ("\nt_end = 30.0 ", "\nt_end = 1.0 "),
    ] {
        assert_eq!(out.matches(from).count(), 1, "{from:?} in one_link");
        out = out.replace(from, to);
    }
    // the stepping checks drive the sigma[2] input
    out.push_str("\n[fmu]\nsigma_inputs = true\n");
    out
}

/// The data of [`LTV_SCENE`].
pub fn write_osc_npz(path: &std::path::Path) {
    write_osc_npz_with(path, 4.0)
}

/// The data of [`LTV_SCENE`] with stiffness `k` = ω² [N/m].
pub fn write_osc_npz_with(path: &std::path::Path, k: f64) {
    use flexplant::npz::{write_npz, NpyArray};
    let a = |shape: Vec<usize>, d: Vec<f64>| NpyArray::new(shape, d);
    let t = a(vec![2], vec![0.0, 10.0]);
    let m = a(vec![1, 1], vec![1.0]);
    let c = a(vec![1, 1], vec![0.0]);
    let k = a(vec![1, 1], vec![k]);
    let b = a(vec![1, 1], vec![1.0]);
    let cy = a(vec![1, 1], vec![1.0]);
    let q0 = a(vec![1], vec![1.0]);
    write_npz(
        path,
        &[
            ("t", &t),
            ("M", &m),
            ("C", &c),
            ("K", &k),
            ("B", &b),
            ("Cy", &cy),
            ("q0", &q0),
        ],
    )
    .unwrap();
}

/// An unzipped FMU written by the test (modelDescription.xml with the GUID
/// computed in process, resources/), and the in-process variable table.
pub struct Unzipped {
    pub res: PathBuf,
    pub uri: CString,
    pub guid: CString,
    pub desc: model_description::ModelDescription,
}

unsafe impl Sync for Unzipped {}
unsafe impl Send for Unzipped {}

impl Unzipped {
    /// Write `scene` and the `files` (name in resources/, source path)
    /// below `dir`.
    pub fn write(dir: &std::path::Path, scene: &str, files: &[(String, PathBuf)]) -> Unzipped {
        let res = dir.join("resources");
        std::fs::create_dir_all(&res).unwrap();
        std::fs::write(res.join("scene.toml"), scene).unwrap();
        for (name, from) in files {
            let to = res.join(name);
            std::fs::create_dir_all(to.parent().unwrap()).unwrap();
            std::fs::copy(from, &to).unwrap();
        }
        let sc = flexplant::scene::Scene::load(&res.join("scene.toml")).unwrap();
        let model = flexplant::scene::build_plant(&sc).unwrap();
        let (guid, xml) = flexplant::fmi::guid_and_xml(&*model, &sc).unwrap();
        std::fs::write(dir.join("modelDescription.xml"), xml).unwrap();
        Unzipped {
            uri: file_uri(&res),
            res,
            guid: CString::new(guid).unwrap(),
            desc: flexplant::fmi::describe(&*model),
        }
    }

    /// The scene at `scene` (e.g. an example) with its resource files.
    pub fn of_scene(dir: &std::path::Path, scene: &std::path::Path) -> Unzipped {
        Unzipped::of_scene_edited(dir, scene, &|t| t)
    }

    /// The scene at `scene` with its text edited by `edit`, with its
    /// resource files.
    pub fn of_scene_edited(
        dir: &std::path::Path,
        scene: &std::path::Path,
        edit: &dyn Fn(String) -> String,
    ) -> Unzipped {
        let sc = flexplant::scene::Scene::load(scene).unwrap();
        let files: Vec<(String, PathBuf)> = flexplant::scene::resource_files(&sc)
            .unwrap()
            .into_iter()
            .map(|f| (f.clone(), sc.resolve(&f)))
            .collect();
        Unzipped::write(dir, &edit(sc.text.clone()), &files)
    }

    /// Value reference of `name`.
    pub fn vr(&self, name: &str) -> Vr {
        self.desc
            .value_reference(name)
            .unwrap_or_else(|| panic!("no variable {name}")) as Vr
    }
}

/// `<tmp>/flexplant-<tag>-<pid>`, removed when the process exits.
pub fn scratch(tag: &str) -> PathBuf {
    static DIRS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
    extern "C" fn remove_all() {
        if let Ok(d) = DIRS.lock() {
            for p in d.iter() {
                let _ = std::fs::remove_dir_all(p);
            }
        }
    }
    let d = std::env::temp_dir().join(format!("flexplant-{tag}-{}", std::process::id()));
    let mut dirs = DIRS.lock().unwrap();
    if dirs.is_empty() {
        assert_eq!(unsafe { libc::atexit(remove_all) }, 0);
    }
    if !dirs.contains(&d) {
        dirs.push(d.clone());
    }
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One instance of an [`Unzipped`] FMU with its own log.
pub struct Fmu<'a> {
    pub c: Comp,
    pub lines: Box<Lines>,
    pub u: &'a Unzipped,
}

impl<'a> Fmu<'a> {
    /// Instantiate (NULL: panic with the log) with `logging_on`.
    pub fn new(u: &'a Unzipped, logging_on: bool) -> Fmu<'a> {
        let lines: Box<Lines> = Box::default();
        let cb = callbacks(&lines);
        let c = unsafe {
            (api().fmi2Instantiate)(
                c"fmu".as_ptr(),
                CO_SIMULATION,
                u.guid.as_ptr(),
                u.uri.as_ptr(),
                &cb,
                0,
                logging_on as c_int,
            )
        };
        assert!(
            !c.is_null(),
            "instantiate failed: {:?}",
            lines.lock().unwrap()
        );
        Fmu { c, lines, u }
    }
    /// [`Fmu::new`], then set `reals` and `ints` (by name) in Instantiated,
    /// set up [0, stop] and initialise (each must succeed).
    pub fn started(
        u: &'a Unzipped,
        logging_on: bool,
        reals: &[(&str, f64)],
        ints: &[(&str, c_int)],
        stop: Option<f64>,
    ) -> Fmu<'a> {
        let f = Fmu::new(u, logging_on);
        let a = api();
        unsafe {
            for (n, x) in reals {
                assert_eq!(f.set(n, *x), OK, "{n}: {}", f.last());
            }
            for (n, x) in ints {
                let vr = u.vr(n);
                assert_eq!((a.fmi2SetInteger)(f.c, &vr, 1, x), OK, "{}", f.last());
            }
            let (def, s) = (stop.is_some() as c_int, stop.unwrap_or(0.0));
            assert_eq!((a.fmi2SetupExperiment)(f.c, 0, 0.0, 0.0, def, s), OK);
            assert_eq!((a.fmi2EnterInitializationMode)(f.c), OK);
            assert_eq!((a.fmi2ExitInitializationMode)(f.c), OK, "{}", f.last());
        }
        f
    }
    pub fn set(&self, name: &str, x: f64) -> Status {
        let vr = self.u.vr(name);
        unsafe { (api().fmi2SetReal)(self.c, &vr, 1, &x) }
    }
    pub fn real(&self, name: &str) -> f64 {
        let vr = self.u.vr(name);
        let mut x = f64::NAN;
        let s = unsafe { (api().fmi2GetReal)(self.c, &vr, 1, &mut x) };
        assert_eq!(s, OK, "{}", self.last());
        x
    }
    /// Every Real output, as bits.
    pub fn outputs(&self) -> Vec<u64> {
        self.u
            .desc
            .variables
            .iter()
            .enumerate()
            .filter(|(_, v)| {
                v.causality == model_description::Causality::Output
                    && v.kind == model_description::Kind::Real
            })
            .map(|(vr, _)| {
                let mut x = f64::NAN;
                let vr = vr as Vr;
                assert_eq!(unsafe { (api().fmi2GetReal)(self.c, &vr, 1, &mut x) }, OK);
                x.to_bits()
            })
            .collect()
    }
    pub fn step(&self, t: f64, h: f64) -> Status {
        unsafe { (api().fmi2DoStep)(self.c, t, h, 1) }
    }
    pub fn last_successful_time(&self) -> f64 {
        let mut t = f64::NAN;
        assert_eq!(unsafe { (api().fmi2GetRealStatus)(self.c, 2, &mut t) }, OK);
        t
    }
    /// The serialised current state.
    pub fn serialise(&self) -> Vec<u8> {
        let a = api();
        unsafe {
            let mut s: *mut c_void = std::ptr::null_mut();
            assert_eq!((a.fmi2GetFMUstate)(self.c, &mut s), OK, "{}", self.last());
            let mut n = 0usize;
            assert_eq!((a.fmi2SerializedFMUstateSize)(self.c, s, &mut n), OK);
            let mut b = vec![0u8; n];
            assert_eq!(
                (a.fmi2SerializeFMUstate)(self.c, s, b.as_mut_ptr() as *mut c_char, n),
                OK
            );
            assert_eq!((a.fmi2FreeFMUstate)(self.c, &mut s), OK);
            b
        }
    }
    /// Deserialise `bytes` and set the state: the first non-OK status.
    pub fn restore(&self, bytes: &[u8]) -> Status {
        let a = api();
        unsafe {
            let mut s: *mut c_void = std::ptr::null_mut();
            let st = (a.fmi2DeSerializeFMUstate)(
                self.c,
                bytes.as_ptr() as *const c_char,
                bytes.len(),
                &mut s,
            );
            if st != OK {
                return st;
            }
            let st = (a.fmi2SetFMUstate)(self.c, s);
            (a.fmi2FreeFMUstate)(self.c, &mut s);
            st
        }
    }
    /// The last message with status ≥ Discard.
    pub fn last(&self) -> String {
        let l = self.lines.lock().unwrap();
        l.iter()
            .rev()
            .find(|x| x.0 >= DISCARD)
            .map(|x| format!("[{}] {}", x.1, x.2))
            .unwrap_or_else(|| format!("no error line in {l:?}"))
    }
}

impl Drop for Fmu<'_> {
    fn drop(&mut self) {
        unsafe { (api().fmi2FreeInstance)(self.c) }
    }
}
