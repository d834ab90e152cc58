//! A second, independent importer: fmi-rs (CATIA-Systems, the engine of
//! fmusim) validates the packaged FMU's modelDescription.xml, loads its
//! binary and steps it. The plant is a 1-DOF LTV oscillator (M = 1, C = 0,
//! K = 4, B = 1, Cy = 1, δq(0) = 1) with a constant force F:
//! x(t) = F/ω² + (1 − F/ω²) cos ωt, ω = 2 rad/s.

use fmi_rs::fmi2::log::Logger;
use fmi_rs::fmi2::types::fmi2Status;
use fmi_rs::fmi2::{CS, FMU2};
use fmi_rs::model_description::fmi2::ModelDescription;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The flexplant cdylib of this build (`target/<profile>/deps/`, else
/// `target/<profile>/`).
fn lib_path() -> PathBuf {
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

/// Package the oscillator scene into `<tmp>/osc.fmu` (once per process),
/// unzip it; return (fmu path, unzip dir).
fn packaged() -> (PathBuf, PathBuf) {
    static ONCE: std::sync::OnceLock<(PathBuf, PathBuf)> = std::sync::OnceLock::new();
    ONCE.get_or_init(package_once).clone()
}

/// `<tmp>/flexplant-fmirs-<pid>`, removed when the process exits (an
/// `atexit` hook: the test harness runs no destructors of statics).
fn scratch_dir() -> PathBuf {
    std::env::temp_dir().join(format!("flexplant-fmirs-{}", std::process::id()))
}

extern "C" {
    fn atexit(hook: extern "C" fn()) -> std::ffi::c_int;
}

extern "C" fn remove_scratch_dir() {
    let _ = std::fs::remove_dir_all(scratch_dir());
}

fn package_once() -> (PathBuf, PathBuf) {
    let dir = scratch_dir();
    let src = dir.join("scene");
    std::fs::create_dir_all(&src).unwrap();
    assert_eq!(unsafe { atexit(remove_scratch_dir) }, 0);
    std::fs::write(
        src.join("scene.toml"),
        r#"[plant]
kind = "ltv"
data = "data/osc.npz"
name = "fmirs_osc"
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
"#,
    )
    .unwrap();
    std::fs::create_dir_all(src.join("data")).unwrap();
    use flexplant::npz::{write_npz, NpyArray};
    let a = |shape: Vec<usize>, d: Vec<f64>| NpyArray::new(shape, d);
    write_npz(
        &src.join("data/osc.npz"),
        &[
            ("t", &a(vec![2], vec![0.0, 10.0])),
            ("M", &a(vec![1, 1], vec![1.0])),
            ("C", &a(vec![1, 1], vec![0.0])),
            ("K", &a(vec![1, 1], vec![4.0])),
            ("B", &a(vec![1, 1], vec![1.0])),
            ("Cy", &a(vec![1, 1], vec![1.0])),
            ("q0", &a(vec![1], vec![1.0])),
        ],
    )
    .unwrap();
    let fmu = dir.join("osc.fmu");
    let summary = fmu_build::package(&src.join("scene.toml"), &lib_path(), &fmu).unwrap();
    assert!(summary.contains("fmirs_osc"), "{summary}");
    let unzip = dir.join("unzipped");
    zip::ZipArchive::new(std::fs::File::open(&fmu).unwrap())
        .unwrap()
        .extract(&unzip)
        .unwrap();
    (fmu, unzip)
}

#[derive(Default)]
struct Captured(Mutex<Vec<String>>);

impl Logger for Captured {
    fn log_call(&self, _status: fmi2Status, _message: &str) {}
    fn log_message(&self, _status: fmi2Status, category: &str, message: &str) {
        self.0
            .lock()
            .unwrap()
            .push(format!("[{category}] {message}"));
    }
}

fn model_description(unzip: &Path) -> ModelDescription {
    ModelDescription::from_path(&unzip.join("modelDescription.xml")).unwrap()
}

fn vr(md: &ModelDescription, name: &str) -> u32 {
    md.variable_by_name(name).unwrap().valueReference
}

fn load(unzip: &Path, md: &ModelDescription, log: Arc<Captured>) -> Arc<FMU2<CS>> {
    let fmu = FMU2::<CS>::new(
        unzip,
        "flexplant",
        "second",
        &md.guid,
        false,
        true,
        false,
        log,
        false,
    );
    match fmu {
        Ok(f) => f,
        Err(e) => panic!("fmi-rs could not load the FMU: {e}"),
    }
}

#[test]
fn fmi_rs_finds_no_problem_in_the_model_description() {
    let (_, unzip) = packaged();
    let md = model_description(&unzip);
    let problems: Vec<String> = md.validate().into_iter().map(|p| p.message).collect();
    assert!(problems.is_empty(), "{problems:?}");
    let cs = md.coSimulation.as_ref().unwrap();
    assert_eq!(cs.modelIdentifier, "flexplant");
    assert!(cs.canNotUseMemoryManagementFunctions);
    assert!(unzip.join("resources/data/osc.npz").is_file());
    assert!(unzip.join("documentation/index.html").is_file());
}

#[test]
fn fmi_rs_steps_the_fmu_to_the_analytic_forced_response() {
    let (_, unzip) = packaged();
    let md = model_description(&unzip);
    let log = Arc::new(Captured::default());
    let fmu = load(&unzip, &md, log.clone());
    let (force, x) = (vr(&md, "force"), vr(&md, "x"));
    let f = 2.0;
    assert_eq!(fmu.setupExperiment(None, 0.0, Some(10.0)), fmi2Status::Ok);
    assert_eq!(fmu.enterInitializationMode(), fmi2Status::Ok);
    assert_eq!(fmu.setReal(&[force], &[f]), fmi2Status::Ok);
    assert_eq!(fmu.exitInitializationMode(), fmi2Status::Ok);
    let h = 0.01;
    let mut worst: f64 = 0.0;
    for k in 0..200 {
        assert_eq!(
            fmu.doStep(k as f64 * h, h, 1),
            fmi2Status::Ok,
            "{:?}",
            log.0.lock().unwrap()
        );
        let mut y = [0.0];
        assert_eq!(fmu.getReal(&[x], &mut y), fmi2Status::Ok);
        let t = (k + 1) as f64 * h;
        let exact = f / 4.0 + (1.0 - f / 4.0) * (2.0 * t).cos();
        worst = worst.max((y[0] - exact).abs());
    }
    // generalised-α, h_sub = 1e-4: phase error ~ ω³ h² t / 12 ≈ 1e-7 at t = 2
    assert!(worst < 1e-6, "max |x - exact| = {worst:e}");
    // a wrong call is refused and the reason reaches fmi-rs's logger
    assert_eq!(fmu.doStep(1.0, h, 1), fmi2Status::Error);
    let lines = log.0.lock().unwrap();
    assert!(
        lines
            .iter()
            .any(|l| l
                .contains("[logStatusError] fmi2DoStep: expected currentCommunicationPoint = 2")),
        "{lines:?}"
    );
}

#[test]
fn a_state_serialised_through_fmi_rs_restores_in_a_second_instance() {
    let (_, unzip) = packaged();
    let md = model_description(&unzip);
    let (force, x) = (vr(&md, "force"), vr(&md, "x"));
    let run_to = |fmu: &FMU2<CS>, from: usize, to: usize| -> f64 {
        for k in from..to {
            assert_eq!(fmu.doStep(k as f64 * 0.01, 0.01, 1), fmi2Status::Ok);
        }
        let mut y = [0.0];
        assert_eq!(fmu.getReal(&[x], &mut y), fmi2Status::Ok);
        y[0]
    };
    let a = load(&unzip, &md, Arc::new(Captured::default()));
    assert_eq!(a.setupExperiment(None, 0.0, None), fmi2Status::Ok);
    assert_eq!(a.enterInitializationMode(), fmi2Status::Ok);
    assert_eq!(a.exitInitializationMode(), fmi2Status::Ok);
    assert_eq!(a.setReal(&[force], &[1.0]), fmi2Status::Ok);
    run_to(&a, 0, 30);
    let mut state = std::ptr::null_mut();
    assert_eq!(a.getFMUstate(&mut state), fmi2Status::Ok);
    let mut size = 0;
    assert_eq!(a.serializedFMUstateSize(state, &mut size), fmi2Status::Ok);
    let mut bytes = vec![0u8; size];
    assert_eq!(a.serializeFMUstate(state, &mut bytes), fmi2Status::Ok);
    assert_eq!(a.freeFMUstate(&mut state), fmi2Status::Ok);
    assert!(state.is_null());
    let reference = run_to(&a, 30, 60);

    let b = load(&unzip, &md, Arc::new(Captured::default()));
    let mut restored = std::ptr::null_mut();
    assert_eq!(b.deSerializeFMUstate(&bytes, &mut restored), fmi2Status::Ok);
    assert_eq!(b.setFMUstate(restored), fmi2Status::Ok);
    assert_eq!(run_to(&b, 30, 60).to_bits(), reference.to_bits());
    assert_eq!(b.freeFMUstate(&mut restored), fmi2Status::Ok);
}
