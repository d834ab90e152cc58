//! Gate tests driving the exported C functions with an exact 1-DOF
//! oscillator test plant (ẍ = -ω² x + u), independent of any real plant.

use super::abi::*;
use super::exports::*;
use super::instance::Instance;
use super::log::Log;
use crate::plant::{PlantError, PlantInstance, PlantModel, SolverLog, StepError};
use model_description::*;
use std::ffi::{c_char, c_void, CStr};
use std::ptr::{null, null_mut};
use std::sync::{Arc, Mutex};

struct Osc;

const U: u32 = 0;
const OMEGA: u32 = 1;
const X0: u32 = 2;
const X: u32 = 3;
const V: u32 = 4;
const MODE: u32 = 5;
const STEPS: u32 = 6;

fn v(
    name: &str,
    c: Causality,
    var: Variability,
    unit: Option<&str>,
    start: Option<f64>,
) -> Variable {
    Variable {
        name: name.into(),
        description: name.into(),
        causality: c,
        variability: var,
        initial: None,
        kind: Kind::Real,
        unit: unit.map(str::to_string),
        start,
        min: None,
        max: None,
        display_unit: None,
        depends_on: None,
        initial_depends_on: None,
    }
}

impl PlantModel for Osc {
    fn description(&self) -> ModelDescription {
        use Causality::*;
        use Variability::*;
        let mut mode = v("mode", Parameter, Fixed, None, Some(1.0));
        mode.kind = Kind::Enumeration("Mode".into());
        let mut steps = v("steps", Output, Discrete, None, None);
        steps.kind = Kind::Integer;
        ModelDescription {
            model_name: "osc".into(),
            description: "exact oscillator".into(),
            variables: vec![
                v("u", Input, Continuous, Some("N"), Some(0.0)),
                v("omega", Parameter, Tunable, Some("rad/s"), Some(2.0))
                    .with_range(Some(0.0), Some(100.0)),
                v("x0", Parameter, Fixed, Some("m"), Some(1.0)),
                v("x", Output, Continuous, Some("m"), None),
                v("v", Output, Continuous, Some("m/s"), None),
                mode,
                steps,
            ],
            enumerations: vec![Enumeration {
                name: "Mode".into(),
                items: vec![("a".into(), "".into()), ("b".into(), "".into())],
            }],
            log_categories: vec![],
            default_experiment: DefaultExperiment {
                start_time: 0.0,
                stop_time: 1.0,
                step_size: Some(0.01),
            },
            info: Default::default(),
        }
    }
    fn instantiate(&self) -> Box<dyn PlantInstance> {
        Box::new(OscState {
            x: 0.0,
            v: 0.0,
            steps: 0.0,
        })
    }
}

struct OscState {
    x: f64,
    v: f64,
    steps: f64,
}

impl OscState {
    fn write(&self, values: &mut [f64]) {
        values[X as usize] = self.x;
        values[V as usize] = self.v;
        values[STEPS as usize] = self.steps;
    }
}

impl PlantInstance for OscState {
    fn initialize(&mut self, _t0: f64, values: &mut [f64]) -> Result<(), PlantError> {
        self.x = values[X0 as usize];
        self.v = 0.0;
        self.steps = 0.0;
        self.write(values);
        Ok(())
    }
    fn do_step(
        &mut self,
        t: f64,
        h: f64,
        values: &mut [f64],
        log: &mut dyn SolverLog,
    ) -> Result<(), StepError> {
        let u = values[U as usize];
        let w = values[OMEGA as usize];
        if u == -7.0 {
            panic!("test panic");
        }
        if u.abs() > 1e9 {
            return Err(StepError::Input(format!("|u| must be <= 1e9 but was {u}")));
        }
        if u.abs() > 1e6 {
            return Err(StepError::Diverged {
                time: t,
                message: "x blew up".into(),
            });
        }
        if log.enabled() {
            log.log("osc step");
        }
        if u == -9.0 {
            // a defective plant: a non-finite output without an error
            self.x = f64::NAN;
            self.write(values);
            return Ok(());
        }
        let xe = u / (w * w);
        let (s, c) = (w * h).sin_cos();
        let d = self.x - xe;
        self.x = xe + d * c + self.v / w * s;
        self.v = -d * w * s + self.v * c;
        self.steps += 1.0;
        self.write(values);
        Ok(())
    }
    fn save_state(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&[self.x, self.v, self.steps]);
    }
    fn restore_state(&mut self, s: &[f64]) -> Result<(), PlantError> {
        if s.len() != 3 {
            return Err(PlantError::new(format!(
                "expected 3 values but was {}",
                s.len()
            )));
        }
        (self.x, self.v, self.steps) = (s[0], s[1], s[2]);
        Ok(())
    }
}

/// Captured log lines: (status, category, message).
type Lines = Mutex<Vec<(i32, String, String)>>;

/// A logger with the fixed arguments of the variadic C logger plus the one
/// `const char*` vararg we always pass (x86_64 SysV: same registers).
unsafe extern "C" fn capture(
    env: *mut c_void,
    _name: *const c_char,
    status: i32,
    cat: *const c_char,
    fmt: *const c_char,
    msg: *const c_char,
) {
    assert_eq!(CStr::from_ptr(fmt).to_bytes(), b"%s");
    let lines = &*(env as *const Lines);
    lines.lock().unwrap().push((
        status,
        CStr::from_ptr(cat).to_string_lossy().into_owned(),
        CStr::from_ptr(msg).to_string_lossy().into_owned(),
    ));
}

fn logger() -> Fmi2CallbackLogger {
    // SAFETY: see `capture`
    unsafe { std::mem::transmute(capture as unsafe extern "C" fn(_, _, _, _, _, _)) }
}

struct Fmu {
    c: Fmi2Component,
    lines: Box<Lines>,
}

impl Fmu {
    fn new(logging: bool) -> Fmu {
        let lines: Box<Lines> = Box::default();
        let log = Log::new(
            Some(logger()),
            &*lines as *const Lines as *mut c_void,
            "osc",
            logging,
        );
        let model: Arc<dyn PlantModel> = Arc::new(Osc);
        let guid = super::describe(&Osc).guid().unwrap();
        let inst = Instance::new(log, model, &[], &guid).ok().unwrap();
        Fmu {
            c: into_component(inst),
            lines,
        }
    }
    fn started() -> Fmu {
        let f = Fmu::new(true);
        unsafe {
            assert_eq!(fmi2SetupExperiment(f.c, 0, 0.0, 0.0, 1, 1.0), FMI2_OK);
            assert_eq!(fmi2EnterInitializationMode(f.c), FMI2_OK);
            assert_eq!(fmi2ExitInitializationMode(f.c), FMI2_OK);
        }
        f
    }
    fn real(&self, vr: u32) -> f64 {
        let mut x = f64::NAN;
        assert_eq!(unsafe { fmi2GetReal(self.c, &vr, 1, &mut x) }, FMI2_OK);
        x
    }
    fn set(&self, vr: u32, x: f64) -> i32 {
        unsafe { fmi2SetReal(self.c, &vr, 1, &x) }
    }
    fn last_error(&self) -> String {
        let l = self.lines.lock().unwrap();
        l.iter()
            .rev()
            .find(|x| x.0 >= FMI2_DISCARD)
            .map(|x| x.2.clone())
            .unwrap_or_default()
    }
    fn clear(&self) {
        self.lines.lock().unwrap().clear();
    }
}

impl Drop for Fmu {
    fn drop(&mut self) {
        unsafe { fmi2FreeInstance(self.c) }
    }
}

#[test]
fn stepping_matches_the_exact_oscillator_solution() {
    let f = Fmu::started();
    let mut t = 0.0;
    for _ in 0..100 {
        assert_eq!(unsafe { fmi2DoStep(f.c, t, 0.01, 1) }, FMI2_OK);
        t += 0.01; // accumulated like a real master
    }
    // x0 = 1, ω = 2: x = cos 2t, v = -2 sin 2t
    assert!((f.real(X) - 2.0f64.cos()).abs() < 1e-12);
    assert!((f.real(V) + 2.0 * 2.0f64.sin()).abs() < 1e-12);
    let mut n = 0;
    assert_eq!(unsafe { fmi2GetInteger(f.c, &STEPS, 1, &mut n) }, FMI2_OK);
    assert_eq!(n, 100);
}

#[test]
fn do_step_before_initialization_is_an_illegal_call_and_reset_recovers() {
    let f = Fmu::new(false);
    assert_eq!(unsafe { fmi2DoStep(f.c, 0.0, 0.1, 1) }, FMI2_ERROR);
    assert_eq!(
        f.last_error(),
        "fmi2DoStep: illegal call in state Instantiated (allowed: StepComplete)"
    );
    // now in Error: only reset/free/get...
    assert_eq!(unsafe { fmi2EnterInitializationMode(f.c) }, FMI2_ERROR);
    assert!(f.last_error().contains("illegal call in state Error"));
    assert_eq!(unsafe { fmi2Reset(f.c) }, FMI2_OK);
    assert_eq!(unsafe { fmi2EnterInitializationMode(f.c) }, FMI2_OK);
}

#[test]
fn communication_point_mismatch_names_expected_and_found() {
    let f = Fmu::started();
    unsafe {
        assert_eq!(fmi2DoStep(f.c, 0.0, 0.1, 1), FMI2_OK);
        assert_eq!(fmi2DoStep(f.c, 0.1, 0.1, 1), FMI2_OK);
        // within 1e-9 relative: accepted, and time snaps to tc + hc
        assert_eq!(fmi2DoStep(f.c, 0.2 + 1e-12, 0.05, 1), FMI2_OK);
        assert_eq!(fmi2DoStep(f.c, 0.3, 0.1, 1), FMI2_ERROR);
    }
    assert!(
        f.last_error()
            .starts_with("fmi2DoStep: expected currentCommunicationPoint = 0.25"),
        "{}",
        f.last_error()
    );
    assert!(f.last_error().ends_with("but was 0.3"));
}

#[test]
fn non_positive_and_non_finite_step_sizes_are_errors() {
    for h in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        let f = Fmu::started();
        assert_eq!(unsafe { fmi2DoStep(f.c, 0.0, h, 1) }, FMI2_ERROR);
        assert!(f
            .last_error()
            .contains("expected communicationStepSize > 0"));
    }
}

#[test]
fn stepping_past_stop_time_is_an_error() {
    let f = Fmu::started();
    assert_eq!(unsafe { fmi2DoStep(f.c, 0.0, 1.0, 1) }, FMI2_OK);
    let f = Fmu::started();
    assert_eq!(unsafe { fmi2DoStep(f.c, 0.0, 1.01, 1) }, FMI2_ERROR);
    assert!(
        f.last_error().contains("stopTime = 1"),
        "{}",
        f.last_error()
    );
}

#[test]
fn nan_input_is_rejected_by_name_and_not_stored() {
    let f = Fmu::started();
    assert_eq!(f.set(U, 0.5), FMI2_OK);
    assert_eq!(f.set(U, f64::NAN), FMI2_ERROR);
    assert_eq!(f.last_error(), "fmi2SetReal: u must be finite but was NaN");
    assert_eq!(f.real(U), 0.5);
}

#[test]
fn set_is_all_or_nothing() {
    let f = Fmu::started();
    let vrs = [U, OMEGA];
    let vals = [3.0, f64::INFINITY];
    assert_eq!(
        unsafe { fmi2SetReal(f.c, vrs.as_ptr(), 2, vals.as_ptr()) },
        FMI2_ERROR
    );
    assert_eq!(f.real(U), 0.0);
}

#[test]
fn a_value_outside_min_max_is_refused_with_the_bound_and_nothing_is_set() {
    let f = Fmu::started();
    assert_eq!(f.set(OMEGA, 100.5), FMI2_ERROR);
    assert_eq!(
        f.last_error(),
        "fmi2SetReal: omega = 100.5 rad/s is above its maximum 100 rad/s"
    );
    let f = Fmu::started();
    assert_eq!(f.set(OMEGA, -1.0), FMI2_ERROR);
    assert!(f.last_error().contains("is below its minimum 0 rad/s"));
    assert_eq!(f.real(OMEGA), 2.0);
    let f = Fmu::started();
    assert_eq!(f.set(OMEGA, 100.0), FMI2_OK);
}

#[test]
fn unknown_value_reference_and_null_arrays_are_errors() {
    let f = Fmu::started();
    let mut x = 0.0;
    assert_eq!(unsafe { fmi2GetReal(f.c, &99, 1, &mut x) }, FMI2_ERROR);
    assert_eq!(
        f.last_error(),
        "fmi2GetReal: unknown value reference 99 (valid: 0..6)"
    );
    let f = Fmu::started();
    assert_eq!(unsafe { fmi2GetReal(f.c, null(), 1, &mut x) }, FMI2_ERROR);
    assert!(f.last_error().contains("non-NULL vr array of length 1"));
    let f = Fmu::started();
    assert_eq!(unsafe { fmi2SetReal(f.c, &U, 1, null()) }, FMI2_ERROR);
    // n = 0 with NULL is fine
    let f = Fmu::started();
    assert_eq!(unsafe { fmi2GetReal(f.c, null(), 0, null_mut()) }, FMI2_OK);
}

#[test]
fn type_mismatch_is_an_error() {
    let f = Fmu::started();
    let mut x = 0.0;
    assert_eq!(unsafe { fmi2GetReal(f.c, &STEPS, 1, &mut x) }, FMI2_ERROR);
    assert_eq!(
        f.last_error(),
        "fmi2GetReal: variable steps (vr 6) is Integer, not Real"
    );
    let f = Fmu::started();
    let mut s: Fmi2String = null();
    assert_eq!(unsafe { fmi2GetString(f.c, &U, 1, &mut s) }, FMI2_ERROR);
}

#[test]
fn setting_follows_the_standard_table_per_state() {
    let f = Fmu::new(true);
    unsafe {
        // Instantiated: inputs (lenient) and exact parameters
        assert_eq!(f.set(U, 1.0), FMI2_OK);
        assert_eq!(f.set(X0, 0.5), FMI2_OK);
        assert_eq!(f.set(X, 0.5), FMI2_ERROR, "output in Instantiated");
        assert_eq!(fmi2Reset(f.c), FMI2_OK);
        assert_eq!(fmi2EnterInitializationMode(f.c), FMI2_OK);
        assert_eq!(f.set(X0, 0.5), FMI2_OK);
        // outputs during initialization are computed from the parameters
        assert_eq!(f.real(X), 0.5);
        assert_eq!(fmi2ExitInitializationMode(f.c), FMI2_OK);
        assert_eq!(f.set(OMEGA, 3.0), FMI2_OK, "tunable parameter");
        assert_eq!(f.set(X0, 0.1), FMI2_ERROR, "fixed parameter after init");
    }
    assert!(f.last_error().contains(
        "may not be set in state StepComplete: expected an input or a tunable parameter"
    ));
}

#[test]
fn enumeration_out_of_range_is_rejected() {
    let f = Fmu::new(true);
    unsafe {
        assert_eq!(fmi2SetInteger(f.c, &MODE, 1, &2), FMI2_OK);
        assert_eq!(fmi2SetInteger(f.c, &MODE, 1, &3), FMI2_ERROR);
    }
    assert!(f
        .last_error()
        .contains("must be an item of Mode (1..=2) but was 3"));
}

#[test]
fn diverged_step_discards_and_reports_terminated_and_last_time() {
    let f = Fmu::started();
    unsafe {
        assert_eq!(fmi2DoStep(f.c, 0.0, 0.1, 1), FMI2_OK);
        assert_eq!(f.set(U, 1e7), FMI2_OK);
        assert_eq!(fmi2DoStep(f.c, 0.1, 0.1, 1), FMI2_DISCARD);
        assert!(f.last_error().contains("diverged"));
        let mut term = 0;
        assert_eq!(
            fmi2GetBooleanStatus(f.c, FMI2_TERMINATED, &mut term),
            FMI2_OK
        );
        assert_eq!(term, FMI2_TRUE);
        let mut t = 0.0;
        assert_eq!(
            fmi2GetRealStatus(f.c, FMI2_LAST_SUCCESSFUL_TIME, &mut t),
            FMI2_OK
        );
        assert_eq!(t, 0.1);
        assert_eq!(fmi2DoStep(f.c, 0.1, 0.1, 1), FMI2_ERROR, "StepFailed");
    }
    let f = Fmu::started();
    assert_eq!(f.set(U, 1e10), FMI2_OK);
    assert_eq!(unsafe { fmi2DoStep(f.c, 0.0, 0.1, 1) }, FMI2_ERROR);
    assert!(f
        .last_error()
        .contains("the plant rejected its inputs: |u| must be <= 1e9"));
}

#[test]
fn panic_in_the_plant_becomes_fatal_and_is_contained() {
    let f = Fmu::started();
    assert_eq!(f.set(U, -7.0), FMI2_OK);
    assert_eq!(unsafe { fmi2DoStep(f.c, 0.0, 0.1, 1) }, FMI2_FATAL);
    assert!(f
        .last_error()
        .contains("internal error (panic: test panic)"));
    let mut x = 0.0;
    assert_eq!(unsafe { fmi2GetReal(f.c, &X, 1, &mut x) }, FMI2_ERROR);
    assert!(f.last_error().contains("illegal call in state Fatal"));
}

#[test]
fn restored_state_continues_bit_exactly_also_after_serialisation() {
    let f = Fmu::started();
    let g = Fmu::started();
    unsafe {
        for k in 0..10 {
            assert_eq!(fmi2DoStep(f.c, k as f64 * 0.01, 0.01, 1), FMI2_OK);
        }
        let mut s: Fmi2FmuState = null_mut();
        assert_eq!(fmi2GetFMUstate(f.c, &mut s), FMI2_OK);
        let mut size = 0;
        assert_eq!(fmi2SerializedFMUstateSize(f.c, s, &mut size), FMI2_OK);
        let mut bytes = vec![0 as c_char; size];
        assert_eq!(
            fmi2SerializeFMUstate(f.c, s, bytes.as_mut_ptr(), size),
            FMI2_OK
        );
        for k in 10..20 {
            assert_eq!(fmi2DoStep(f.c, k as f64 * 0.01, 0.01, 1), FMI2_OK);
        }
        let x_ref = f.real(X);
        assert_eq!(fmi2SetFMUstate(f.c, s), FMI2_OK);
        for k in 10..20 {
            assert_eq!(fmi2DoStep(f.c, k as f64 * 0.01, 0.01, 1), FMI2_OK);
        }
        assert_eq!(f.real(X).to_bits(), x_ref.to_bits());
        // into another instance via bytes
        let mut s2: Fmi2FmuState = null_mut();
        assert_eq!(
            fmi2DeSerializeFMUstate(g.c, bytes.as_ptr(), size, &mut s2),
            FMI2_OK
        );
        assert_eq!(fmi2SetFMUstate(g.c, s2), FMI2_OK);
        for k in 10..20 {
            assert_eq!(fmi2DoStep(g.c, k as f64 * 0.01, 0.01, 1), FMI2_OK);
        }
        assert_eq!(g.real(X).to_bits(), x_ref.to_bits());
        // garbage and truncation are rejected
        assert_eq!(
            fmi2DeSerializeFMUstate(g.c, bytes.as_ptr(), size - 1, &mut s2),
            FMI2_ERROR
        );
        assert!(g.last_error().contains("fmi2DeSerializeFMUstate: expected"));
    }
}

#[test]
fn double_free_and_stale_state_pointers_are_detected() {
    let f = Fmu::started();
    unsafe {
        let mut s: Fmi2FmuState = null_mut();
        assert_eq!(fmi2GetFMUstate(f.c, &mut s), FMI2_OK);
        let stale = s;
        assert_eq!(fmi2FreeFMUstate(f.c, &mut s), FMI2_OK);
        assert!(s.is_null());
        assert_eq!(
            fmi2FreeFMUstate(f.c, &mut s),
            FMI2_OK,
            "free NULL is a no-op"
        );
        assert_eq!(fmi2FreeFMUstate(f.c, null_mut()), FMI2_OK);
        assert_eq!(fmi2SetFMUstate(f.c, stale), FMI2_ERROR);
        assert!(f
            .last_error()
            .contains("is not one (freed, foreign or never created)"));
        let mut s = stale;
        assert_eq!(fmi2FreeFMUstate(f.c, &mut s), FMI2_ERROR);
    }
}

#[test]
fn debug_logging_filters_by_category_and_rejects_unknown_ones() {
    let f = Fmu::started();
    f.clear();
    unsafe {
        assert_eq!(fmi2DoStep(f.c, 0.0, 0.1, 1), FMI2_OK);
        let n = f.lines.lock().unwrap().len();
        assert_eq!(n, 2, "logCalls + logSolver lines with logging on");
        assert_eq!(fmi2SetDebugLogging(f.c, 0, 0, null()), FMI2_OK);
        f.clear();
        assert_eq!(fmi2DoStep(f.c, 0.1, 0.1, 1), FMI2_OK);
        assert!(f.lines.lock().unwrap().is_empty());
        let cat = c"logSolver".as_ptr();
        assert_eq!(fmi2SetDebugLogging(f.c, 1, 1, &cat), FMI2_OK);
        assert_eq!(fmi2DoStep(f.c, 0.2, 0.1, 1), FMI2_OK);
        assert_eq!(
            f.lines.lock().unwrap().as_slice(),
            &[(0, "logSolver".to_string(), "osc step".to_string())]
        );
        let bad = c"logEverything".as_ptr();
        assert_eq!(fmi2SetDebugLogging(f.c, 1, 1, &bad), FMI2_ERROR);
    }
    // errors are logged although only logSolver is enabled
    assert!(f
        .last_error()
        .contains("unknown log category \"logEverything\""));
}

#[test]
fn a_null_logger_does_not_crash() {
    let log = Log::new(None, null_mut(), "quiet", true);
    let guid = super::describe(&Osc).guid().unwrap();
    let c = into_component(Instance::new(log, Arc::new(Osc), &[], &guid).ok().unwrap());
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 0.1, 1), FMI2_ERROR);
        fmi2FreeInstance(c);
        fmi2FreeInstance(null_mut());
        assert_eq!(fmi2DoStep(null_mut(), 0.0, 0.1, 1), FMI2_ERROR);
    }
}

#[test]
fn wrong_guid_is_refused_with_both_guids_named() {
    let log = Log::new(None, null_mut(), "x", false);
    let Err((_, msg)) = Instance::new(log, Arc::new(Osc), &[], "{nope}") else {
        panic!("accepted a wrong GUID")
    };
    let guid = super::describe(&Osc).guid().unwrap();
    assert_eq!(msg, format!("expected GUID {guid} but was {{nope}}"));
}

#[test]
fn unsupported_functions_and_status_kinds_report_why() {
    let f = Fmu::started();
    unsafe {
        let mut st = 0;
        assert_eq!(
            fmi2GetStatus(f.c, FMI2_DO_STEP_STATUS, &mut st),
            FMI2_DISCARD
        );
        let mut i = 0;
        assert_eq!(
            fmi2GetIntegerStatus(f.c, FMI2_DO_STEP_STATUS, &mut i),
            FMI2_DISCARD
        );
        let mut r = 0.0;
        assert_eq!(fmi2GetRealStatus(f.c, 42, &mut r), FMI2_ERROR);
        assert!(f
            .last_error()
            .contains("expected an fmi2StatusKind 0..3 but was 42"));
    }
    let f = Fmu::started();
    unsafe {
        assert_eq!(
            fmi2GetDirectionalDerivative(f.c, null(), 0, null(), 0, null(), null_mut()),
            FMI2_ERROR
        );
        assert!(f
            .last_error()
            .contains("not supported: directional derivatives"));
    }
    let f = Fmu::started();
    assert_eq!(unsafe { fmi2CancelStep(f.c) }, FMI2_ERROR);
    assert_eq!(
        unsafe { CStr::from_ptr(fmi2GetVersion()) }.to_bytes(),
        b"2.0"
    );
    assert_eq!(
        unsafe { CStr::from_ptr(fmi2GetTypesPlatform()) }.to_bytes(),
        b"default"
    );
}

#[test]
fn a_discard_reason_reaches_the_logger_with_logging_off() {
    let f = Fmu::new(false);
    unsafe {
        assert_eq!(fmi2SetupExperiment(f.c, 0, 0.0, 0.0, 1, 1.0), FMI2_OK);
        assert_eq!(fmi2EnterInitializationMode(f.c), FMI2_OK);
        assert_eq!(fmi2ExitInitializationMode(f.c), FMI2_OK);
        assert_eq!(f.set(U, 1e7), FMI2_OK);
        assert_eq!(fmi2DoStep(f.c, 0.0, 0.1, 1), FMI2_DISCARD);
        // and with every category disabled explicitly
        let cat = c"logStatusDiscard".as_ptr();
        assert_eq!(fmi2SetDebugLogging(f.c, 0, 1, &cat), FMI2_OK);
        let mut st = 0;
        assert_eq!(
            fmi2GetStatus(f.c, FMI2_DO_STEP_STATUS, &mut st),
            FMI2_DISCARD
        );
    }
    let lines = f.lines.lock().unwrap().clone();
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert_eq!(lines[0].0, FMI2_DISCARD);
    assert_eq!(lines[0].1, "logStatusDiscard");
    assert!(lines[0].2.contains("x blew up"), "{lines:?}");
    assert_eq!(lines[1].1, "logStatusDiscard");
}

#[test]
fn a_non_finite_output_is_never_returned_with_ok() {
    let f = Fmu::started();
    unsafe {
        assert_eq!(fmi2DoStep(f.c, 0.0, 0.1, 1), FMI2_OK);
        let x = f.real(X);
        assert_eq!(f.set(U, -9.0), FMI2_OK);
        assert_eq!(fmi2DoStep(f.c, 0.1, 0.1, 1), FMI2_DISCARD);
        assert!(
            f.last_error()
                .contains("x = NaN at t = 0.2 s is not finite"),
            "{}",
            f.last_error()
        );
        // back at the last good time, with the outputs returned there
        let mut t = 0.0;
        assert_eq!(
            fmi2GetRealStatus(f.c, FMI2_LAST_SUCCESSFUL_TIME, &mut t),
            FMI2_OK
        );
        assert_eq!(t, 0.1);
        assert_eq!(f.real(X).to_bits(), x.to_bits());
    }
}

#[test]
fn a_zero_length_step_leaves_the_plant_untouched() {
    let f = Fmu::started();
    unsafe {
        assert_eq!(fmi2DoStep(f.c, 0.0, 0.5, 1), FMI2_OK);
        assert_eq!(fmi2DoStep(f.c, 0.5, 1e-17, 1), FMI2_OK);
        let mut n = 0;
        assert_eq!(fmi2GetInteger(f.c, &STEPS, 1, &mut n), FMI2_OK);
        assert_eq!(n, 1, "the plant was not stepped");
        assert_eq!(fmi2DoStep(f.c, 0.5, 0.5, 1), FMI2_OK);
    }
}

#[test]
fn a_deserialised_state_with_a_state_code_the_fmu_never_saves_is_refused() {
    use super::gate::State;
    use super::state::Snapshot;
    let g = Fmu::started();
    let guid = super::describe(&Osc).guid().unwrap();
    for (state, ok) in [
        (State::StepComplete, true),
        (State::Fatal, false),
        (State::StepInProgress, false),
        (State::StartAndEnd, false),
    ] {
        let snap = Snapshot {
            state,
            terminated: false,
            time: 0.0,
            start_time: 0.0,
            stop_time: Some(1.0),
            last_successful_time: 0.0,
            values: vec![0.0, 2.0, 1.0, 1.0, 0.0, 1.0, 0.0],
            plant: vec![1.0, 0.0, 0.0],
        };
        let mut bytes = Vec::new();
        snap.serialize(&guid, &mut bytes);
        let mut s: Fmi2FmuState = null_mut();
        let st = unsafe {
            fmi2DeSerializeFMUstate(g.c, bytes.as_ptr() as *const c_char, bytes.len(), &mut s)
        };
        assert_eq!(st == FMI2_OK, ok, "{state:?}: {}", g.last_error());
        if !ok {
            assert!(g.last_error().contains("never saves"), "{}", g.last_error());
            // g is in Error now; a fresh one for the next case
            unsafe { assert_eq!(fmi2Reset(g.c), FMI2_OK) };
        }
    }
}
