//! The 34 exported functions of an FMI 2.0 co-simulation FMU (25 common + 9
//! co-simulation), unprefixed. Each body runs inside `catch_unwind` (a panic
//! becomes fmi2Fatal with a logged message, or a NULL component from
//! `fmi2Instantiate`) and inside the state guard of [`Instance::call`].
//!
//! # Safety (for every function)
//! The caller follows the FMI 2.0 C API: `c` is NULL or a live component
//! from `fmi2Instantiate`; arrays have the stated lengths. NULL arrays with
//! a length > 0 are detected and reported as fmi2Error.
#![allow(non_snake_case, clippy::missing_safety_doc)]

use super::abi::*;
use super::gate::Func;
use super::instance::{Instance, VarType};
use super::log::{Category, Log};
use super::uri;
use crate::scene::{build_plant, Scene};
use std::ffi::{c_char, c_void, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::ptr::null_mut;

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".to_string()
    }
}

/// The guard every instance function goes through: pointer check, panic
/// containment, state mask, escalation.
unsafe fn guard(
    c: Fmi2Component,
    f: Func,
    body: impl FnOnce(&mut Instance) -> Fmi2Status,
) -> Fmi2Status {
    let Some(inst) = Instance::from_component(c) else {
        // nothing to log to: no instance
        return FMI2_ERROR;
    };
    match catch_unwind(AssertUnwindSafe(|| inst.call(f, body))) {
        Ok(s) => s,
        Err(p) => inst.fatal(f, &format!("internal error (panic: {})", panic_text(&*p))),
    }
}

/// Build a slice from a C array, or report NULL with n > 0.
unsafe fn slice<'a, T>(
    inst: &mut Instance,
    p: *const T,
    n: usize,
    what: &str,
) -> Result<&'a [T], Fmi2Status> {
    if n == 0 {
        Ok(&[])
    } else if p.is_null() {
        Err(inst.error(format!(
            "expected a non-NULL {what} array of length {n} but was NULL"
        )))
    } else {
        Ok(std::slice::from_raw_parts(p, n))
    }
}

unsafe fn slice_mut<'a, T>(
    inst: &mut Instance,
    p: *mut T,
    n: usize,
    what: &str,
) -> Result<&'a mut [T], Fmi2Status> {
    if n == 0 {
        Ok(&mut [])
    } else if p.is_null() {
        Err(inst.error(format!(
            "expected a non-NULL {what} array of length {n} but was NULL"
        )))
    } else {
        Ok(std::slice::from_raw_parts_mut(p, n))
    }
}

unsafe fn out_ref<'a, T>(
    inst: &mut Instance,
    p: *mut T,
    what: &str,
) -> Result<&'a mut T, Fmi2Status> {
    if p.is_null() {
        Err(inst.error(format!("expected a non-NULL {what} pointer but was NULL")))
    } else {
        Ok(&mut *p)
    }
}

unsafe fn text(p: *const c_char) -> Option<String> {
    (!p.is_null()).then(|| CStr::from_ptr(p).to_string_lossy().into_owned())
}

macro_rules! tri {
    ($e:expr) => {
        match $e {
            Ok(v) => v,
            Err(s) => return s,
        }
    };
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: Fmi2Component,
    logging_on: Fmi2Boolean,
    n: usize,
    categories: *const Fmi2String,
) -> Fmi2Status {
    guard(c, Func::SetDebugLogging, |i| {
        let cats = tri!(slice(i, categories, n, "categories"));
        let mut names = Vec::with_capacity(n);
        for &p in cats {
            match text(p) {
                Some(s) => names.push(s),
                None => return i.error("expected a category name but was NULL"),
            }
        }
        i.set_debug_logging(logging_on != FMI2_FALSE, &names)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: Fmi2String,
    fmu_type: c_int,
    fmu_guid: Fmi2String,
    resource_location: Fmi2String,
    functions: *const Fmi2CallbackFunctions,
    _visible: Fmi2Boolean,
    logging_on: Fmi2Boolean,
) -> Fmi2Component {
    let r = catch_unwind(AssertUnwindSafe(|| {
        instantiate(
            instance_name,
            fmu_type,
            fmu_guid,
            resource_location,
            functions,
            logging_on,
        )
    }));
    r.unwrap_or(null_mut())
}

use std::ffi::c_int;

unsafe fn instantiate(
    instance_name: Fmi2String,
    fmu_type: c_int,
    fmu_guid: Fmi2String,
    resource_location: Fmi2String,
    functions: *const Fmi2CallbackFunctions,
    logging_on: Fmi2Boolean,
) -> Fmi2Component {
    let (logger, env) = if functions.is_null() {
        (None, null_mut())
    } else {
        let f = *functions;
        (f.logger, f.component_environment)
    };
    let name = text(instance_name).unwrap_or_default();
    let log = Log::new(logger, env, &name, logging_on != FMI2_FALSE);
    let fail = |log: &Log, msg: String| -> Fmi2Component {
        log.emit(
            FMI2_ERROR,
            Category::StatusError,
            &format!("fmi2Instantiate: {msg}"),
        );
        null_mut()
    };
    if functions.is_null() {
        return fail(
            &log,
            "expected a non-NULL fmi2CallbackFunctions pointer but was NULL".into(),
        );
    }
    if name.is_empty() {
        return fail(
            &log,
            "expected a non-empty instanceName but was NULL or empty".into(),
        );
    }
    if fmu_type != FMI2_CO_SIMULATION {
        return fail(
            &log,
            format!("expected fmuType = fmi2CoSimulation (1) but was {fmu_type}: this FMU supports co-simulation only"),
        );
    }
    let Some(guid) = text(fmu_guid) else {
        return fail(&log, "expected fmuGUID but was NULL".into());
    };
    let Some(location) = text(resource_location) else {
        return fail(&log, "expected fmuResourceLocation but was NULL".into());
    };
    let dir = match uri::resource_dir(&location) {
        Ok(d) => d,
        Err(e) => return fail(&log, format!("fmuResourceLocation: {e}")),
    };
    let scene = match Scene::load(&dir.join("scene.toml")) {
        Ok(s) => s,
        Err(e) => return fail(&log, format!("cannot load the scene: {e}")),
    };
    let model = match build_plant(&scene) {
        Ok(m) => m,
        Err(e) => return fail(&log, format!("cannot build the plant: {e}")),
    };
    let resources = match super::resource_fingerprint(&scene) {
        Ok(r) => r,
        Err(e) => return fail(&log, format!("cannot read the resources: {e}")),
    };
    match Instance::new(log, model, &resources, &guid) {
        Ok(inst) => {
            if inst.log.wants(Category::Calls) {
                inst.log.emit(
                    FMI2_OK,
                    Category::Calls,
                    &format!("fmi2Instantiate: {} from {}", name, dir.display()),
                );
            }
            Box::into_raw(Box::new(inst)) as Fmi2Component
        }
        Err((log, msg)) => fail(&log, msg),
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: Fmi2Component) {
    let Some(inst) = Instance::from_component(c) else {
        return;
    };
    let _ = catch_unwind(AssertUnwindSafe(|| {
        if inst.log.wants(Category::Calls) {
            inst.log
                .emit(FMI2_OK, Category::Calls, Func::FreeInstance.name());
        }
        inst.invalidate();
        drop(Box::from_raw(c as *mut Instance));
    }));
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: Fmi2Component,
    _tolerance_defined: Fmi2Boolean,
    _tolerance: Fmi2Real,
    start_time: Fmi2Real,
    stop_time_defined: Fmi2Boolean,
    stop_time: Fmi2Real,
) -> Fmi2Status {
    guard(c, Func::SetupExperiment, |i| {
        i.setup_experiment(
            start_time,
            (stop_time_defined != FMI2_FALSE).then_some(stop_time),
        )
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: Fmi2Component) -> Fmi2Status {
    guard(c, Func::EnterInitializationMode, |i| {
        i.enter_initialization_mode()
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: Fmi2Component) -> Fmi2Status {
    guard(c, Func::ExitInitializationMode, |i| {
        i.exit_initialization_mode()
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: Fmi2Component) -> Fmi2Status {
    guard(c, Func::Terminate, |i| i.terminate())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: Fmi2Component) -> Fmi2Status {
    guard(c, Func::Reset, |i| i.reset())
}

macro_rules! getter {
    ($name:ident, $func:expr, $ty:ty, $vt:expr, $conv:expr) => {
        #[no_mangle]
        pub unsafe extern "C" fn $name(
            c: Fmi2Component,
            vr: *const Fmi2ValueReference,
            nvr: usize,
            value: *mut $ty,
        ) -> Fmi2Status {
            guard(c, $func, |i| {
                let vrs = tri!(slice(i, vr, nvr, "vr"));
                let out = tri!(slice_mut(i, value, nvr, "value"));
                let conv: fn(f64) -> $ty = $conv;
                i.get(vrs, $vt, |k, x| out[k] = conv(x))
            })
        }
    };
}

macro_rules! setter {
    ($name:ident, $func:expr, $ty:ty, $vt:expr, $conv:expr) => {
        #[no_mangle]
        pub unsafe extern "C" fn $name(
            c: Fmi2Component,
            vr: *const Fmi2ValueReference,
            nvr: usize,
            value: *const $ty,
        ) -> Fmi2Status {
            guard(c, $func, |i| {
                let vrs = tri!(slice(i, vr, nvr, "vr"));
                let vals = tri!(slice(i, value, nvr, "value"));
                let conv: fn($ty) -> f64 = $conv;
                i.set(vrs, $vt, |k| conv(vals[k]))
            })
        }
    };
}

getter!(fmi2GetReal, Func::GetReal, Fmi2Real, VarType::Real, |x| x);
getter!(
    fmi2GetInteger,
    Func::GetInteger,
    Fmi2Integer,
    VarType::Integer,
    |x| x as Fmi2Integer
);
getter!(
    fmi2GetBoolean,
    Func::GetBoolean,
    Fmi2Boolean,
    VarType::Boolean,
    |x| {
        if x != 0.0 {
            FMI2_TRUE
        } else {
            FMI2_FALSE
        }
    }
);
// No String variables exist: every non-empty call fails the type check.
getter!(
    fmi2GetString,
    Func::GetString,
    Fmi2String,
    VarType::String,
    |_| std::ptr::null()
);
setter!(fmi2SetReal, Func::SetReal, Fmi2Real, VarType::Real, |x| x);
setter!(
    fmi2SetInteger,
    Func::SetInteger,
    Fmi2Integer,
    VarType::Integer,
    |x| x as f64
);
setter!(
    fmi2SetBoolean,
    Func::SetBoolean,
    Fmi2Boolean,
    VarType::Boolean,
    |x| {
        if x != FMI2_FALSE {
            1.0
        } else {
            0.0
        }
    }
);
setter!(
    fmi2SetString,
    Func::SetString,
    Fmi2String,
    VarType::String,
    |_| f64::NAN
);

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: Fmi2Component, state: *mut Fmi2FmuState) -> Fmi2Status {
    guard(c, Func::GetFmuState, |i| {
        let slot = tri!(out_ref(i, state, "FMUstate"));
        i.get_fmu_state(slot)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: Fmi2Component, state: Fmi2FmuState) -> Fmi2Status {
    guard(c, Func::SetFmuState, |i| i.set_fmu_state(state))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(
    c: Fmi2Component,
    state: *mut Fmi2FmuState,
) -> Fmi2Status {
    guard(c, Func::FreeFmuState, |i| {
        if state.is_null() {
            return FMI2_OK;
        }
        i.free_fmu_state(&mut *state)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: Fmi2Component,
    state: Fmi2FmuState,
    size: *mut usize,
) -> Fmi2Status {
    guard(c, Func::SerializedFmuStateSize, |i| {
        let size = tri!(out_ref(i, size, "size"));
        i.serialized_size(state, size)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: Fmi2Component,
    state: Fmi2FmuState,
    bytes: *mut Fmi2Byte,
    size: usize,
) -> Fmi2Status {
    guard(c, Func::SerializeFmuState, |i| {
        let buf = tri!(slice_mut(i, bytes as *mut u8, size, "serializedState"));
        i.serialize(state, buf)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: Fmi2Component,
    bytes: *const Fmi2Byte,
    size: usize,
    state: *mut Fmi2FmuState,
) -> Fmi2Status {
    guard(c, Func::DeSerializeFmuState, |i| {
        let buf = tri!(slice(i, bytes as *const u8, size, "serializedState"));
        let slot = tri!(out_ref(i, state, "FMUstate"));
        i.deserialize(buf, slot)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: Fmi2Component,
    _unknown: *const Fmi2ValueReference,
    _n_unknown: usize,
    _known: *const Fmi2ValueReference,
    _n_known: usize,
    _dv_known: *const Fmi2Real,
    _dv_unknown: *mut Fmi2Real,
) -> Fmi2Status {
    guard(c, Func::GetDirectionalDerivative, |i| {
        i.unsupported("directional derivatives (providesDirectionalDerivative=false)")
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: Fmi2Component,
    _vr: *const Fmi2ValueReference,
    _nvr: usize,
    _order: *const Fmi2Integer,
    _value: *const Fmi2Real,
) -> Fmi2Status {
    guard(c, Func::SetRealInputDerivatives, |i| {
        i.unsupported("input derivatives (canInterpolateInputs=false)")
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: Fmi2Component,
    _vr: *const Fmi2ValueReference,
    _nvr: usize,
    _order: *const Fmi2Integer,
    _value: *mut Fmi2Real,
) -> Fmi2Status {
    guard(c, Func::GetRealOutputDerivatives, |i| {
        i.unsupported("output derivatives (maxOutputDerivativeOrder=0)")
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: Fmi2Component,
    current_communication_point: Fmi2Real,
    communication_step_size: Fmi2Real,
    _no_set_fmu_state_prior_to_current_point: Fmi2Boolean,
) -> Fmi2Status {
    guard(c, Func::DoStep, |i| {
        i.do_step(current_communication_point, communication_step_size)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: Fmi2Component) -> Fmi2Status {
    // only legal in StepInProgress, which this FMU never enters (no fmi2Pending)
    guard(c, Func::CancelStep, |i| {
        i.unsupported("fmi2DoStep never returns fmi2Pending")
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(
    c: Fmi2Component,
    kind: c_int,
    value: *mut Fmi2Status,
) -> Fmi2Status {
    guard(c, Func::GetStatus, |i| {
        let _ = tri!(out_ref(i, value, "value"));
        i.no_status(kind, "fmi2Status")
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(
    c: Fmi2Component,
    kind: c_int,
    value: *mut Fmi2Real,
) -> Fmi2Status {
    guard(c, Func::GetRealStatus, |i| {
        let v = tri!(out_ref(i, value, "value"));
        i.real_status(kind, v)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: Fmi2Component,
    kind: c_int,
    value: *mut Fmi2Integer,
) -> Fmi2Status {
    guard(c, Func::GetIntegerStatus, |i| {
        let _ = tri!(out_ref(i, value, "value"));
        i.no_status(kind, "Integer")
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: Fmi2Component,
    kind: c_int,
    value: *mut Fmi2Boolean,
) -> Fmi2Status {
    guard(c, Func::GetBooleanStatus, |i| {
        let v = tri!(out_ref(i, value, "value"));
        i.boolean_status(kind, v)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: Fmi2Component,
    kind: c_int,
    value: *mut Fmi2String,
) -> Fmi2Status {
    guard(c, Func::GetStringStatus, |i| {
        let _ = tri!(out_ref(i, value, "value"));
        i.no_status(kind, "String")
    })
}

/// For tests inside the crate: wrap a ready instance as a component.
pub fn into_component(inst: Instance) -> Fmi2Component {
    Box::into_raw(Box::new(inst)) as *mut c_void
}
